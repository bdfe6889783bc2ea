// Feature extraction for the 2D measures and the image helpers.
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
  std::stable_sort(order.begin(), order.end(), [&](int i, int j) {
    return KeypointLess((*keypoints)[i], (*keypoints)[j]);
  });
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
  Require(sift_features >= 0, "sift_features", sift_features, "must be >= 0 (0: all)");
  Require(sift_octave_layers >= 1, "sift_octave_layers", sift_octave_layers, "must be >= 1");
  Require(sift_contrast_threshold > 0 && std::isfinite(sift_contrast_threshold),
          "sift_contrast_threshold", sift_contrast_threshold, "must be > 0");
  Require(sift_edge_threshold > 0 && std::isfinite(sift_edge_threshold), "sift_edge_threshold",
          sift_edge_threshold, "must be > 0");
  Require(sift_sigma > 0 && std::isfinite(sift_sigma), "sift_sigma", sift_sigma, "must be > 0");
  Require(orb_features >= 1, "orb_features", orb_features, "must be >= 1");
  Require(orb_scale_factor > 1.0f && std::isfinite(orb_scale_factor), "orb_scale_factor",
          orb_scale_factor, "must be > 1");
  Require(orb_levels >= 1, "orb_levels", orb_levels, "must be >= 1");
  Require(orb_fast_threshold >= 1 && orb_fast_threshold <= 255, "orb_fast_threshold",
          orb_fast_threshold, "must be in 1..255");
  Require(brisk_threshold >= 1 && brisk_threshold <= 255, "brisk_threshold", brisk_threshold,
          "must be in 1..255");
  Require(brisk_octaves >= 0, "brisk_octaves", brisk_octaves, "must be >= 0");
  Require(mask_erode_px >= 0 && mask_erode_px <= 100, "mask_erode_px", mask_erode_px,
          "must be in 0..100");
#ifdef MDREG_HAVE_SURF
  surf.Check();
#endif
}

Json Features2DOptions::ToJson() const {
  return Json{{"sift_features", sift_features},
              {"sift_octave_layers", sift_octave_layers},
              {"sift_contrast_threshold", sift_contrast_threshold},
              {"sift_edge_threshold", sift_edge_threshold},
              {"sift_sigma", sift_sigma},
              {"orb_features", orb_features},
              {"orb_scale_factor", orb_scale_factor},
              {"orb_levels", orb_levels},
              {"orb_fast_threshold", orb_fast_threshold},
              {"brisk_threshold", brisk_threshold},
              {"brisk_octaves", brisk_octaves},
              {"surf",
               {{"hessian_threshold", surf.hessian_threshold},
                {"octaves", surf.octaves},
                {"intervals", surf.intervals},
                {"init_sample", surf.init_sample},
                {"extended", surf.extended},
                {"upright", surf.upright},
                {"max_features", surf.max_features}}},
              {"mask_erode_px", mask_erode_px}};
}

Features2D ComputeFeatures2D(int measure_id, const cv::Mat& rgb, const cv::Mat& mask,
                             const Features2DOptions& options) {
  options.Check();
  if (rgb.empty() || rgb.type() != CV_8UC3) {
    throw Error("ComputeFeatures2D: rgb must be a non-empty CV_8UC3 image (got type " +
                std::to_string(rgb.type()) + ")");
  }
  if (!mask.empty() && (mask.type() != CV_8UC1 || mask.size() != rgb.size())) {
    throw Error("ComputeFeatures2D: mask must be empty or CV_8UC1 of the image size");
  }
  const auto start = std::chrono::steady_clock::now();
  cv::Mat gray;
  cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
  const cv::Mat detect_mask = ErodedMask(mask, options.mask_erode_px);

  Features2D out;
  switch (measure_id) {
    case kSift: {
      auto sift = cv::SIFT::create(options.sift_features, options.sift_octave_layers,
                                   options.sift_contrast_threshold, options.sift_edge_threshold,
                                   options.sift_sigma);
      sift->detectAndCompute(gray, detect_mask, out.keypoints, out.descriptors);
      out.norm_type = cv::NORM_L2;
      break;
    }
    case kSurf: {
#ifdef MDREG_HAVE_SURF
      DetectAndComputeSurf(gray, detect_mask, options.surf, &out.keypoints, &out.descriptors);
      out.norm_type = cv::NORM_L2;
      break;
#else
      throw Error("ComputeFeatures2D: SURF is not built (eval/src/surf missing)");
#endif
    }
    case kOrb: {
      // Edge threshold and patch size stay at OpenCV's 31 px; the 2014 code used the defaults.
      auto orb = cv::ORB::create(options.orb_features, options.orb_scale_factor, options.orb_levels,
                                 31, 0, 2, cv::ORB::HARRIS_SCORE, 31, options.orb_fast_threshold);
      orb->detectAndCompute(gray, detect_mask, out.keypoints, out.descriptors);
      out.norm_type = cv::NORM_HAMMING;
      break;
    }
    case kBrisk: {
      auto brisk = cv::BRISK::create(options.brisk_threshold, options.brisk_octaves);
      brisk->detectAndCompute(gray, detect_mask, out.keypoints, out.descriptors);
      out.norm_type = cv::NORM_HAMMING;
      break;
    }
    default:
      throw Error("ComputeFeatures2D: measure id " + std::to_string(measure_id) +
                  " is not a 2D descriptor (SIFT 0, SURF 1, ORB 2, BRISK 3)");
  }
  if (!out.descriptors.empty() && out.descriptors.rows != static_cast<int>(out.keypoints.size())) {
    throw Error("ComputeFeatures2D: descriptor rows do not match keypoints for measure " +
                std::to_string(measure_id));
  }
  Canonicalise(detect_mask, &out.keypoints, &out.descriptors);
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return out;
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

}  // namespace mdreg::eval
