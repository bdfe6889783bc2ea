// The 3dmatch protocol: registration recall from the information-matrix error over ground-truth
// correspondences (andyzeng/3dmatch-toolbox, commit f6496fd5aaa36c971de36b456843266e6d8a196a:
// evaluation/geometric-registration/getGtInfoLog.m for the matrix, external/ElasticReconstruction/
// mrEvaluateRegistration.m for the error and its <= 0.2^2 m^2; prs-eth/OverlapPredator, commit
// 8c78f125fc58d62ad7d149adf1fed43ed54937e4, lib/benchmark.py computeTransformationErr,
// evaluate_registration and benchmark for the per-scene recall and the RRE/RTE over the
// successful pairs, then the mean over scenes; lib/benchmark_utils.py fmr_wrt_inlier_ratio for the
// FMR over tau2 and fmr_wrt_distance for the FMR over tau1; the toolbox's 30 % overlap and Predator's 3DLoMatch for the
// split by overlap). Restated here because no C++ library implements it; tests/eval/protocols_test.cpp holds the
// references' numbers.
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cmath>
#include <string>

#include "metrics/protocol_util.hpp"

namespace mdreg::metrics {

namespace {
constexpr double kMaxRmseM = 0.2;  // Predator's err2 = 0.2 ** 2 (the toolbox writes 0.04)
}  // namespace

Matrix6d InformationMatrix(const std::vector<Eigen::Vector3d>& correspondences) {
  Matrix6d info = Matrix6d::Zero();
  for (const Eigen::Vector3d& q : correspondences) {
    Eigen::Matrix<double, 3, 6> G;
    G.leftCols<3>().setIdentity();
    G.rightCols<3>() << 0, q.z(), -q.y(), -q.z(), 0, q.x(), q.y(), -q.x(), 0;  // -[q]x
    info += G.transpose() * G;
  }
  return info;
}

double InformationErrorM2(const Eigen::Matrix4d& T_est, const Eigen::Matrix4d& T_gt, const Matrix6d& info) {
  if (!T_est.allFinite() || !T_gt.allFinite() || !(info(0, 0) > 0)) return kNaN;
  const Eigen::Matrix4d trans = T_gt.inverse() * T_est;
  Eigen::Quaterniond q(Eigen::Matrix3d(trans.topLeftCorner<3, 3>()));
  if (q.w() < 0) q.coeffs() = -q.coeffs();  // nibabel's mat2quat: w >= 0
  Eigen::Matrix<double, 6, 1> er;
  er << trans.topRightCorner<3, 1>(), q.x(), q.y(), q.z();
  return er.dot(info * er) / info(0, 0);
}

double InlierRatio(const std::vector<double>& distances_m, double tau1_m) {
  if (distances_m.empty()) return kNaN;
  return FractionBelow(distances_m, tau1_m);
}

std::vector<double> InlierRatioTau1Grid(const std::vector<double>& distances_m) {
  std::vector<double> ir;
  for (int cm = 1; cm <= kTau1GridCm; ++cm)
    ir.push_back(distances_m.empty() ? 0.0 : InlierRatio(distances_m, Tau1GridM(cm)));
  return ir;
}

namespace {

// FMR over a grid of tau2 (Predator's lib/benchmark_utils.py fmr_wrt_inlier_ratio: tau2 = k / 100.0
// for k = 1 .. 20, the same doubles as its division, so that an IR of exactly k / 100 is not above
// its threshold).
constexpr int kFmrGridPercent = 20;
double FmrGridTau2(int percent) { return percent / 100.0; }
// The split by overlap: the 3DMatch toolbox keeps the pairs whose overlap reaches 0.3
// (getGtInfoLog.m: `if alignedRatio < 0.3` skips); 3DLoMatch (Predator) holds those with 10-30 %
// (configs/indoor/3DLoMatch.pkl: overlaps 0.1001 .. 0.2997), here 0.1 <= overlap < 0.3. A pair with
// less, or without an overlap, is in neither.
constexpr double kLoMatchMinOverlap = 0.1, kMatchMinOverlap = 0.3;

bool Registered(const PairRecord& p) { return p.ok && p.pose && p.info_error_m2 <= kMaxRmseM * kMaxRmseM; }

// rr, mean/median RRE and RTE over the registered pairs, ir, fmr and fmr over the tau2 and tau1
// grids of a group of pairs, named with `prefix` (the split's name, or none); `grid` adds the grids.
void Columns(const std::vector<PairRecord>& pairs, const std::string& prefix, bool grid, std::vector<Column>* out) {
  // Defined when every estimate is a pose with its error: a pose without one (a row of
  // metrics_version 1) or an angle-only estimate makes the columns empty, never a failure.
  bool any_info = !pairs.empty();
  for (const PairRecord& p : pairs)
    if (p.ok && !(p.pose && std::isfinite(p.info_error_m2))) any_info = false;
  // rr is the success rate per scene, averaged over scenes (evaluate.m's mean(totalRecall)).
  for (const Column& c : detail::SuccessColumns(pairs, Registered, true))
    out->push_back({prefix + (c.name == "success" ? "rr" : c.name), any_info ? c.value : kNaN});
  // IR and FMR over all mutual matches (3D measures), per scene then the mean over scenes
  // (Predator's evaluate_predator.py). A row without matches counts IR 0; a failed registration keeps
  // its matches' IR. Defined for 3D measures whose every estimate has its IR (rows without one, of
  // metrics_version 1 or outside methods, make the columns empty).
  bool is3d = !pairs.empty() && pairs.front().modality == Modality::k3D;
  for (const PairRecord& p : pairs)
    if (p.ok && !std::isfinite(p.ir_mutual)) is3d = false;
  // The tau1 grid likewise: every row with an IR has it at each tau1 (results of metrics_version 2
  // written before the grid have none, and leave its columns empty).
  bool tau1 = is3d;
  for (const PairRecord& p : pairs)
    if (std::isfinite(p.ir_mutual) && p.ir_mutual_tau1.size() != kTau1GridCm) tau1 = false;
  std::vector<double> ir, fmr;
  std::vector<std::vector<double>> fmr_tau2(kFmrGridPercent), fmr_tau1(kTau1GridCm);
  for (const auto& [scene, group] : detail::ByScene(pairs)) {
    std::vector<double> irs, recalled;
    std::vector<std::vector<double>> recalled_tau2(kFmrGridPercent), recalled_tau1(kTau1GridCm);
    for (const PairRecord* p : group) {
      const double v = std::isfinite(p->ir_mutual) ? p->ir_mutual : 0.0;
      irs.push_back(v);
      recalled.push_back(v > kFmrInlierRatio ? 1.0 : 0.0);
      for (int k = 1; k <= kFmrGridPercent; ++k) recalled_tau2[k - 1].push_back(v > FmrGridTau2(k) ? 1.0 : 0.0);
      for (int cm = 1; cm <= kTau1GridCm; ++cm) {
        const double at = p->ir_mutual_tau1.size() == kTau1GridCm ? p->ir_mutual_tau1[cm - 1] : 0.0;  // failed: 0
        recalled_tau1[cm - 1].push_back(at > kFmrInlierRatio ? 1.0 : 0.0);
      }
    }
    ir.push_back(detail::Mean(irs));
    fmr.push_back(detail::Mean(recalled));
    for (int k = 0; k < kFmrGridPercent; ++k) fmr_tau2[k].push_back(detail::Mean(recalled_tau2[k]));
    for (int k = 0; k < kTau1GridCm; ++k) fmr_tau1[k].push_back(detail::Mean(recalled_tau1[k]));
  }
  out->push_back({prefix + "ir", is3d ? detail::Mean(ir) : kNaN});
  out->push_back({prefix + "fmr", is3d ? detail::Mean(fmr) : kNaN});
  if (!grid) return;
  for (int k = 1; k <= kFmrGridPercent; ++k)
    out->push_back({prefix + "fmr_tau2_" + std::to_string(k) + "pct", is3d ? detail::Mean(fmr_tau2[k - 1]) : kNaN});
  for (int cm = 1; cm <= kTau1GridCm; ++cm)
    out->push_back({prefix + "fmr_tau1_" + std::to_string(cm) + "cm", tau1 ? detail::Mean(fmr_tau1[cm - 1]) : kNaN});
}

std::vector<Column> Summarize(const std::vector<PairRecord>& pairs) {
  std::vector<Column> out;
  Columns(pairs, "", true, &out);
  // The splits by overlap, each summarised as the whole (per scene, then the mean over scenes).
  std::vector<PairRecord> lo, hi;
  for (const PairRecord& p : pairs) {
    if (p.overlap >= kMatchMinOverlap)
      hi.push_back(p);
    else if (p.overlap >= kLoMatchMinOverlap)
      lo.push_back(p);
  }
  out.push_back({"3dmatch_pairs", static_cast<double>(hi.size())});
  Columns(hi, "3dmatch_", false, &out);
  out.push_back({"3dlomatch_pairs", static_cast<double>(lo.size())});
  Columns(lo, "3dlomatch_", false, &out);
  return out;
}

}  // namespace

const Protocol& ThreeDMatchProtocol() {
  static const Protocol p = detail::MakeProtocol(
      "3dmatch",
      "andyzeng/3dmatch-toolbox f6496fd5aaa36c971de36b456843266e6d8a196a evaluation/geometric-registration/"
      "getGtInfoLog.m, mrEvaluateRegistration.m; prs-eth/OverlapPredator 8c78f125fc58d62ad7d149adf1fed43ed54937e4 "
      "lib/benchmark.py computeTransformationErr, evaluate_registration, benchmark; lib/benchmark_utils.py "
      "fmr_wrt_inlier_ratio, fmr_wrt_distance",
      {{"max_rmse_m", {kMaxRmseM}},
       {"grid_m", {kInfoGridM}},
       {"correspondence_distance_m", {kInfoCorrespondenceM}},
       {"max_correspondences", {static_cast<double>(kInfoMaxCorrespondences)}},
       {"ir_tau1_m", {kInlierDistanceM}},
       {"fmr_tau2", {kFmrInlierRatio}},
       {"fmr_tau2_grid",
        [] {
          std::vector<double> v;
          for (int k = 1; k <= kFmrGridPercent; ++k) v.push_back(FmrGridTau2(k));
          return v;
        }()},
       {"fmr_tau1_grid_m",
        [] {
          std::vector<double> v;
          for (int cm = 1; cm <= kTau1GridCm; ++cm) v.push_back(Tau1GridM(cm));
          return v;
        }()},
       {"split_min_overlap_3dlomatch_3dmatch", {kLoMatchMinOverlap, kMatchMinOverlap}}},
      Summarize, /*per_scene=*/true,
      // The grids and the splits' other columns are in summary.csv.
      {"rr", "mean_rre_deg", "median_rre_deg", "mean_rte_m", "median_rte_m", "ir", "fmr", "3dmatch_pairs", "3dmatch_rr",
       "3dmatch_fmr", "3dlomatch_pairs", "3dlomatch_rr", "3dlomatch_fmr"});
  return p;
}

}  // namespace mdreg::metrics
