// SHOT352 and SHOT1344 describe one prepared cloud's keypoints in the same local reference frames:
// PCL's SHOTLocalReferenceFrameEstimation at the descriptor radius, as SHOTEstimationBase makes them
// when it is given none (the cloud itself as the surface, Feature's default unsorted kd-tree).
// While a ShotFramesScope is open on a cloud (Prepare3D holds one over its descriptors), the first
// SHOT to ask computes them and the other reuses them; without a scope each computes its own.
#pragma once
#include <pcl/pcl_base.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include "features3d/features3d_internal.hpp"
#include "mdreg/descriptor.hpp"

namespace mdreg::eval {

using ShotFrames3D = pcl::PointCloud<pcl::ReferenceFrame>;

class ShotFramesScope {
 public:
  explicit ShotFramesScope(const ::mdreg::Cloud3D& cloud);
  ~ShotFramesScope();
  ShotFramesScope(const ShotFramesScope&) = delete;
  ShotFramesScope& operator=(const ShotFramesScope&) = delete;

 private:
  const ::mdreg::Cloud3D* cloud_;
};

// The frames of `points` (the cloud `cloud` describes, as a PCL cloud) at `indices`, `radius_m`.
ShotFrames3D::ConstPtr SharedShotFrames(const ::mdreg::Cloud3D& cloud, const PointCloud3D::ConstPtr& points,
                                        const pcl::IndicesConstPtr& indices, double radius_m);

}  // namespace mdreg::eval
