// The mdreg protocol: our own tight criteria, pooled over pairs (eval/METRICS.md "mdreg").
// Renamed in metrics_version 2 where the field's column of the same name means something else
// (eval/METRICS.md "Renamed columns").
#include <algorithm>
#include <cmath>

#include "metrics/protocol_util.hpp"

namespace mdreg::metrics {

double RotationAccuracy10Deg(const std::vector<double>& rre_deg) {
  if (rre_deg.empty()) return kNaN;
  double sum = 0;
  for (int t = 1; t <= 10; ++t) sum += FractionWithin(rre_deg, t);
  return sum / 10.0;
}

namespace {

constexpr double kMaxRreDeg = 1.0, kMaxRteM = 0.02;       // rr_1deg_2cm, and the success of this protocol
constexpr double kLooseRreDeg = 15.0, kLooseRteM = 0.30;  // rr_15deg_30cm
constexpr double kMaxRmseM = 0.2;                         // rr_exact_rmse_20cm (strict)
constexpr double kFmrBestkInlierRatio = 0.05;             // fmr_bestk: ir_gt > 0.05

bool Registered(const PairRecord& p) { return p.rre_deg <= kMaxRreDeg && p.rte_m <= kMaxRteM; }

std::vector<Column> Summarize(const std::vector<PairRecord>& pairs) {
  std::vector<double> rre_all, rte_all, rmse_all, rre_est, rte_est, recalled;
  std::vector<std::vector<double>> mma(4);
  std::size_t failures = 0;
  for (const PairRecord& p : pairs) {
    rre_all.push_back(p.rre_deg);
    rte_all.push_back(p.rte_m);
    rmse_all.push_back(p.rmse_m);
    recalled.push_back(p.ir_gt > kFmrBestkInlierRatio ? 1.0 : 0.0);  // NaN (no correspondence): not recalled
    for (std::size_t t = 0; t < 4; ++t)                              // no correspondence: no accurate one
      mma[t].push_back(t < p.bestk_fraction_px.size() && std::isfinite(p.bestk_fraction_px[t]) ? p.bestk_fraction_px[t]
                                                                                               : 0.0);
    if (!p.ok) {
      ++failures;
      continue;
    }
    if (std::isfinite(p.rre_deg)) rre_est.push_back(p.rre_deg);
    if (std::isfinite(p.rte_m)) rte_est.push_back(p.rte_m);
  }
  // A measure whose ok rows carry no pose at all (an outside angle or homography) has no recall,
  // rather than a recall of 0; a failure still counts as not registered.
  const bool poses = !rre_est.empty() || failures == pairs.size();
  const bool is2d = !pairs.empty() && pairs.front().modality == Modality::k2D;
  const bool is3d = !pairs.empty() && pairs.front().modality == Modality::k3D;
  std::vector<Column> out = {
      {"mean_rre_all_deg", detail::Mean(rre_est)},
      {"median_rre_all_deg", detail::Median(rre_est)},
      {"max_rre_all_deg", rre_est.empty() ? kNaN : *std::max_element(rre_est.begin(), rre_est.end())},
      {"mean_rte_all_m", detail::Mean(rte_est)},
      {"rr_1deg_2cm", poses ? RegistrationRecall(rre_all, rte_all, kMaxRreDeg, kMaxRteM) : kNaN},
      {"rr_15deg_30cm", poses ? RegistrationRecall(rre_all, rte_all, kLooseRreDeg, kLooseRteM) : kNaN},
      {"rr_exact_rmse_20cm", poses ? FractionBelow(rmse_all, kMaxRmseM) : kNaN},
      {"rot_acc_10deg", poses ? RotationAccuracy10Deg(rre_all) : kNaN},
      {"fmr_bestk", is3d ? detail::Mean(recalled) : kNaN},
      {"mma_bestk_1px", is2d ? detail::Mean(mma[0]) : kNaN},
      {"mma_bestk_3px", is2d ? detail::Mean(mma[1]) : kNaN},
      {"mma_bestk_5px", is2d ? detail::Mean(mma[2]) : kNaN},
      {"mma_bestk_10px", is2d ? detail::Mean(mma[3]) : kNaN}};
  // The field's way of printing RRE/RTE: over the successful pairs (here rr_1deg_2cm's).
  for (const Column& c : detail::SuccessColumns(pairs, Registered, false))
    if (c.name != "success") out.push_back({c.name, poses ? c.value : kNaN});
  return out;
}

}  // namespace

const Protocol& MdregProtocol() {
  static const Protocol p =
      detail::MakeProtocol("mdreg", "mdreg's own (eval/METRICS.md, metrics_version 1 renamed where the field differs)",
                           {{"rr_deg_m", {kMaxRreDeg, kMaxRteM, kLooseRreDeg, kLooseRteM}},
                            {"max_exact_rmse_m", {kMaxRmseM}},
                            {"rot_acc_thresholds_deg", {1, 2, 3, 4, 5, 6, 7, 8, 9, 10}},
                            {"fmr_bestk_min_inlier_ratio", {kFmrBestkInlierRatio}},
                            {"mma_bestk_thresholds_px", kBestkThresholdsPx},
                            {"success_max_rre_deg_rte_m", {kMaxRreDeg, kMaxRteM}}},
                           Summarize);
  return p;
}

}  // namespace mdreg::metrics
