// Fusion of the per-measure estimates into one rotation: the 2014 report's multi-descriptor voting
// (MDv, id 10, kept faithful, weaknesses included) and our MDv+ (id 11): order-independent mode
// seeking over uncertainty-weighted votes, both modalities required, refined by point-to-plane ICP.
// Angles in degrees about the optical axis, differences always wrapped to (-180, 180].
#pragma once
#include <cstddef>
#include <vector>

#include "estimate.hpp"
#include "fusion/feature_refine.hpp"
#include "mdreg/frame.hpp"
#include "mdreg/icp.hpp"
#include "mdreg/metadata.hpp"
#include "options.hpp"

namespace mdreg::eval {

struct VoteOptions {
  double vote_threshold_deg = 0.2;  // a vote joins a cluster whose first vote is this close
  std::size_t min_inliers = 4;      // an estimate votes only with at least this many inliers
  // 6-DoF (view samples) only: the first vote's translation must be this close too (m).
  double translation_threshold_m = 0.05;
  void Check() const;
  Json ToJson() const { return FieldsToJson(*this); }
  template <class Self, class Visitor>  // each field once (options.hpp)
  static void VisitFields(Self& s, Visitor&& v) {
    v("vote_threshold_deg", s.vote_threshold_deg);
    v("min_inliers", s.min_inliers);
    v("translation_threshold_m", s.translation_threshold_m);
  }
};

struct VoteCluster {
  std::vector<int> members;  // measure ids, in vote order (MDv) or in id order (MDv+)
  double first_deg = 0;      // the anchor members were compared with: MDv's first vote,
                             // MDv+'s density mode
  double mean_deg = 0;       // MDv: plain mean; MDv+: inverse-variance weighted mean
  double spread_deg = 0;     // RMS (MDv+: weighted RMS) deviation of the members from mean_deg
  bool has_2d = false;
  bool has_3d = false;
  std::vector<double> weights;  // per member, summing to 1 (MDv: all equal)
  double density = 0;           // MDv+ only: kernel density at the mode (votes per degree)
  // 6-DoF votes only (has_pose): the cluster's mean motion and the RMS translation deviation of
  // its members; first_deg / mean_deg are then the rotation angles (geodesic magnitudes) of the
  // anchor and the mean, spread_deg the RMS geodesic deviation of the members from the mean.
  bool six_dof = false;
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  double spread_m = 0;
  Json ToJson() const;
};

struct FusionResult {
  Estimate estimate;
  std::vector<VoteCluster> clusters;
  int winner = -1;  // index into clusters, -1 when no cluster qualifies
  Json ToJson() const;
};

// MDv exactly as the report: every ok, non-fused estimate with >= min_inliers inliers and a finite
// rotation votes, in measure-id order; a vote joins the FIRST cluster whose FIRST vote is within
// vote_threshold_deg, else starts a new one; the winner is the largest cluster holding both 2D and
// 3D votes (ties: lower spread, then the earlier cluster); MDv is the plain mean of the winner.
// estimate: measure_id kMdv, correspondences = votes, inliers = winner size, T = Rz(mean),
// details = options, votes, clusters, winner. No qualifying cluster: ok = false with a reason.
FusionResult MultiDescriptorVote(const std::vector<Estimate>& estimates, const VoteOptions& options);

struct MdvPlusOptions {
  std::size_t min_inliers = 4;  // as MDv: fewer inliers carry no usable rotation
  // Each vote is a Gaussian of width s = sqrt(sigma^2 + bandwidth^2) (deg); the modes of the sum
  // are found by mean shift from every vote. bandwidth: about the error of a correct unrefined
  // vote, well below the distance of an outlier (eval/FUSION.md).
  double bandwidth_deg = 0.1;
  double gate_sigma = 3.0;  // a vote belongs to a mode when |vote - mode| <= gate_sigma * s
  // sigma = scale * residual_rms / (inlier_spread * sqrt(inliers)) rad -> deg, at least the floor.
  double sigma_floor_deg = 0.01;  // no unrefined vote is trusted below this
  double sigma_scale_2d = 1.0;    // calibration factors (predicted vs measured error)
  double sigma_scale_3d = 1.0;
  double default_sigma_2d_deg = 0.1;  // for a vote without residual/spread/inliers
  double default_sigma_3d_deg = 0.3;
  bool require_both_modalities = true;  // when both modalities voted at all
  // Refinement of the fused motion on the clouds (model -> sample). The core's ICP defaults:
  // pixel_step 2 measured 0.0065/0.021 deg mean/max vs 0.013/0.054 for pixel_step 4 (eval/FUSION.md).
  bool refine = true;
  IcpOptions icp;
  double max_refinement_shift_deg = 0.5;  // ICP may move the angle this far from the fused one
  double min_refinement_fitness = 0.3;    // fraction of model points with a partner
  // 6-DoF (view samples, MdvPlus6D): the translation part of each vote's kernel, its floor and
  // default, and how far ICP may move the fused translation.
  double bandwidth_m = 0.01;
  double sigma_floor_m = 0.001;
  double default_sigma_t_m = 0.02;
  double max_refinement_shift_m = 0.05;
  // ICP iterations at least this on 6-DoF samples: a pose fused from 6-DoF votes starts farther
  // from the optimum than an in-plane one (32 view samples of milk and grabber1: 40 iterations
  // left 5 of 32 unconverged, mean RRE 0.040 deg; 100 left 2, 0.033 deg).
  int view_icp_iterations = 100;
  // 6-DoF only: before ICP, one robust fit to the matches of every vote in the winning mode
  // (fusion/feature_refine.hpp; by default 2D matches lifted on both sides and 3D pairs, each vote's
  // at its own robust scale), accepted when it stays within gate_sigma x the votes' agreement; ICP
  // is then held to gate_sigma x the fit's own deviations (eval/FUSION.md).
  bool refine_features = true;
  double feature_inlier_px =
      FeatureRefineOptions{}.inlier_px;  // a 2D match joins the fit when it reprojects within this (px)
  double feature_inlier_m = 0;           // a 3D match when within this (m); 0: the scene's 3D RANSAC threshold
  bool feature_lift_2d =
      FeatureRefineOptions{}.lift_2d;  // 2D matches as lifted point pairs (both depths), not reprojections
  bool feature_scale_per_measure =
      FeatureRefineOptions{}.scale_per_measure;  // each vote's matches at their own robust scale
  bool feature_ray_noise =
      FeatureRefineOptions{}.ray_noise_2d;  // lifted 2D pairs precise across their rays, noisy along them
  double feature_bucket_px =
      FeatureRefineOptions{}.bucket_px;  // cells of A's image of equal total weight in the fit (px; 0: off)
  double feature_dedup_px =
      FeatureRefineOptions{}.dedup_px;  // pairs of k measures within this at both ends weigh 1/k (px; 0: off)
  bool feature_depth_slope =
      FeatureRefineOptions{}.depth_slope;  // lifted ends noisy along their rays by keypoint error x depth slope
  void Check() const;
  Json ToJson() const { return FieldsToJson(*this); }
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("min_inliers", s.min_inliers);
    v("bandwidth_deg", s.bandwidth_deg);
    v("gate_sigma", s.gate_sigma);
    v("sigma_floor_deg", s.sigma_floor_deg);
    v("sigma_scale_2d", s.sigma_scale_2d);
    v("sigma_scale_3d", s.sigma_scale_3d);
    v("default_sigma_2d_deg", s.default_sigma_2d_deg);
    v("default_sigma_3d_deg", s.default_sigma_3d_deg);
    v("require_both_modalities", s.require_both_modalities);
    v("refine", s.refine);
    v("max_refinement_shift_deg", s.max_refinement_shift_deg);
    v("min_refinement_fitness", s.min_refinement_fitness);
    v("bandwidth_m", s.bandwidth_m);
    v("sigma_floor_m", s.sigma_floor_m);
    v("default_sigma_t_m", s.default_sigma_t_m);
    v("max_refinement_shift_m", s.max_refinement_shift_m);
    v("view_icp_iterations", s.view_icp_iterations);
    v("refine_features", s.refine_features);
    v("feature_inlier_px", s.feature_inlier_px);
    v("feature_inlier_m", s.feature_inlier_m);
    v("feature_lift_2d", s.feature_lift_2d);
    v("feature_scale_per_measure", s.feature_scale_per_measure);
    v("feature_ray_noise", s.feature_ray_noise);
    v("feature_bucket_px", s.feature_bucket_px);
    v("feature_dedup_px", s.feature_dedup_px);
    v("feature_depth_slope", s.feature_depth_slope);
    v("icp", s.icp);
  }
};

