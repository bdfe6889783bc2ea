#include "features3d/ground_truth.hpp"

#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <cmath>
#include <limits>
#include <memory>
#include <random>

#include "features3d/near_grid.hpp"

namespace mdreg {

namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

// The kd-tree's answer, where the grid cannot serve. A non-finite query is never near: PCL's
// kd-tree asserts on one (an abort: Debian's PCL keeps its assertions). FLANN adds no neighbour
// for a query whose squared distance to every point is not below FLT_MAX (beyond about 1.8e19 m)
// and leaves the output as it was: an infinite distance before each search, so that such a query
// is not near either (it kept the previous query's distance).
bool KdTreeNear(const pcl::KdTreeFLANN<pcl::PointXYZ>& tree, const pcl::PointXYZ& q, std::vector<int>* index,
                std::vector<float>* sq) {
  if (!std::isfinite(q.x) || !std::isfinite(q.y) || !std::isfinite(q.z)) return false;
  (*sq)[0] = std::numeric_limits<float>::infinity();
  return tree.nearestKSearch(q, 1, *index, *sq) == 1 && NearEnough((*sq)[0]);
}

// The frame's valid points averaged per 1 cm voxel (PCL's VoxelGrid: the centroid of each voxel,
// MATLAB's gridAverage).
Cloud::Ptr GridAverage(const Frame& f) {
  auto cloud = pcl::make_shared<Cloud>();
  for (std::size_t i = 0; i < f.Pixels(); ++i)
    if (f.IsValid(i)) cloud->push_back(pcl::PointXYZ(f.xyz[3 * i], f.xyz[3 * i + 1], f.xyz[3 * i + 2]));
  auto out = pcl::make_shared<Cloud>();
  if (cloud->empty()) return out;
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(cloud);
  grid.setLeafSize(metrics::kInfoGridM, metrics::kInfoGridM, metrics::kInfoGridM);
  grid.filter(*out);
  return out;
}

}  // namespace

std::vector<Eigen::Vector3f> InfoGrid(const Frame& f) {
  const Cloud::Ptr grid = GridAverage(f);
  std::vector<Eigen::Vector3f> out;
  out.reserve(grid->size());
  for (const pcl::PointXYZ& p : *grid) out.emplace_back(p.x, p.y, p.z);
  return out;
}

std::vector<Eigen::Vector3d> GroundTruthCorrespondences(const Frame& a, const Frame& sample,
                                                        const Eigen::Matrix4d& T_gt, std::uint64_t seed) {
  if (!T_gt.allFinite()) return {};
  return GroundTruthCorrespondences(InfoGrid(a), sample, T_gt, seed);
}

std::vector<Eigen::Vector3d> GroundTruthCorrespondences(const std::vector<Eigen::Vector3f>& a_grid, const Frame& sample,
                                                        const Eigen::Matrix4d& T_gt, std::uint64_t seed) {
  std::vector<Eigen::Vector3d> kept;
  if (!T_gt.allFinite() || a_grid.empty()) return kept;
  const Cloud::Ptr target = GridAverage(sample);
  if (target->empty()) return kept;
  const std::unique_ptr<NearGrid> grid = NearGrid::Build(*target);
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  if (!grid) tree.setInputCloud(target);
  std::vector<int> index(1);
  std::vector<float> sq(1);
  for (const Eigen::Vector3f& p : a_grid) {
    const Eigen::Vector3d q = T_gt.topLeftCorner<3, 3>() * p.cast<double>() + T_gt.topRightCorner<3, 1>();
    const pcl::PointXYZ moved(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
    const bool near = grid ? grid->AnyNear(moved) : KdTreeNear(tree, moved, &index, &sq);
    if (near) kept.push_back(q);
  }
  if (kept.size() > metrics::kInfoMaxCorrespondences) {
    std::mt19937_64 rng(seed);
    for (std::size_t i = 0; i < metrics::kInfoMaxCorrespondences; ++i) {
      std::uniform_int_distribution<std::size_t> pick(i, kept.size() - 1);
      std::swap(kept[i], kept[pick(rng)]);
    }
    kept.resize(metrics::kInfoMaxCorrespondences);
  }
  return kept;
}

}  // namespace mdreg
