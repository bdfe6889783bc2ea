#include "features3d/ground_truth.hpp"

#include <pcl/filters/voxel_grid.h>
#include <pcl/point_types.h>

#include <cmath>
#include <random>

#include "features3d/sorted_tree.hpp"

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
  // A point is kept when its nearest sample point is nearer than kInfoCorrespondenceM, the square
  // root of their float squared distance compared: when any sample point is (the root is
  // monotone). The sample points within a slightly larger radius are those of a radius search, whose
  // squared distances are FLANN's (sorted_tree.hpp); a kd-tree's nearest neighbour of each point
  // cost a sixth of a sample's CPU, the radius search's grid a fraction of it.
  constexpr double kSearchM = metrics::kInfoCorrespondenceM * 1.1;
  auto points = pcl::make_shared<eval::PointCloud3D>();
  points->resize(target->size());
  for (std::size_t i = 0; i < target->size(); ++i) {
    (*points)[i].x = (*target)[i].x;
    (*points)[i].y = (*target)[i].y;
    (*points)[i].z = (*target)[i].z;
  }
  eval::SortedSearchTree3D tree;
  tree.setInputCloud(points);
  for (const pcl::PointXYZ& p : *source) {
    const Eigen::Vector3d q =
        T_gt.topLeftCorner<3, 3>() * p.getVector3fMap().cast<double>() + T_gt.topRightCorner<3, 1>();
    eval::Point3D moved;
    moved.x = static_cast<float>(q.x());
    moved.y = static_cast<float>(q.y());
    moved.z = static_cast<float>(q.z());
    if (tree.AnyNearer(moved, kSearchM, metrics::kInfoCorrespondenceM)) kept.push_back(q);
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
