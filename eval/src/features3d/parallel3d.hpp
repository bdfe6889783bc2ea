// The two sequential stages of PCL's 3D chain that dominate a sample's time, run in parallel with
// exactly PCL's arithmetic: the same normals and the same SIFT keypoints, bit for bit, for any
// thread count (tests/eval/features3d_test.cpp compares both with PCL's own classes).
#pragma once
#include "features3d/features3d_internal.hpp"
#include "features3d/sorted_tree.hpp"

namespace mdreg::eval {

// pcl::NormalEstimation over every point of `cloud` with the given radius and viewpoint: the
// points are split into fixed chunks, each described by its own NormalEstimation sharing `tree`
// (built on `cloud`), so each point's normal is PCL's own computation.
Normals3D ParallelNormals(const PointCloud3D::ConstPtr& cloud, const SearchTree3D::Ptr& tree, double radius_m,
                          const Eigen::Vector3f& viewpoint);

// pcl::SIFTKeypoint<Point3D, PointWithScale> on the intensity (0.299 R + 0.587 G + 0.114 B, as
// PCL selects it for RGBA points): per octave a voxel grid at the octave's scale, the
// difference-of-Gaussians scale space and its extrema. PCL runs both per-point passes in one
// thread; here they are split over points (each point's work is independent), and the keypoints
// come out in PCL's order. Returns the keypoints' positions.
pcl::PointCloud<pcl::PointXYZ> ParallelSiftKeypoints(const PointCloud3D::ConstPtr& cloud, float min_scale_m,
                                                     int octaves, int scales_per_octave, float min_contrast);

}  // namespace mdreg::eval
