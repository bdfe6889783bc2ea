// Feature extraction for the 2D measures and the image helpers.
#include <opencv2/core/utils/logger.hpp>
#include "features2d/features2d.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <sstream>
#include <tuple>

#include "mdreg/error.hpp"

namespace mdreg::eval {
namespace {

template <typename T>
void Require(bool ok, const char* field, const T& value, const char* rule) {
  if (ok) return;
  std::ostringstream msg;
  msg << "Features2DOptions." << field << " = " << value << ": " << rule;
  throw Error(msg.str());
}

// A total order on keypoints that does not depend on how a detector split its work.
bool KeypointLess(const cv::KeyPoint& p, const cv::KeyPoint& q) {
  return std::tie(p.pt.y, p.pt.x, p.size, p.angle, p.response, p.octave, p.class_id) <
         std::tie(q.pt.y, q.pt.x, q.size, q.angle, q.response, q.octave, q.class_id);
}

// Reorders keypoints canonically and drops those outside `mask` (at their rounded position),
// keeping the descriptor rows aligned.
void Canonicalise(const cv::Mat& mask, std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors) {
  std::vector<int> order;
  order.reserve(keypoints->size());
  for (int i = 0; i < static_cast<int>(keypoints->size()); ++i) {
    const cv::Point2f& pt = (*keypoints)[i].pt;
    if (!std::isfinite(pt.x) || !std::isfinite(pt.y)) continue;
    if (!mask.empty()) {
      const int u = cvRound(pt.x), v = cvRound(pt.y);
      if (u < 0 || v < 0 || u >= mask.cols || v >= mask.rows || !mask.at<std::uint8_t>(v, u)) continue;
    }
    order.push_back(i);
  }
  std::stable_sort(order.begin(), order.end(),
                   [&](int i, int j) { return KeypointLess((*keypoints)[i], (*keypoints)[j]); });
  std::vector<cv::KeyPoint> kept(order.size());
  cv::Mat rows(static_cast<int>(order.size()), descriptors->cols, descriptors->type());
  for (std::size_t k = 0; k < order.size(); ++k) {
    kept[k] = (*keypoints)[order[k]];
    if (!descriptors->empty()) descriptors->row(order[k]).copyTo(rows.row(static_cast<int>(k)));
  }
  keypoints->swap(kept);
  *descriptors = descriptors->empty() ? cv::Mat() : rows;
}

cv::Mat ErodedMask(const cv::Mat& mask, int erode_px) {
  if (mask.empty()) return {};
  cv::Mat binary = mask != 0;
  if (erode_px <= 0) return binary;
  // Outside the image counts as valid: the detectors keep their own distance to the border.
  cv::Mat kernel = cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * erode_px + 1, 2 * erode_px + 1});
  cv::Mat eroded;
  cv::erode(binary, eroded, kernel, {-1, -1}, 1, cv::BORDER_CONSTANT, cv::Scalar(255));
  return eroded;
}

}  // namespace

void Features2DOptions::Check() const {
  Require(mask_erode_px >= 0 && mask_erode_px <= 100, "mask_erode_px", mask_erode_px, "must be in 0..100");
}

Features2D ComputeFeatures2D(const Descriptor2D& descriptor, const cv::Mat& rgb, const cv::Mat& mask,
                             const Features2DOptions& options) {
  options.Check();
  if (rgb.empty() || rgb.type() != CV_8UC3) {
    throw Error("ComputeFeatures2D: rgb must be a non-empty CV_8UC3 image (got type " + std::to_string(rgb.type()) +
                ")");
  }
  if (!mask.empty() && (mask.type() != CV_8UC1 || mask.size() != rgb.size())) {
    throw Error("ComputeFeatures2D: mask must be empty or CV_8UC1 of the image size");
  }
  const auto start = std::chrono::steady_clock::now();
  const cv::Mat image = rgb.isContinuous() ? rgb : rgb.clone();
  const cv::Mat detect_mask = ErodedMask(mask, options.mask_erode_px);
  Image2D view;
  view.width = image.cols;
  view.height = image.rows;
  view.rgb = image.ptr<std::uint8_t>();
  view.mask = detect_mask.empty() ? nullptr : detect_mask.ptr<std::uint8_t>();
  Features2DOut found = descriptor.Compute(view);

  // What the interface promises, checked before anything is read from it.
  const std::size_t n = found.keypoints.size();
  const bool l2 = found.norm == DescriptorNorm::kL2;
  if (n > 0 && found.dims <= 0)
    throw Error("descriptor returned " + std::to_string(n) + " keypoints but dims = " + std::to_string(found.dims) +
                " (expected dims >= 1)");
  const std::size_t want = n * static_cast<std::size_t>(std::max(found.dims, 0));
  const std::size_t have = l2 ? found.f32.size() : found.u8.size();
  if (have != want)
    throw Error(std::string("descriptor returned ") + std::to_string(have) + (l2 ? " floats" : " bytes") + " for " +
                std::to_string(n) + " keypoints x " + std::to_string(found.dims) + " dims (expected " +
                std::to_string(want) + ")");
  for (std::size_t i = 0; i < n; ++i) {
    const Keypoint2D& k = found.keypoints[i];
    if (!std::isfinite(k.x) || !std::isfinite(k.y))
      throw Error("descriptor returned a non-finite keypoint (" + std::to_string(k.x) + ", " + std::to_string(k.y) +
                  ") at row " + std::to_string(i));
  }
  Features2D out;
  out.norm_type = l2 ? cv::NORM_L2 : cv::NORM_HAMMING;
  out.keypoints.reserve(n);
  for (const Keypoint2D& k : found.keypoints)
    out.keypoints.emplace_back(cv::Point2f(k.x, k.y), k.size, k.angle, k.response, k.octave, k.class_id);
  if (n > 0) {
    const int rows = static_cast<int>(n);
    out.descriptors = l2 ? cv::Mat(rows, found.dims, CV_32F, found.f32.data()).clone()
                         : cv::Mat(rows, found.dims, CV_8U, found.u8.data()).clone();
  }
  Canonicalise(detect_mask, &out.keypoints, &out.descriptors);
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return out;
}