// MDv+ (id kMdvPlus). estimate: rotation_deg and T_sample_from_a from the accepted ICP
// refinement, else the fused angle (Rz); correspondences = votes, inliers = mode size,
// residual_rms = ICP RMSE (m) when accepted, iterations = ICP iterations. details: options, votes
// (sigma, weight, membership), clusters (all modes), winner, fused angle and sigma, refinement
// (status, initial guess, fitness, rmse_m, angle, shift, reason), source ("icp" or "fused").
// No vote, or no mode holding both modalities when both voted: ok = false with a reason.
// model is the scene A frame, sample the sample frame (T maps model to sample coordinates).
// prepared_sample: the sample's ICP target, prepared ahead with options.icp (PrepareIcpTarget),
// or null to prepare it here; the result is the same.
FusionResult MdvPlus(const std::vector<Estimate>& estimates, const Frame& model, const Frame& sample,
                     const MdvPlusOptions& options, const IcpTarget* prepared_sample = nullptr);

// The same two fusions on SE(3), for samples whose motion is not an in-plane rotation (view
// samples): every vote is an estimate with has_pose and a finite T_sample_from_a.
// MDv (6-DoF), the report's rule generalised: votes in id order; a vote joins the FIRST cluster
// whose FIRST vote is within vote_threshold_deg in geodesic rotation distance and within
// translation_threshold_m in translation, else starts a new one; winner as MultiDescriptorVote;
// the result is the winner's mean motion (chordal mean of the rotations, mean translation).
FusionResult MultiDescriptorVote6D(const std::vector<Estimate>& estimates, const VoteOptions& options);
// MDv+ (6-DoF): each vote a Gaussian kernel on rotation (geodesic, width hypot(sigma, bandwidth_deg))
// times translation (width hypot(sigma_t, bandwidth_m)); modes by mean shift from every vote;
// members gated at gate_sigma kernel widths in both; the densest mode holding both modalities
// wins; the fused motion is the inverse-variance weighted mean of its members (rotation in the
// tangent space at the mode); then point-to-plane ICP from it, accepted when it converges with
// fitness >= min_refinement_fitness and moves the fused motion by at most
// max_refinement_shift_deg and max_refinement_shift_m. Order-free (votes sorted canonically).
FusionResult MdvPlus6D(const std::vector<Estimate>& estimates, const Frame& model, const Frame& sample,
                       const MdvPlusOptions& options, const IcpTarget* prepared_sample = nullptr);

}  // namespace mdreg::eval
