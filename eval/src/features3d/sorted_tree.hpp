// The radius search of the 3D chain: pcl::search::KdTree<Point3D>(sorted)'s answers, neighbour for
// neighbour and bit for bit, found faster. Normals, the SIFT scale space and PCL's FPFH and SHOT
// all search through it (tests/eval/features3d_test.cpp holds it to PCL's tree).
#pragma once
#include <pcl/search/kdtree.h>

#include <atomic>
#include <memory>
#include <mutex>
#include <vector>

#include "features3d/features3d_internal.hpp"

namespace mdreg::eval {

using SearchTree3D = pcl::search::KdTree<Point3D>;

// Written here because FLANN's kd-tree and its sort of the results (pairs of float and size_t)
// took a third of a sample's CPU, and no library at hand answers a fixed-radius query over a
// voxel cloud faster with the same results.
// - A radius search scans the 3 x 3 x 3 cells of a uniform grid (cells slightly larger than the
//   radius, built once per tree and radius) and keeps every point whose squared distance,
//   computed as FLANN's L2_Simple computes it, is below (float) radius^2: FLANN's exact set.
// - The neighbours are then sorted as FLANN sorts them, by distance and then index.
// - A k-nearest search scans the same cells when a radius search has built the grid and the k
//   nearest lie within its radius, and no two of them (or the k-th and the next) are at the same
//   distance, whose order only FLANN's traversal decides. Otherwise FLANN searches.
// - Trees over an index subset are FLANN's own. FLANN's tree is built on the first search that
//   needs it (FPFH's and SHOT's trees never do).
class SortedSearchTree3D : public SearchTree3D {
 public:
  SortedSearchTree3D();
  ~SortedSearchTree3D() override;
  void setInputCloud(const PointCloudConstPtr& cloud, const IndicesConstPtr& indices = IndicesConstPtr()) override;
  // Only records the flag (PCL's SHOT frames set it): radiusSearch sorts when it is on.
  void setSortedResults(bool sorted) override;
  int radiusSearch(const Point3D& point, double radius, pcl::Indices& k_indices, std::vector<float>& k_sqr_distances,
                   unsigned int max_nn = 0) const override;
  int nearestKSearch(const Point3D& point, int k, pcl::Indices& k_indices,
                     std::vector<float>& k_sqr_distances) const override;
  using SearchTree3D::nearestKSearch;
  using SearchTree3D::radiusSearch;

 private:
  struct Grid;
  std::shared_ptr<const Grid> GridFor(double radius) const;
  void BuildFlann() const;
  bool use_grid_ = false;  // a whole cloud, not an index subset
  mutable std::mutex mutex_;
  mutable std::atomic<bool> flann_built_{false};
  mutable std::shared_ptr<const Grid> grid_;  // read and replaced atomically (std::atomic_load)
};

// A sorted radius-search tree over the cloud (both stages and the descriptors rely on distance
// order).
SearchTree3D::Ptr SortedTree(const PointCloud3D::ConstPtr& cloud);

}  // namespace mdreg::eval
