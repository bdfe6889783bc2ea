// Scoring a registration against a sample's ground truth (mdreg/score.hpp): the pose errors, the
// true RMSE, the protocols' per-pair errors and the ground-truth inlier ratios of the matches.
#include "mdreg/score.hpp"

#include <cmath>
#include <memory>
#include <limits>

#include "config_internal.hpp"
#include "driver/score_internal.hpp"
#include "features2d/pose2d.hpp"
#include "features3d/ground_truth.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"
#include "metrics/metrics.hpp"

namespace mdreg {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Ground-truth inlier ratios of a measure's correspondences (eval/METRICS.md "ir_gt"):
// 2D: A's keypoint lifted with A's depth, moved by T_gt and projected into the sample; its
// distance (px) to the matched sample keypoint. A keypoint without depth has no checkable error
// and counts as wrong (infinite error). 3D: |T_gt a - b| (m) of the matched keypoints.
constexpr double kIrThreshold2DPx = 3.0;
constexpr double kIrThreshold3DM = 0.1;

std::vector<double> GtErrors2D(const std::vector<Eigen::Vector2f>& px_a, const std::vector<Eigen::Vector2f>& px_b,
                               const Frame& a, const Intrinsics& kb, const Eigen::Matrix4d& T_gt) {
  std::vector<double> err;
  err.reserve(px_a.size());
  for (std::size_t i = 0; i < px_a.size(); ++i) {
    const Eigen::Vector3d x = eval::LiftPixel(a, cv::Point2f(px_a[i].x(), px_a[i].y()));
    const Eigen::Vector3d q = T_gt.topLeftCorner<3, 3>() * x + T_gt.topRightCorner<3, 1>();
    if (!q.allFinite() || !(q.z() > 0)) {
      err.push_back(std::numeric_limits<double>::infinity());
      continue;
    }
    err.push_back(std::hypot(kb.fx * q.x() / q.z() + kb.cx - px_b[i].x(), kb.fy * q.y() / q.z() + kb.cy - px_b[i].y()));
  }
  return err;
}
std::vector<double> GtErrors3D(const std::vector<Eigen::Vector3f>& pa, const std::vector<Eigen::Vector3f>& pb,
                               const Eigen::Matrix4d& T_gt) {
  std::vector<double> err;
  err.reserve(pa.size());
  for (std::size_t i = 0; i < pa.size(); ++i)
    err.push_back(
        (T_gt.topLeftCorner<3, 3>() * pa[i].cast<double>() + T_gt.topRightCorner<3, 1>() - pb[i].cast<double>())
            .norm());
  return err;
}

// ir_gt, bestk_fraction_px (2D: within 1, 3, 5, 10 px), the hpatches curve (2D descriptors), and
// ir_mutual with its tau1 grid (3D descriptors): typed fields; the details keep the match count.
void ScoreMatches(const MeasureEstimate& e, const Frame& a, const Frame& b, const Eigen::Matrix4d& T_gt,
                  MeasureResult* r) {
  if (!T_gt.allFinite()) return;
  if (!e.match_px_a.empty()) {
    const std::vector<double> err = GtErrors2D(e.match_px_a, e.match_px_b, a, b.intrinsics, T_gt);
    for (double t : metrics::kBestkThresholdsPx) r->bestk_fraction_px.push_back(metrics::FractionWithin(err, t));
    r->ir_gt = metrics::FractionWithin(err, kIrThreshold2DPx);
  }
  if (!e.match_m_a.empty())
    r->ir_gt = metrics::FractionWithin(GtErrors3D(e.match_m_a, e.match_m_b, T_gt), kIrThreshold3DM);
  if (e.has_mutual_matches_2d) {
    r->mma_mutual_px = metrics::MatchAccuracy(GtErrors2D(e.mutual_px_a, e.mutual_px_b, a, b.intrinsics, T_gt),
                                              metrics::kHpatchesThresholdsPx);
  }
  if (e.has_mutual_matches) {
    const std::vector<double> d = GtErrors3D(e.mutual_m_a, e.mutual_m_b, T_gt);
    r->ir_mutual = d.empty() ? 0.0 : metrics::InlierRatio(d);
    r->ir_mutual_tau1 = metrics::InlierRatioTau1Grid(d);
    r->details["mutual_matches"] = d.size();
  }
}

}  // namespace

MotionModel SampleMotion(SampleKind kind) { return IsInPlane(kind) ? MotionModel::kInPlane : MotionModel::kSixDof; }

PairOptions PairOptionsFor(const SampleRecord& sample) {
  PairOptions p;
  p.seed_key = sample.Id();
  p.motion = SampleMotion(sample.kind);
  p.image_mask = sample.image_mask;
  p.mutual_matches_3d = sample.T_sample_from_a.allFinite();
  p.mutual_matches_2d = sample.T_sample_from_a.allFinite();
  return p;
}

