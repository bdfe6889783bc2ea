// MDv+'s refinement on SE(3) over the matches of the votes it fused (eval/FUSION.md, "Refinement on
// real motion"): one robust least-squares fit of T_sample_from_a to every winning measure's
// correspondences at once: 2D matches as reprojection errors of A's lifted points in the sample
// image or (lift_2d) as distances of the pairs lifted with each frame's depth, 3D matches as point
// distances; each modality (or each measure, scale_per_measure) weighted by its own residual scale.
// The defaults are MDv+'s (MdvPlusOptions' feature_* fields read them from here). Written here rather than
// taken from a library: a six-parameter Gauss-Newton with a Huber loss is a few lines on Eigen,
// and Ceres (the usual choice) is not among our dependencies; OpenCV's solvePnPRefineLM takes
// 2D-3D pairs only, unweighted.
#pragma once
#include <Eigen/Core>
#include <string>
#include <vector>

#include "estimate.hpp"
#include "mdreg/frame.hpp"

namespace mdreg::eval {

struct FeatureRefineOptions {
  double inlier_px = 3.0;     // a 2D pair takes part when it reprojects within this at the start (px)
  double inlier_m = 0.01;     // a 3D pair when it lies within this at the start (m)
  double huber_k = 1.345;     // Huber's constant, in units of each modality's residual scale
  int max_iterations = 50;    // Gauss-Newton steps
  std::size_t min_pairs = 6;  // fewer (2D + 3D, after the inlier test) cannot be trusted
  // 2D matches as point pairs lifted on both sides (each side's own depth, as pose2d "rigid")
  // instead of reprojections into the sample image; they keep a scale of their own.
  bool lift_2d = true;
  // One robust scale per measure's matches rather than per modality: a descriptor whose keypoints
  // are placed less precisely (a coarse pyramid level) then weighs less, by its own residuals.
  bool scale_per_measure = true;
  // Lifted 2D pairs with the depth sensor's noise shape rather than an isotropic one: each point
  // is precise across its viewing ray (sigma = s_px z / f, the keypoint's pixel error) and noisy
  // along it (sigma = s_z z^2, a structured-light or stereo sensor's disparity error), with both
  // scales s_px and s_z estimated per group from the residuals' lateral and axial parts. Far
  // points then still fix the rotation through their bearings instead of being down-weighted as
  // a whole for their depth.
  bool ray_noise_2d = false;
  // Bucketing: the image of A in square cells of this size (px; 0: off), every occupied cell
  // weighing as much as any other in total, whatever the number of matches in it (each pair's
  // weight divided by its cell's count, over all measures). The matches of many descriptors on
  // one textured patch share that patch's errors (blur, depth bias, a rolling shutter's skew), so
  // n of them are not n independent observations. As visual odometry buckets its features.
  double bucket_px = 0;
  // Near-duplicates across descriptors (px; 0: off): a pair whose two ends both lie within this of
  // a pair of another measure (A's point and the sample's point, in their images) observes the
  // same image detail; its errors (that detail's blur, depth bias, a rolling shutter's skew) are
  // shared, so the k measures that found it count as one observation: each of their pairs weighs
  // 1 / k. Unlike bucket_px this merges only what the descriptors found twice, and keeps the
  // geometry of a patch's distinct details.
  double dedup_px = 0;
  // Depth slope (needs the frames): a lifted 2D pair takes its point's depth at the keypoint's
  // pixel, so the keypoint's own pixel error moves that depth by the depth map's local slope
  // there (first-order propagation): on a depth edge, where corners cluster, by centimetres. Each
  // lifted end then carries, along its viewing ray, the variance (delta * slope)^2 on top of the
  // group's isotropic scale, delta being the group's keypoint error (its median reprojection
  // residual in the sample image, per axis) and slope the largest depth step to a valid 4-neighbour
  // (m per px). Measured per pair from the frames; nothing set per data set.
  bool depth_slope = false;
};

struct FeatureRefineResult {
  bool ok = false;
  std::string reason;  // why not, when !ok
  Eigen::Matrix4d T_sample_from_a = Eigen::Matrix4d::Identity();
  std::size_t given_2d = 0, given_3d = 0;  // distinct pairs given (duplicates across measures merged)
  std::size_t kept_2d = 0, kept_3d = 0;    // within the inlier thresholds at the start
  double scale_px = 0, scale_m = 0;        // robust per-axis residual scales at the end
  // With ray_noise_2d, the lifted pairs' largest scales: across the ray (px) and along it (m at 1 m).
  double scale_ray_px = 0, scale_ray_z = 0;
  // Standard deviations of the fit (from the inverse of the weighted normal matrix, residuals at
  // their own scales): rotation (geodesic, deg) and translation (m).
  double sigma_deg = 0, sigma_m = 0;
  // With dedup_px: the pairs' total weight after de-duplication, over their number (1: none merged).
  double dedup_ratio = 1;
  // With depth_slope: the largest group keypoint error (px) and the pairs' median slope term (m).
  double slope_delta_px = 0, slope_median_m = 0;
  int iterations = 0;
  double seconds = 0;
  Json ToJson() const;
};

// Fits T_sample_from_a from `initial` to the pairs of `evidence` (duplicates merged), with the
// sample's intrinsics `k` for the reprojections. Never throws for bad data: ok = false, a reason.
// `a` and `sample` (the frames the pairs came from) are read only for depth_slope, which needs both.
FeatureRefineResult RefineOnFeatures(const std::vector<const FeatureEvidence*>& evidence, const Intrinsics& k,
                                     const Eigen::Matrix4d& initial, const FeatureRefineOptions& options,
                                     const Frame* a = nullptr, const Frame* sample = nullptr);

}  // namespace mdreg::eval
