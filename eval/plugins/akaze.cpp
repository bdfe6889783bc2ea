// An example descriptor plugin: AKAZE (Alcantarilla et al. 2013) from OpenCV's features2d, as a
// 2D measure named "AKAZE". Built as build/lib/libmdreg_akaze.so; load it with
//   mdreg-eval --plugin build/lib/libmdreg_akaze.so ...
// It uses only the descriptor interface (mdreg/descriptor.hpp) and OpenCV: a plugin of your own
// looks the same (eval/PLUGINS.md).
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "mdreg/descriptor.hpp"

namespace {

class Akaze final : public mdreg::Descriptor2D {
 public:
  mdreg::Features2DOut Compute(const mdreg::Image2D& image) const override {
    const cv::Mat rgb(image.height, image.width, CV_8UC3, const_cast<std::uint8_t*>(image.rgb));
    cv::Mat gray;
    cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
    cv::Mat mask;
    if (image.mask) mask = cv::Mat(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.mask));
    // OpenCV's defaults: MLDB binary descriptors (61 bytes), Hamming-matched.
    std::vector<cv::KeyPoint> keypoints;
    cv::Mat descriptors;
    cv::AKAZE::create()->detectAndCompute(gray, mask, keypoints, descriptors);
    mdreg::Features2DOut out;
    out.norm = mdreg::DescriptorNorm::kHamming;
    if (descriptors.empty()) return out;
    out.dims = descriptors.cols;
    for (const cv::KeyPoint& k : keypoints)
      out.keypoints.push_back({k.pt.x, k.pt.y, k.size, k.angle, k.response, k.octave, k.class_id});
    out.u8.assign(descriptors.ptr<std::uint8_t>(), descriptors.ptr<std::uint8_t>() + descriptors.total());
    return out;
  }
};

}  // namespace

MDREG_DESCRIPTOR_PLUGIN(registrar) { registrar.Add2D("AKAZE", std::make_shared<Akaze>()); }
