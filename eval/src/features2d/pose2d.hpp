// 6-DoF motion from 2D matches (issue 11): A's keypoints lifted with A's depth, then either PnP on
// the sample's pixels or a rigid fit on keypoints lifted on both sides. The homography
// (ransac2d.cpp) stays the in-plane headline; this gives every 2D measure a pose on every sample.
// Internal to eval (OpenCV types allowed); deterministic for a given seed.
#pragma once
#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

#include "estimate.hpp"
#include "mdreg/frame.hpp"
#include "options.hpp"

namespace mdreg::eval {

// pnp: OpenCV's solvePnPRansac with MAGSAC++ (seeded), refined by Levenberg-Marquardt on the
// inliers; rigid: mdreg's seeded rigid RANSAC (EstimateRigidFromPairs) on both sides' lifted points.
enum class Pose2D { kPnp, kRigid };
template <>
struct EnumNames<Pose2D> {
  static constexpr const char* kNames[] = {"pnp", "rigid"};
};

struct Pose2DOptions {
  Pose2D method = Pose2D::kRigid;  // chosen by measurement (eval/METRICS.md, "2D poses")
  double threshold_px = 3.0;       // pnp: reprojection inlier threshold
  double rigid_threshold_m = 0;    // rigid: inlier distance; 0 = the scene's 3D RANSAC threshold
  int max_iterations = 2000;
  double confidence = 0.999;
  bool refine = true;             // pnp: LM refinement of the pose on the inliers
  std::uint64_t random_seed = 1;  // derived per sample and measure by the evaluator
  void Check() const;
  Json ToJson() const { return FieldsToJson(*this); }
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("method", s.method);
    v("threshold_px", s.threshold_px);
    v("rigid_threshold_m", s.rigid_threshold_m);
    v("max_iterations", s.max_iterations);
    v("confidence", s.confidence);
    v("refine", s.refine);
  }
};

// The camera-frame point seen at sub-pixel p: the depth z of the nearest pixel, back-projected
// through p with the frame's intrinsics ((u - cx) z / fx, (v - cy) z / fy, z). NaN when that pixel
// has no depth or p is outside the image.
Eigen::Vector3d LiftPixel(const Frame& frame, const cv::Point2f& p);

// The pose of pairs pts_a[i] (pixels of model frame a) -> pts_b[i] (pixels of sample frame b).
// rigid_threshold_m: used when options.rigid_threshold_m is 0. Fills ok/reason, T_sample_from_a,
// has_pose, rotation_deg (about the optical axis, informative), correspondences (pairs with depth),
// inliers, inlier_rate, iterations, residual_rms (px for pnp, m for rigid), inlier_spread (same
// unit: RMS distance of the inlier a-pixels, or a-points, from their centroid), details (method,
// pairs_without_depth, translation sigma). Never throws for bad data.
Estimate EstimatePose2D(const std::vector<cv::Point2f>& pts_a, const std::vector<cv::Point2f>& pts_b, const Frame& a,
                        const Frame& b, const Pose2DOptions& options, double rigid_threshold_m);

}  // namespace mdreg::eval
