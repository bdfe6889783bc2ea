// BRISK (Leutenegger et al. 2011): OpenCV's, with its options section features2d.brisk;
// Hamming-matched.
#include <opencv2/features2d.hpp>

#include "eval_config.hpp"
#include "measures/builtin.hpp"

namespace mdreg::eval {

// features2d.brisk: cv::BRISK::create's parameters.
struct BriskOptions {
  int threshold = 30;  // FAST/AGAST score
  int octaves = 3;
  void Check() const {
    RequireOption(threshold >= 1 && threshold <= 255, "features2d.brisk.threshold", threshold, "must be in 1..255");
    RequireOption(octaves >= 0, "features2d.brisk.octaves", octaves, "must be >= 0");
  }
  template <class Self, class Visitor>  // each field once (options.hpp)
  static void VisitFields(Self& s, Visitor&& v) {
    v("threshold", s.threshold);
    v("octaves", s.octaves);
  }
};

namespace {

class Brisk final : public Descriptor2D {
 public:
  explicit Brisk(const BriskOptions& o) : o_(o) {}
  Features2DOut Compute(const Image2D& image) const override {
    auto brisk = cv::BRISK::create(o_.threshold, o_.octaves);
    return DetectAndCompute(*brisk, image, DescriptorNorm::kHamming);
  }

 private:
  BriskOptions o_;
};

}  // namespace

std::shared_ptr<const OptionsSection> BriskSection() { return OptionsSection::Of<BriskOptions>("features2d.brisk"); }

std::shared_ptr<const Descriptor2D> MakeBrisk(const EvalConfig& config) {
  return std::make_shared<Brisk>(config.impl().sections.at("features2d.brisk").As<BriskOptions>());
}

}  // namespace mdreg::eval
