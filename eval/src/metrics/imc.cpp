// The imc protocol: the Image Matching Challenge's stereo pose mAA (ubc-vision/image-matching-benchmark,
// commit e3c1cbd6bf5cfea5f272e310e8b70a34ded572d5: utils/eval_helper.py evaluate_R_t for the error,
// utils/pack_helper.py compute_qt_auc for the accuracy and average_stereo_over_scenes for the mean
// over scenes), on the pairs whose covisibility (our overlap) reaches IMC's 0.1. Restated here
// because no C++ library implements it; tests/eval/protocols_test.cpp holds the reference's numbers.
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "metrics/protocol_util.hpp"

namespace mdreg::metrics {

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kEps = 1e-15;  // evaluate_R_t's eps: part of the error it reports
constexpr int kMaxThresholdDeg = 10;
constexpr double kMinCovisibility = 0.1;  // IMC's pairs_per_threshold filter (th_0.1)
}  // namespace

double ImcPoseErrorDeg(const Eigen::Matrix4d& T_est, const Eigen::Matrix4d& T_gt) {
  if (!T_est.allFinite() || !T_gt.allFinite()) return kNaN;
  const Eigen::Quaterniond qe(Eigen::Matrix3d(T_est.topLeftCorner<3, 3>()));
  const Eigen::Quaterniond qg(Eigen::Matrix3d(T_gt.topLeftCorner<3, 3>()));
  Eigen::Vector4d q = qe.coeffs(), q_gt = qg.coeffs();  // the order of the components does not matter here
  q /= q.norm() + kEps;
  q_gt /= q_gt.norm() + kEps;
  const double loss_q = std::max(kEps, 1.0 - std::pow(q.dot(q_gt), 2));
  const double err_q = std::acos(1.0 - 2.0 * loss_q);
  Eigen::Vector3d t = T_est.topRightCorner<3, 1>(), t_gt = T_gt.topRightCorner<3, 1>();
  t /= t.norm() + kEps;
  t_gt /= t_gt.norm() + kEps;
  const double loss_t = std::max(kEps, 1.0 - std::pow(t.dot(t_gt), 2));
  const double err_t = std::acos(std::sqrt(1.0 - loss_t));
  return std::max(err_q, err_t) * 180.0 / kPi;
}

std::vector<double> ImcAccuracy(const std::vector<double>& errors_deg, int max_threshold_deg) {
  std::vector<double> acc(static_cast<std::size_t>(std::max(0, max_threshold_deg)), 0.0);
  if (errors_deg.empty()) return acc;
  // np.histogram(err, np.arange(n + 1)), then cumsum: bins [k, k + 1), the last [n - 1, n].
  const double n = static_cast<double>(errors_deg.size());
  for (std::size_t k = 0; k < acc.size(); ++k) {
    const double t = static_cast<double>(k + 1);
    const bool last = k + 1 == acc.size();
    std::size_t count = 0;
    for (double e : errors_deg) count += e >= 0 && (last ? e <= t : e < t);  // NaN: in no bin
    acc[k] = static_cast<double>(count) / n;
  }
  return acc;
}

namespace {

bool Succeeded(const PairRecord& p) { return p.imc_error_deg <= kMaxThresholdDeg; }
bool Covisible(const PairRecord& p) { return !std::isfinite(p.overlap) || p.overlap >= kMinCovisibility; }

std::vector<Column> Summarize(const std::vector<PairRecord>& pairs) {
  std::vector<double> maa5, maa10;
  std::vector<PairRecord> kept;
  for (const auto& [scene, group] : detail::ByScene(pairs)) {
    std::vector<double> errors;
    for (const PairRecord* p : group) {
      if (!Covisible(*p)) continue;
      kept.push_back(*p);
      // A failure: IMC's err_q = pi, err_t = pi / 2, 180 deg, beyond every threshold.
      errors.push_back(p->ok && p->pose && std::isfinite(p->imc_error_deg) ? p->imc_error_deg : 180.0);
    }
    const std::vector<double> acc = ImcAccuracy(errors, kMaxThresholdDeg);
    maa5.push_back(detail::Mean(std::vector<double>(acc.begin(), acc.begin() + 5)));
    maa10.push_back(detail::Mean(acc));
  }
  std::vector<Column> out = {{"maa_5deg", detail::Mean(maa5)}, {"maa_10deg", detail::Mean(maa10)}};
  for (const Column& c : detail::SuccessColumns(kept, Succeeded, true)) out.push_back(c);
  return detail::PosesUndefined(pairs) ? detail::NanColumns(out) : out;
}

}  // namespace

const Protocol& ImcProtocol() {
  static const Protocol p = detail::MakeProtocol(
      "imc",
      "ubc-vision/image-matching-benchmark e3c1cbd6bf5cfea5f272e310e8b70a34ded572d5 utils/eval_helper.py "
      "evaluate_R_t; utils/pack_helper.py compute_qt_auc, average_stereo_over_scenes",
      {{"thresholds_deg", {1, 2, 3, 4, 5, 6, 7, 8, 9, 10}},
       {"min_covisibility", {kMinCovisibility}},
       {"success_max_error_deg", {static_cast<double>(kMaxThresholdDeg)}}},
      Summarize, /*per_scene=*/true);
  return p;
}

}  // namespace mdreg::metrics
