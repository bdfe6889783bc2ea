#include "features3d/ground_truth.hpp"

#include <cmath>

#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <random>

namespace mdreg {

namespace {

// The frame's valid points averaged per 1 cm voxel (PCL's VoxelGrid: the centroid of each voxel,
// MATLAB's gridAverage).
pcl::PointCloud<pcl::PointXYZ>::Ptr GridAverage(const Frame& f) {
  auto cloud = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  for (std::size_t i = 0; i < f.Pixels(); ++i)
    if (f.IsValid(i)) cloud->push_back(pcl::PointXYZ(f.xyz[3 * i], f.xyz[3 * i + 1], f.xyz[3 * i + 2]));
  auto out = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  if (cloud->empty()) return out;
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(cloud);
  grid.setLeafSize(metrics::kInfoGridM, metrics::kInfoGridM, metrics::kInfoGridM);
  grid.filter(*out);
  return out;
}

}  // namespace

std::vector<Eigen::Vector3d> GroundTruthCorrespondences(const Frame& a, const Frame& sample,
                                                        const Eigen::Matrix4d& T_gt, std::uint64_t seed) {
  std::vector<Eigen::Vector3d> kept;
  if (!T_gt.allFinite()) return kept;
  const auto source = GridAverage(a), target = GridAverage(sample);
  if (source->empty() || target->empty()) return kept;
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(target);
  std::vector<int> index(1);
  std::vector<float> sq(1);
  for (const pcl::PointXYZ& p : *source) {
    const Eigen::Vector3d q =
        T_gt.topLeftCorner<3, 3>() * p.getVector3fMap().cast<double>() + T_gt.topRightCorner<3, 1>();
    const pcl::PointXYZ moved(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
    if (tree.nearestKSearch(moved, 1, index, sq) == 1 && std::sqrt(sq[0]) < metrics::kInfoCorrespondenceM)
      kept.push_back(q);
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
