// Shared by the PCL descriptors (fpfh.cpp, shot352.cpp, shot1344.cpp): the interface's cloud as
// PCL clouds, and one PCL feature estimator run at the keypoints. Internal to eval.
#pragma once
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>

#include <cmath>
#include <limits>
#include <type_traits>

#include "features3d/parallel3d.hpp"
#include "features3d/shot_frames.hpp"
#include "mdreg/descriptor.hpp"

namespace mdreg::eval {

// Runs `est` (a pcl::Feature with normals) with the given support radius at the keypoints of
// `cloud`; a keypoint without support (PCL writes NaN or all zeros) gets a NaN row.
// `before(est, points, indices)` runs just before the estimator does (SHOT: its shared frames).
template <typename Estimator, typename Signature, int kDims,
          typename Before = void (*)(Estimator&, const PointCloud3D::ConstPtr&, const pcl::IndicesConstPtr&)>
Descriptors3DOut DescribeWithPcl(Estimator& est, const Cloud3D& cloud, double radius_m, Before before = nullptr) {
  Descriptors3DOut out;
  out.dims = kDims;
  if (cloud.keypoints == 0) return out;
  using Point = Point3D;
  pcl::PointCloud<Point>::Ptr points(new pcl::PointCloud<Point>);
  pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
  points->resize(cloud.points);
  normals->resize(cloud.points);
  for (std::size_t i = 0; i < cloud.points; ++i) {
    Point& q = (*points)[i];
    q.x = cloud.xyz[3 * i];
    q.y = cloud.xyz[3 * i + 1];
    q.z = cloud.xyz[3 * i + 2];
    q.r = cloud.rgb[3 * i];
    q.g = cloud.rgb[3 * i + 1];
    q.b = cloud.rgb[3 * i + 2];
    q.a = 255;
    pcl::Normal& n = (*normals)[i];
    n.normal_x = cloud.normals[3 * i];
    n.normal_y = cloud.normals[3 * i + 1];
    n.normal_z = cloud.normals[3 * i + 2];
  }
  pcl::IndicesPtr indices(new pcl::Indices(cloud.keypoint_indices, cloud.keypoint_indices + cloud.keypoints));
  const SearchTree3D::Ptr tree = SortedTree(points);  // PCL's sorted kd-tree's results, faster
  est.setInputCloud(points);
  est.setInputNormals(normals);
  est.setIndices(indices);
  est.setSearchMethod(tree);
  est.setRadiusSearch(radius_m);
  if constexpr (std::is_pointer_v<Before>) {
    if (before) before(est, points, indices);
  } else {
    before(est, points, indices);
  }
  pcl::PointCloud<Signature> sig;
  est.compute(sig);
  out.data.assign(cloud.keypoints * kDims, std::numeric_limits<float>::quiet_NaN());
  for (std::size_t k = 0; k < sig.size() && k < cloud.keypoints; ++k) {
    const float* h = reinterpret_cast<const float*>(&sig[k]);  // descriptor first in the struct
    bool finite = true;
    double sum = 0;
    for (int j = 0; j < kDims; ++j) {
      finite = finite && std::isfinite(h[j]);
      sum += std::abs(h[j]);
    }
    if (!finite || sum == 0) continue;  // no support
    std::copy(h, h + kDims, out.data.begin() + k * kDims);
  }
  return out;
}

}  // namespace mdreg::eval
