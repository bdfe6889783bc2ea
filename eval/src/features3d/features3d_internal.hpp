// Internal to features3d: what a Prepared3D holds (PCL types allowed here).
#pragma once
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <vector>

#include "features3d/features3d.hpp"

namespace mdreg::eval {

using Point3D = pcl::PointXYZRGBA;
using PointCloud3D = pcl::PointCloud<Point3D>;
using Normals3D = pcl::PointCloud<pcl::Normal>;

struct Descriptors3D {
  int measure_id = -1;
  int dims = 0;
  std::vector<float> data;  // rows x dims, row-major: finite descriptors only
  std::vector<int> rows;    // row -> keypoint index
  double seconds = 0;
  std::string error;  // the descriptor's failure (then no rows)
};

class Prepared3D {
 public:
  PointCloud3D::Ptr cloud{new PointCloud3D};  // voxel-downsampled, points with a normal only
  Normals3D::Ptr normals{new Normals3D};      // in step with cloud
  std::vector<int> keypoint_indices;          // into cloud
  std::vector<Descriptors3D> descriptors;
  Frame frame;  // the input, for ICP refinement and PointCloud3D
  Prepared3DInfo info;
  // The cloud as flat arrays, for the descriptor interface (PointCloud3D).
  std::vector<float> flat_xyz, flat_normals;
  std::vector<std::uint8_t> flat_rgb;

  const Descriptors3D* Find(int measure_id) const {
    for (const auto& d : descriptors) {
      if (d.measure_id == measure_id) return &d;
    }
    return nullptr;
  }
  Eigen::Vector3f Keypoint(int i) const {
    const Point3D& p = (*cloud)[keypoint_indices.at(i)];
    return Eigen::Vector3f(p.x, p.y, p.z);
  }
};

double SigmaZ(double z_m);  // Kinect v1 axial noise model (Nguyen et al. 2012), metres

}  // namespace mdreg::eval
