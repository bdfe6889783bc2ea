// The auc protocol: SuperGlue's pose AUC at 5/10/20 deg (magicleap/SuperGluePretrainedNetwork,
// commit ddcf11f42e7e0732a0c4607648f9448ea8d73590, models/utils.py compute_pose_error and
// pose_auc, match_pairs.py: error = max(err_t, err_R), a failure infinite), pooled over pairs.
// Restated here because no C++ library implements it; tests/eval/protocols_test.cpp holds the
// reference's own numbers.
#include <algorithm>
#include <cmath>
#include <limits>

#include "metrics/protocol_util.hpp"

namespace mdreg::metrics {

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kInf = std::numeric_limits<double>::infinity();
const std::vector<double> kThresholdsDeg = {5, 10, 20};
constexpr double kSuccessMaxErrorDeg = 20;  // ours: the largest threshold, for the success columns
}  // namespace

double SuperGluePoseErrorDeg(const Eigen::Matrix4d& T_est, const Eigen::Matrix4d& T_gt) {
  const Eigen::Vector3d t = T_est.topRightCorner<3, 1>(), t_gt = T_gt.topRightCorner<3, 1>();
  const double n = t.norm() * t_gt.norm();
  if (!(n > 0) || !T_est.allFinite() || !T_gt.allFinite()) return kNaN;  // the reference's 0 / 0
  double err_t = std::acos(std::clamp(t.dot(t_gt) / n, -1.0, 1.0)) * 180.0 / kPi;
  err_t = std::min(err_t, 180.0 - err_t);  // the ambiguity of an essential matrix
  const double err_R = RotationErrorDeg(T_est.topLeftCorner<3, 3>(), T_gt.topLeftCorner<3, 3>());
  return std::max(err_t, err_R);
}

std::vector<double> PoseAuc(const std::vector<double>& errors_deg, const std::vector<double>& thresholds_deg) {
  if (errors_deg.empty()) return std::vector<double>(thresholds_deg.size(), kNaN);
  // The curve: (0, 0), then (sorted error i, (i + 1) / n).
  std::vector<double> e = {0.0}, r = {0.0};
  std::vector<double> sorted = errors_deg;
  for (double& x : sorted)
    if (std::isnan(x)) x = kInf;  // np.argsort puts NaN last, where searchsorted treats it as +inf
  std::sort(sorted.begin(), sorted.end());
  const double n = static_cast<double>(sorted.size());
  for (std::size_t i = 0; i < sorted.size(); ++i) {
    e.push_back(sorted[i]);
    r.push_back(static_cast<double>(i + 1) / n);
  }
  std::vector<double> aucs;
  for (double t : thresholds_deg) {
    // np.searchsorted(errors, t): the first index with errors[i] >= t.
    const std::size_t last = static_cast<std::size_t>(std::lower_bound(e.begin(), e.end(), t) - e.begin());
    std::vector<double> rr(r.begin(), r.begin() + last), ee(e.begin(), e.begin() + last);
    rr.push_back(r[last - 1]);
    ee.push_back(t);
    double area = 0;  // np.trapz
    for (std::size_t i = 0; i + 1 < ee.size(); ++i) area += (ee[i + 1] - ee[i]) * (rr[i] + rr[i + 1]) / 2.0;
    aucs.push_back(area / t);
  }
  return aucs;
}

namespace {

bool Succeeded(const PairRecord& p) { return p.superglue_error_deg <= kSuccessMaxErrorDeg; }

std::vector<Column> Summarize(const std::vector<PairRecord>& pairs) {
  std::vector<double> errors;
  for (const PairRecord& p : pairs) errors.push_back(p.ok && p.pose ? p.superglue_error_deg : kInf);  // failure: inf
  std::vector<double> aucs = PoseAuc(errors, kThresholdsDeg);
  std::vector<Column> out;
  for (std::size_t i = 0; i < kThresholdsDeg.size(); ++i)
    out.push_back({"auc_" + std::to_string(static_cast<int>(kThresholdsDeg[i])) + "deg", aucs[i]});
  for (const Column& c : detail::SuccessColumns(pairs, Succeeded, false)) out.push_back(c);
  return detail::PosesUndefined(pairs) ? detail::NanColumns(out) : out;
}

}  // namespace

const Protocol& AucProtocol() {
  static const Protocol p = detail::MakeProtocol(
      "auc",
      "magicleap/SuperGluePretrainedNetwork ddcf11f42e7e0732a0c4607648f9448ea8d73590 models/utils.py "
      "pose_auc, compute_pose_error; match_pairs.py",
      {{"thresholds_deg", kThresholdsDeg}, {"success_max_error_deg", {kSuccessMaxErrorDeg}}}, Summarize);
  return p;
}

}  // namespace mdreg::metrics
