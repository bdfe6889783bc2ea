// SHOT1344 (Tombari et al. 2011): PCL's colour SHOT (shape + CIELab texture), with the scene's
// descriptor radius.
#include <pcl/features/shot.h>

#include "measures/builtin.hpp"
#include "measures/pcl_describe.hpp"

namespace mdreg::eval {
namespace {

class Shot1344 final : public Descriptor3D {
 public:
  Descriptors3DOut Compute(const Cloud3D& cloud) const override {
    pcl::SHOTColorEstimation<pcl::PointXYZRGBA, pcl::Normal, pcl::SHOT1344> est;
    return DescribeWithPcl<decltype(est), pcl::SHOT1344, 1344>(
        est, cloud, cloud.descriptor_radius_m,
        [&](decltype(est)& e, const PointCloud3D::ConstPtr& points, const pcl::IndicesConstPtr& indices) {
          e.setInputReferenceFrames(SharedShotFrames(cloud, points, indices, cloud.descriptor_radius_m));
        });
  }
};

}  // namespace

std::shared_ptr<const Descriptor3D> MakeShot1344(const EvalConfig&) { return std::make_shared<Shot1344>(); }

}  // namespace mdreg::eval
