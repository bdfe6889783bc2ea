// ORB (Rublee et al. 2011): OpenCV's, with its options section features2d.orb; Hamming-matched.
#include <cmath>

#include <opencv2/features2d.hpp>

#include "eval_config.hpp"
#include "measures/builtin.hpp"

namespace mdreg::eval {

// features2d.orb: cv::ORB::create's parameters (edge threshold and patch size stay at OpenCV's
// 31 px; the 2014 code used the defaults).
struct OrbOptions {
  int features = 500;
  float scale_factor = 1.2f;
  int levels = 8;
  int fast_threshold = 20;
  void Check() const {
    RequireOption(features >= 1, "features2d.orb.features", features, "must be >= 1");
    RequireOption(scale_factor > 1.0f && std::isfinite(scale_factor), "features2d.orb.scale_factor", scale_factor,
                  "must be > 1");
    RequireOption(levels >= 1, "features2d.orb.levels", levels, "must be >= 1");
    RequireOption(fast_threshold >= 1 && fast_threshold <= 255, "features2d.orb.fast_threshold", fast_threshold,
                  "must be in 1..255");
  }
  template <class Self, class Visitor>  // each field once (options.hpp)
  static void VisitFields(Self& s, Visitor&& v) {
    v("features", s.features);
    v("scale_factor", s.scale_factor);
    v("levels", s.levels);
    v("fast_threshold", s.fast_threshold);
  }
};

namespace {

class Orb final : public Descriptor2D {
 public:
  explicit Orb(const OrbOptions& o) : o_(o) {}
  Features2DOut Compute(const Image2D& image) const override {
    auto orb = cv::ORB::create(o_.features, o_.scale_factor, o_.levels, 31, 0, 2, cv::ORB::HARRIS_SCORE, 31,
                               o_.fast_threshold);
    return DetectAndCompute(*orb, image, DescriptorNorm::kHamming);
  }

 private:
  OrbOptions o_;
};

}  // namespace

std::shared_ptr<const OptionsSection> OrbSection() { return OptionsSection::Of<OrbOptions>("features2d.orb"); }

std::shared_ptr<const Descriptor2D> MakeOrb(const EvalConfig& config) {
  return std::make_shared<Orb>(config.impl().sections.at("features2d.orb").As<OrbOptions>());
}

}  // namespace mdreg::eval
