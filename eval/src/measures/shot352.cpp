// SHOT352 (Tombari et al. 2010): PCL's shape-only SHOT, with the scene's descriptor radius.
#include <pcl/features/shot.h>

#include "measures/builtin.hpp"
#include "measures/pcl_describe.hpp"

namespace mdreg::eval {
namespace {

class Shot352 final : public Descriptor3D {
 public:
  Descriptors3DOut Compute(const Cloud3D& cloud) const override {
    pcl::SHOTEstimation<pcl::PointXYZRGBA, pcl::Normal, pcl::SHOT352> est;
    return DescribeWithPcl<decltype(est), pcl::SHOT352, 352>(
        est, cloud, cloud.descriptor_radius_m,
        [&](decltype(est)& e, const PointCloud3D::ConstPtr& points, const pcl::IndicesConstPtr& indices) {
          e.setInputReferenceFrames(SharedShotFrames(cloud, points, indices, cloud.descriptor_radius_m));
        });
  }
};

}  // namespace

std::shared_ptr<const Descriptor3D> MakeShot352(const EvalConfig&) { return std::make_shared<Shot352>(); }

}  // namespace mdreg::eval
