// ORB (Rublee et al. 2011): OpenCV's, with the features2d.orb_* options; Hamming-matched.
#include <opencv2/features2d.hpp>

#include "driver/config_internal.hpp"
#include "measures/builtin.hpp"

namespace mdreg::eval {
namespace {

class Orb final : public Descriptor2D {
 public:
  explicit Orb(const Features2DOptions& o) : o_(o) {}
  Features2DOut Compute(const Image2D& image) const override {
    // Edge threshold and patch size stay at OpenCV's 31 px; the 2014 code used the defaults.
    auto orb = cv::ORB::create(o_.orb_features, o_.orb_scale_factor, o_.orb_levels, 31, 0, 2, cv::ORB::HARRIS_SCORE, 31,
                               o_.orb_fast_threshold);
    std::vector<cv::KeyPoint> keypoints;
    cv::Mat descriptors;
    orb->detectAndCompute(GrayOf(image), MaskView(image), keypoints, descriptors);
    return ToFeatures2DOut(keypoints, descriptors, DescriptorNorm::kHamming);
  }

 private:
  Features2DOptions o_;
};

}  // namespace

std::shared_ptr<const Descriptor2D> MakeOrb(const EvalConfig& config) {
  return std::make_shared<Orb>(config.impl().features2d);
}

}  // namespace mdreg::eval