std::shared_ptr<const SceneScoring> SceneScoring::Of(const Frame& a) {
  auto s = std::make_shared<SceneScoring>();
  for (std::size_t i = 0; i < a.Pixels(); ++i)
    if (a.IsValid(i)) s->points.emplace_back(a.xyz[3 * i], a.xyz[3 * i + 1], a.xyz[3 * i + 2]);
  s->grid = InfoGrid(a);
  return s;
}

SampleResult Score(const SceneRecord& scene, const SampleRecord& sample, const Registration& registration) {
  // Without a ground truth neither is read.
  const std::shared_ptr<const SceneScoring> a =
      sample.T_sample_from_a.allFinite() ? SceneScoring::Of(scene.a) : std::make_shared<SceneScoring>();
  return Score(*a, scene, sample, registration);
}

SampleResult Score(const SceneScoring& scene_a, const SceneRecord& scene, const SampleRecord& sample,
                   const Registration& registration) {
  if (registration.motion != SampleMotion(sample.kind))
    throw Error("Score: " + sample.Id() + " is a " + ToString(sample.kind) + " sample (" +
                ToString(SampleMotion(sample.kind)) + "), the registration was made for " +
                ToString(registration.motion));
  SampleResult out;
  out.scene = sample.scene;
  out.sample = sample.name;
  out.gt = sample.gt;
  out.rotation_deg = sample.rotation_deg;
  out.reference_angle_deg = sample.reference_angle_deg;
  out.kind = sample.kind;
  out.overlap = sample.overlap;
  const Eigen::Matrix4d& T_gt = sample.T_sample_from_a;
  out.view_angle_deg = T_gt.allFinite() ? RotationMagnitudeDeg(T_gt) : kNaN;
  out.gt_translation_m = T_gt.allFinite() ? T_gt.topRightCorner<3, 1>().norm() : kNaN;
  const Frame& a = scene.a;
  const std::vector<Eigen::Vector3d>& points = scene_a.points;  // A's valid points, for the true RMSE
  // The 3dmatch protocol's information matrix: the toolbox's ground-truth correspondences, sampled
  // with a seed of their own (recorded in each row's details), a property of the sample.
  const std::uint64_t gt_seed = DeriveSeed(registration.random_seed, sample.Id(), -1);
  const std::vector<Eigen::Vector3d> gt_corr = GroundTruthCorrespondences(scene_a.grid, sample.frame, T_gt, gt_seed);
  const metrics::Matrix6d info = metrics::InformationMatrix(gt_corr);
  for (const MeasureEstimate& e : registration.measures) {
    MeasureResult r;
    r.measure_id = e.measure_id;
    r.measure = e.measure;
    r.ok = e.ok;
    r.reason = e.reason;
    r.computed_rotation_deg = e.rotation_deg;
    r.error_deg = r.ok ? WrapDeg(e.rotation_deg - sample.reference_angle_deg) : kNaN;
    r.abs_error_deg = std::abs(r.error_deg);
    r.correspondences = e.correspondences;
    r.inliers = e.inliers;
    r.inlier_rate = e.inlier_rate;
    r.iterations = e.iterations;
    r.seconds = e.seconds;
    r.T_sample_from_a = e.T_b_from_a;
    r.H_sample_from_a = e.H_b_from_a;
    if (e.has_pose && T_gt.allFinite()) {
      r.rre_deg = eval::RotationErrorDeg(r.T_sample_from_a.topLeftCorner<3, 3>(), T_gt.topLeftCorner<3, 3>());
      r.rte_m = eval::TranslationErrorM(r.T_sample_from_a.topRightCorner<3, 1>(), T_gt.topRightCorner<3, 1>());
      r.rmse_m = eval::PointRmseM(points, r.T_sample_from_a, T_gt);
      r.superglue_error_deg = metrics::SuperGluePoseErrorDeg(r.T_sample_from_a, T_gt);
      r.imc_error_deg = metrics::ImcPoseErrorDeg(r.T_sample_from_a, T_gt);
      r.info_error_m2 = metrics::InformationErrorM2(r.T_sample_from_a, T_gt, info);
    }
    r.details = e.details;
    ScoreMatches(e, a, sample.frame, T_gt, &r);
    r.details["keypoints_a"] = e.keypoints_a;
    r.details["keypoints_b"] = e.keypoints_b;
    r.details["residual_rms"] = std::isfinite(e.residual_rms) ? Json(e.residual_rms) : Json(nullptr);
    r.details["inlier_spread"] = std::isfinite(e.inlier_spread) ? Json(e.inlier_spread) : Json(nullptr);
    r.details["random_seed"] = e.random_seed;
    r.details["gt_correspondences"] = {{"count", gt_corr.size()}, {"random_seed", gt_seed}};
    out.measures.push_back(std::move(r));
  }
  out.seconds = registration.seconds;
  return out;
}

}  // namespace mdreg
