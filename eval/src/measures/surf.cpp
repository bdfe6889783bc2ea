// SURF (Bay et al. 2008): our own implementation (eval/src/surf; Debian's OpenCV has no
// xfeatures2d), with its options section features2d.surf (SurfOptions, beside the extractor).
#include "eval_config.hpp"
#include "measures/builtin.hpp"
#include "surf/surf.hpp"

namespace mdreg::eval {
namespace {

class Surf final : public Descriptor2D {
 public:
  explicit Surf(const SurfOptions& o) : o_(o) {}
  Features2DOut Compute(const Image2D& image) const override {
    std::vector<cv::KeyPoint> keypoints;
    cv::Mat descriptors;
    DetectAndComputeSurf(GrayOf(image), MaskView(image), o_, &keypoints, &descriptors);
    return ToFeatures2DOut(keypoints, descriptors, DescriptorNorm::kL2);
  }

 private:
  SurfOptions o_;
};

}  // namespace

std::shared_ptr<const OptionsSection> SurfSection() { return OptionsSection::Of<SurfOptions>("features2d.surf"); }

std::shared_ptr<const Descriptor2D> MakeSurf(const EvalConfig& config) {
  return std::make_shared<Surf>(config.impl().sections.at("features2d.surf").As<SurfOptions>());
}

}  // namespace mdreg::eval
