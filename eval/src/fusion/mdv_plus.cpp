// MDv+: our fusion (ids kMdvPlus), built against what we measured wrong with MDv: order-free mode
// seeking over uncertainty-weighted votes (a Gaussian kernel per vote, mean shift from every vote),
// both modalities required, refined by point-to-plane ICP guarded by the vote. Why each choice,
// with the measurements and the commands that repeat them: eval/FUSION.md.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

#include "fusion/fusion.hpp"
#include "fusion/fusion_internal.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"

namespace mdreg::eval {

namespace fusion_internal {

// The angular uncertainty of a vote from its fit: the standard error of a rotation fitted to n
// points (see 2. above), scaled, with the floor in quadrature.
double SigmaDeg(const Vote& v, const MdvPlusOptions& o, bool* from_fit) {
  const Estimate& e = *v.estimate;
  const bool is_2d = v.modality == Modality::k2D;
  double sigma = is_2d ? o.default_sigma_2d_deg : o.default_sigma_3d_deg;
  *from_fit = std::isfinite(e.residual_rms) && e.residual_rms >= 0 && std::isfinite(e.inlier_spread) &&
              e.inlier_spread > 0 && e.inliers > 0;
  if (*from_fit) {
    const double rad = e.residual_rms / (e.inlier_spread * std::sqrt(static_cast<double>(e.inliers)));
    sigma = (is_2d ? o.sigma_scale_2d : o.sigma_scale_3d) * rad * 180.0 / 3.14159265358979323846;
  }
  return std::sqrt(sigma * sigma + o.sigma_floor_deg * o.sigma_floor_deg);
}

IcpResult RefineByIcp(const Frame& model, const Frame& sample, const IcpOptions& options,
                      const Eigen::Matrix4d& initial, std::string* failure, Json* refinement,
                      const IcpTarget* prepared_sample) {
  IcpResult icp;
  try {
    icp = prepared_sample ? PointToPlaneIcp(model, *prepared_sample, options, initial)
                          : PointToPlaneIcp(model, sample, options, initial);
    // Not converged within the iterations still yields a motion (fitness > 0); the caller's
    // checks judge it. Failed earlier than that, ICP leaves the initial guess and no fitness.
    if (!icp.converged && !(icp.fitness > 0)) *failure = "ICP failed: " + icp.reason;
  } catch (const std::exception& e) {
    // Options were checked by the caller, so this is about the frames (empty, inconsistent).
    *failure = std::string("ICP failed: ") + e.what();
  }
  Json& r = *refinement;
  r["converged"] = icp.converged;
  r["icp_reason"] = icp.reason;
  r["fitness"] = icp.fitness;
  r["rmse_m"] = icp.rmse_m;
  r["iterations"] = icp.iterations;
  r["seconds"] = icp.seconds;
  r["source_points"] = icp.source_points;
  r["target_points"] = icp.target_points;
  return icp;
}

void SettleRefinement(const IcpResult& icp, const std::string& failure, const std::string& rejection,
                      const char* fallback, Estimate* out, Json* refinement) {
  Json& r = *refinement;
  if (!failure.empty()) {
    r["status"] = "failed";
    r["reason"] = failure + "; using " + fallback;
  } else if (!rejection.empty()) {
    r["status"] = "rejected";
    r["reason"] = rejection + "; using " + fallback;
  } else {
    out->T_sample_from_a = icp.T_target_from_source;
    out->rotation_deg = AngleFromRigidDeg(icp.T_target_from_source);
    out->residual_rms = icp.rmse_m;
    out->iterations = icp.iterations;
    out->details["source"] = "icp";
    r["status"] = "accepted";
  }
}

double WinnerWeight(const FusionResult& result, const std::vector<std::vector<std::size_t>>& members_of,
                    std::size_t vote, bool* in_winner) {
  *in_winner = false;
  if (result.winner < 0) return 0;
  const std::vector<std::size_t>& m = members_of[result.winner];
  double weight = 0;
  for (std::size_t j = 0; j < m.size(); ++j) {
    if (m[j] != vote) continue;
    *in_winner = true;
    weight = result.clusters[result.winner].weights[j];
  }
  return weight;
}

}  // namespace fusion_internal

using fusion_internal::SigmaDeg;
using fusion_internal::Vote;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kMeanShiftTolDeg = 1e-10;
constexpr int kMeanShiftMaxIterations = 1000;
constexpr double kModeMergeDeg = 1e-6;  // starts that reach the same mode agree far closer

struct WeightedVote {
  Vote vote;
  double sigma_deg = 0;   // estimated angular uncertainty
  double kernel_deg = 0;  // width of its kernel in the mode search
  bool sigma_from_fit = false;
};

// Sum of the vote kernels at angle_deg, in votes per degree.
double Density(const std::vector<WeightedVote>& votes, double angle_deg) {
  double f = 0;
  for (const WeightedVote& w : votes) {
    const double z = WrapDeg(angle_deg - w.vote.angle_deg) / w.kernel_deg;
    f += std::exp(-0.5 * z * z) / (w.kernel_deg * std::sqrt(2 * kPi));
  }
  return f;
}

// Variable-bandwidth mean shift: x <- sum(g d) / sum(g) with g = exp(-z^2/2) / s^3 is a step up
// the density above; its fixed points are exactly the density's stationary points.
double MeanShift(const std::vector<WeightedVote>& votes, double start_deg) {
  double x = start_deg;
  for (int it = 0; it < kMeanShiftMaxIterations; ++it) {
    double num = 0, den = 0;
    for (const WeightedVote& w : votes) {
      const double d = WrapDeg(w.vote.angle_deg - x);
      const double z = d / w.kernel_deg;
      const double g = std::exp(-0.5 * z * z) / (w.kernel_deg * w.kernel_deg * w.kernel_deg);
      num += g * d;
      den += g;
    }
    if (!(den > 0)) break;
    const double step = num / den;
    x = WrapDeg(x + step);
    if (std::abs(step) < kMeanShiftTolDeg) break;
  }
  return x;
}

[[noreturn]] void Fail(const std::string& field, double value, const std::string& why) {
  std::ostringstream s;
  s << "MdvPlusOptions." << field << " = " << value << ": " << why;
  throw Error(s.str());
}

}  // namespace