Features2DOut DetectAndCompute(cv::Feature2D& detector, const Image2D& image, DescriptorNorm norm) {
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  detector.detectAndCompute(GrayOf(image), MaskView(image), keypoints, descriptors);
  return ToFeatures2DOut(keypoints, descriptors, norm);
}

Features2DOut ToFeatures2DOut(const std::vector<cv::KeyPoint>& keypoints, const cv::Mat& descriptors,
                              DescriptorNorm norm) {
  if (!descriptors.empty() && descriptors.rows != static_cast<int>(keypoints.size()))
    throw Error("descriptor rows (" + std::to_string(descriptors.rows) + ") do not match keypoints (" +
                std::to_string(keypoints.size()) + ")");
  const int want_type = norm == DescriptorNorm::kL2 ? CV_32F : CV_8U;
  if (!descriptors.empty() && descriptors.type() != want_type)
    throw Error("descriptor matrix type " + std::to_string(descriptors.type()) + " does not fit its norm");
  Features2DOut out;
  out.norm = norm;
  if (descriptors.empty()) return out;  // no keypoints found
  out.dims = descriptors.cols;
  for (const cv::KeyPoint& k : keypoints)
    out.keypoints.push_back({k.pt.x, k.pt.y, k.size, k.angle, k.response, k.octave, k.class_id});
  const cv::Mat rows = descriptors.isContinuous() ? descriptors : descriptors.clone();
  if (norm == DescriptorNorm::kL2)
    out.f32.assign(rows.ptr<float>(), rows.ptr<float>() + rows.total());
  else
    out.u8.assign(rows.ptr<std::uint8_t>(), rows.ptr<std::uint8_t>() + rows.total());
  return out;
}

cv::Mat RgbView(const Image2D& image) {
  return cv::Mat(image.height, image.width, CV_8UC3, const_cast<std::uint8_t*>(image.rgb));
}

cv::Mat MaskView(const Image2D& image) {
  if (!image.mask) return {};
  return cv::Mat(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.mask));
}

cv::Mat GrayOf(const Image2D& image) {
  cv::Mat gray;
  cv::cvtColor(RgbView(image), gray, cv::COLOR_RGB2GRAY);
  return gray;
}

cv::Mat RgbMat(const Frame& frame) {
  frame.Check("RgbMat");
  cv::Mat wrapped(frame.height, frame.width, CV_8UC3, const_cast<std::uint8_t*>(frame.rgb.data()));
  return wrapped.clone();
}

cv::Mat GrayMat(const Frame& frame) {
  cv::Mat gray;
  cv::cvtColor(RgbMat(frame), gray, cv::COLOR_RGB2GRAY);
  return gray;
}

cv::Mat RotatedImageMask(const Intrinsics& intrinsics, int width, int height, double rotation_deg) {
  if (width <= 0 || height <= 0) throw Error("RotatedImageMask: empty image size");
  cv::Mat mask(height, width, CV_8UC1);
  // Inverse map: p = K Rz(-angle) K^-1 q.
  const double t = -rotation_deg * M_PI / 180.0, c = std::cos(t), s = std::sin(t);
  const double fx = intrinsics.fx, fy = intrinsics.fy, cx = intrinsics.cx, cy = intrinsics.cy;
  for (int v = 0; v < height; ++v) {
    std::uint8_t* row = mask.ptr<std::uint8_t>(v);
    const double y = (v - cy) / fy;
    for (int u = 0; u < width; ++u) {
      const double x = (u - cx) / fx;
      const double us = fx * (c * x - s * y) + cx, vs = fy * (s * x + c * y) + cy;
      // As mdreg::RotateFrame: bilinear resampling needs the source inside the pixel-centre grid.
      row[u] = (us >= 0.0 && vs >= 0.0 && us <= width - 1 && vs <= height - 1) ? 255 : 0;
    }
  }
  return mask;
}

void SetOpenCvLogQuiet(bool quiet) {
  // INFO and below would go to stdout (OpenCV's writer); WARNING and ERROR go to stderr.
  cv::utils::logging::setLogLevel(quiet ? cv::utils::logging::LOG_LEVEL_ERROR : cv::utils::logging::LOG_LEVEL_WARNING);
}

void SetOpenCvThreads(int threads) {
  if (cv::getNumThreads() != threads) cv::setNumThreads(threads);
}

}  // namespace mdreg::eval
