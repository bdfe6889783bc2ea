// SIFT (Lowe 2004): OpenCV's detector and descriptor, with its options section features2d.sift.
#include <cmath>

#include <opencv2/features2d.hpp>

#include "eval_config.hpp"
#include "measures/builtin.hpp"

namespace mdreg::eval {

// features2d.sift: cv::SIFT::create's parameters.
struct SiftOptions {
  int features = 0;  // 0: all
  int octave_layers = 3;
  double contrast_threshold = 0.04;
  double edge_threshold = 10;
  double sigma = 1.6;
  void Check() const {
    RequireOption(features >= 0, "features2d.sift.features", features, "must be >= 0 (0: all)");
    RequireOption(octave_layers >= 1, "features2d.sift.octave_layers", octave_layers, "must be >= 1");
    RequireOption(contrast_threshold > 0 && std::isfinite(contrast_threshold), "features2d.sift.contrast_threshold",
                  contrast_threshold, "must be > 0");
    RequireOption(edge_threshold > 0 && std::isfinite(edge_threshold), "features2d.sift.edge_threshold", edge_threshold,
                  "must be > 0");
    RequireOption(sigma > 0 && std::isfinite(sigma), "features2d.sift.sigma", sigma, "must be > 0");
  }
  template <class Self, class Visitor>  // each field once (options.hpp)
  static void VisitFields(Self& s, Visitor&& v) {
    v("features", s.features);
    v("octave_layers", s.octave_layers);
    v("contrast_threshold", s.contrast_threshold);
    v("edge_threshold", s.edge_threshold);
    v("sigma", s.sigma);
  }
};

namespace {

class Sift final : public Descriptor2D {
 public:
  explicit Sift(const SiftOptions& o) : o_(o) {}
  Features2DOut Compute(const Image2D& image) const override {
    auto sift = cv::SIFT::create(o_.features, o_.octave_layers, o_.contrast_threshold, o_.edge_threshold, o_.sigma);
    return DetectAndCompute(*sift, image, DescriptorNorm::kL2);
  }

 private:
  SiftOptions o_;
};

}  // namespace

std::shared_ptr<const OptionsSection> SiftSection() { return OptionsSection::Of<SiftOptions>("features2d.sift"); }

std::shared_ptr<const Descriptor2D> MakeSift(const EvalConfig& config) {
  return std::make_shared<Sift>(config.impl().sections.at("features2d.sift").As<SiftOptions>());
}

}  // namespace mdreg::eval