void MdvPlusOptions::Check() const {
  auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!positive(bandwidth_deg) || bandwidth_deg >= 180) Fail("bandwidth_deg", bandwidth_deg, "must be in (0, 180)");
  if (!positive(gate_sigma)) Fail("gate_sigma", gate_sigma, "must be > 0");
  if (!positive(sigma_floor_deg))
    Fail("sigma_floor_deg", sigma_floor_deg, "must be > 0 (else a zero residual takes all weight)");
  if (!positive(sigma_scale_2d)) Fail("sigma_scale_2d", sigma_scale_2d, "must be > 0");
  if (!positive(sigma_scale_3d)) Fail("sigma_scale_3d", sigma_scale_3d, "must be > 0");
  if (!positive(default_sigma_2d_deg)) Fail("default_sigma_2d_deg", default_sigma_2d_deg, "must be > 0");
  if (!positive(default_sigma_3d_deg)) Fail("default_sigma_3d_deg", default_sigma_3d_deg, "must be > 0");
  if (!positive(max_refinement_shift_deg)) Fail("max_refinement_shift_deg", max_refinement_shift_deg, "must be > 0");
  if (!positive(bandwidth_m)) Fail("bandwidth_m", bandwidth_m, "must be > 0");
  if (!positive(sigma_floor_m)) Fail("sigma_floor_m", sigma_floor_m, "must be > 0");
  if (!positive(default_sigma_t_m)) Fail("default_sigma_t_m", default_sigma_t_m, "must be > 0");
  if (view_icp_iterations < 1 || view_icp_iterations > 10000)
    Fail("view_icp_iterations", view_icp_iterations, "must be in 1..10000");
  if (!positive(max_refinement_shift_m)) Fail("max_refinement_shift_m", max_refinement_shift_m, "must be > 0");
  if (!positive(feature_inlier_px)) Fail("feature_inlier_px", feature_inlier_px, "must be > 0");
  if (!(std::isfinite(feature_inlier_m) && feature_inlier_m >= 0))
    Fail("feature_inlier_m", feature_inlier_m, "must be >= 0 (0: the scene's 3D RANSAC threshold)");
  if (!(std::isfinite(feature_bucket_px) && feature_bucket_px >= 0 && feature_bucket_px <= 10000))
    Fail("feature_bucket_px", feature_bucket_px, "must be in 0..10000 (px; 0: no bucketing)");
  if (!(std::isfinite(feature_dedup_px) && feature_dedup_px >= 0 && feature_dedup_px <= 10000))
    Fail("feature_dedup_px", feature_dedup_px, "must be in 0..10000 (px; 0: no de-duplication)");
  if (!(min_refinement_fitness >= 0 && min_refinement_fitness <= 1))
    Fail("min_refinement_fitness", min_refinement_fitness, "must be in [0, 1]");
  try {
    icp.Check();
  } catch (const Error& e) {
    throw Error(std::string("MdvPlusOptions.icp: ") + e.what());
  }
}

FusionResult MdvPlus(const std::vector<Estimate>& estimates, const Frame& model, const Frame& sample,
                     const MdvPlusOptions& options, const IcpTarget* prepared_sample) {
  const auto start = std::chrono::steady_clock::now();
  options.Check();
  FusionResult result;
  Estimate& out = result.estimate;
  out.measure_id = kMdvPlus;
  auto finish = [&]() {
    out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
  };

  Json record;
  std::vector<WeightedVote> votes;
  for (const Vote& v : fusion_internal::CollectVotes(estimates, options.min_inliers, &record)) {
    WeightedVote w;
    w.vote = v;
    w.sigma_deg = SigmaDeg(v, options, &w.sigma_from_fit);
    w.kernel_deg = std::hypot(w.sigma_deg, options.bandwidth_deg);
    votes.push_back(w);
  }
  // Canonical order: everything below depends only on the set of votes.
  std::sort(votes.begin(), votes.end(), [](const WeightedVote& x, const WeightedVote& y) {
    if (x.vote.angle_deg != y.vote.angle_deg) return x.vote.angle_deg < y.vote.angle_deg;
    if (x.vote.id != y.vote.id) return x.vote.id < y.vote.id;
    return x.sigma_deg < y.sigma_deg;
  });
  const bool any_2d =
      std::any_of(votes.begin(), votes.end(), [](const WeightedVote& w) { return w.vote.modality == Modality::k2D; });
  const bool any_3d =
      std::any_of(votes.begin(), votes.end(), [](const WeightedVote& w) { return w.vote.modality == Modality::k3D; });
  const bool need_both = options.require_both_modalities && any_2d && any_3d;
  out.correspondences = votes.size();

  // Modes, each with its members (indices into votes) and their fused angle.
  std::vector<double> modes;
  for (const WeightedVote& w : votes) {
    const double m = MeanShift(votes, w.vote.angle_deg);
    const bool known =
        std::any_of(modes.begin(), modes.end(), [&](double x) { return std::abs(WrapDeg(x - m)) < kModeMergeDeg; });
    if (!known) modes.push_back(m);
  }
  std::sort(modes.begin(), modes.end());
  std::vector<std::vector<std::size_t>> members_of;
  for (double mode : modes) {
    VoteCluster c;
    c.first_deg = mode;
    c.density = Density(votes, mode);
    std::vector<std::size_t> members;
    double sum_w = 0, sum_wd = 0;
    for (std::size_t i = 0; i < votes.size(); ++i) {
      const double d = WrapDeg(votes[i].vote.angle_deg - mode);
      if (std::abs(d) > options.gate_sigma * votes[i].kernel_deg) continue;
      members.push_back(i);
      const double w = 1.0 / (votes[i].sigma_deg * votes[i].sigma_deg);
      sum_w += w;
      sum_wd += w * d;
    }
    if (members.empty()) continue;  // a mode no vote is close enough to support
    // Members listed in id order (their order carries no meaning here).
    std::stable_sort(members.begin(), members.end(),
                     [&](std::size_t a, std::size_t b) { return votes[a].vote.id < votes[b].vote.id; });
    // Two modes gating the same votes are one cluster (same fused angle): keep the denser.
    const auto same = std::find(members_of.begin(), members_of.end(), members);
    if (same != members_of.end()) {
      VoteCluster& kept = result.clusters[same - members_of.begin()];
      if (c.density > kept.density) {
        kept.first_deg = mode;
        kept.density = c.density;
      }
      continue;
    }
    const double offset = sum_wd / sum_w;
    double sum_wdd = 0;
    for (std::size_t i : members) {
      const double w = 1.0 / (votes[i].sigma_deg * votes[i].sigma_deg);
      const double d = WrapDeg(votes[i].vote.angle_deg - mode) - offset;
      sum_wdd += w * d * d;
      c.members.push_back(votes[i].vote.id);
      c.weights.push_back(w / sum_w);
      c.has_2d = c.has_2d || votes[i].vote.modality == Modality::k2D;
      c.has_3d = c.has_3d || votes[i].vote.modality == Modality::k3D;
    }
    c.mean_deg = WrapDeg(mode + offset);
    c.spread_deg = std::sqrt(sum_wdd / sum_w);
    result.clusters.push_back(c);
    members_of.push_back(members);
  }

  // Winner: the densest eligible mode; ties (exact) by more members, then lower spread, then the
  // lower angle (clusters are in angle order).
  result.winner = fusion_internal::PickWinner(result.clusters, need_both, fusion_internal::DenserMode);

  Json votes_json = Json::array();
  for (std::size_t i = 0; i < votes.size(); ++i) {
    const WeightedVote& w = votes[i];
    bool in_winner = false;
    const double weight = fusion_internal::WinnerWeight(result, members_of, i, &in_winner);
    votes_json.push_back({{"measure_id", w.vote.id},
                          {"measure", MeasureName(w.vote.id)},
                          {"modality", fusion_internal::ModalityName(w.vote.modality)},
                          {"rotation_deg", w.vote.angle_deg},
                          {"sigma_deg", w.sigma_deg},
                          {"sigma_from_fit", w.sigma_from_fit},
                          {"kernel_deg", w.kernel_deg},
                          {"in_winner", in_winner},
                          {"weight", weight}});
  }
  Json clusters_json = Json::array();
  for (const VoteCluster& c : result.clusters) clusters_json.push_back(c.ToJson());
  out.details = {{"options", options.ToJson()}, {"estimates", record},
                 {"votes", votes_json},         {"clusters", clusters_json},
                 {"winner", result.winner},     {"modalities_voting", {{"2d", any_2d}, {"3d", any_3d}}},
                 {"both_required", need_both}};

  if (votes.empty()) {
    out.reason = "no estimate voted (none ok with >= " + std::to_string(options.min_inliers) + " inliers)";
    return finish();
  }
  if (result.winner < 0) {
    out.reason = "no vote mode holds both 2D and 3D votes (" + std::to_string(result.clusters.size()) + " modes from " +
                 std::to_string(votes.size()) + " votes): the modalities disagree";
    return finish();
  }

  const VoteCluster& win = result.clusters[result.winner];
  const std::vector<std::size_t>& win_members = members_of[result.winner];
  double sum_w = 0;
  for (std::size_t i : win_members) sum_w += 1.0 / (votes[i].sigma_deg * votes[i].sigma_deg);
  const double fused_deg = win.mean_deg;
  out.ok = true;
  out.inliers = win.members.size();
  out.inlier_rate = static_cast<double>(out.inliers) / static_cast<double>(votes.size());
  out.rotation_deg = fused_deg;
  out.T_sample_from_a = RotationAboutOpticalAxis(fused_deg);
  out.details["fused_deg"] = fused_deg;
  out.details["fused_sigma_deg"] = 1.0 / std::sqrt(sum_w);
  out.details["source"] = "fused";

  Json refinement = {{"status", "off"}};
  if (options.refine) {
    // Start from the most precise 3D vote of the mode (ties: lower id), else from Rz(fused).
    const WeightedVote* best_3d = nullptr;
    for (std::size_t i : win_members) {
      const WeightedVote& w = votes[i];
      if (w.vote.modality != Modality::k3D) continue;
      if (!best_3d || w.sigma_deg < best_3d->sigma_deg ||
          (w.sigma_deg == best_3d->sigma_deg && w.vote.id < best_3d->vote.id))
        best_3d = &w;
    }
    // The 3D vote brings the out-of-plane part and the translation; its angle about the optical
    // axis is replaced by the fused one, which the weighted votes know better.
    const Eigen::Matrix4d initial =
        best_3d ? Eigen::Matrix4d(RotationAboutOpticalAxis(
                                      WrapDeg(fused_deg - AngleFromRigidDeg(best_3d->vote.estimate->T_sample_from_a))) *
                                  best_3d->vote.estimate->T_sample_from_a)
                : RotationAboutOpticalAxis(fused_deg);
    refinement["initial"] =
        best_3d ? std::string("3D vote ") + MeasureName(best_3d->vote.id) : std::string("Rz(fused)");
    refinement["initial_deg"] = AngleFromRigidDeg(initial);
    std::string failure, rejection;
    const IcpResult icp =
        fusion_internal::RefineByIcp(model, sample, options.icp, initial, &failure, &refinement, prepared_sample);
    if (failure.empty()) {
      const double angle = AngleFromRigidDeg(icp.T_target_from_source);
      const double shift = WrapDeg(angle - fused_deg);
      refinement["angle_deg"] = angle;
      refinement["shift_deg"] = shift;
      refinement["tilt_deg"] = RotationMagnitudeDeg(RotationAboutOpticalAxis(-angle) * icp.T_target_from_source);
      std::ostringstream why;
      // An ICP that ran out of iterations may still be oscillating (measured: a 0.22 deg move
      // away from a 0.04 deg fused estimate on mosd-learn25 at 50 deg): keep the fused angle.
      if (!icp.converged) {
        why << "ICP did not converge (" << icp.reason << ")";
      } else if (std::abs(shift) > options.max_refinement_shift_deg) {
        why << "ICP moved " << shift << " deg from the fused angle (bound " << options.max_refinement_shift_deg << ")";
      } else if (icp.fitness < options.min_refinement_fitness) {
        why << "ICP fitness " << icp.fitness << " < " << options.min_refinement_fitness;
      }
      rejection = why.str();
    }
    fusion_internal::SettleRefinement(icp, failure, rejection, "the fused angle", &out, &refinement);
  }
  out.details["refinement"] = refinement;
  return finish();
}

}  // namespace mdreg::eval
