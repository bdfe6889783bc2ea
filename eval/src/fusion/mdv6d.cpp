// MDv and MDv+ on SE(3), for samples whose motion is a full 6-DoF change of viewpoint (fusion.hpp).
// Distances: the geodesic rotation angle (metrics::RotationErrorDeg, eval/METRICS.md) and the
// Euclidean translation distance. Written here rather than taken from a library: the votes are a
// handful of poses and the rules are the report's, generalised; Sophus-style Lie algebra would
// add a dependency for two small functions (log and exp of SO(3), which Eigen's AngleAxis gives).
#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

#include "fusion/feature_refine.hpp"
#include "fusion/fusion.hpp"
#include "fusion/fusion_internal.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"
#include "metrics/metrics.hpp"

namespace mdreg::eval {

namespace {

using Clock = std::chrono::steady_clock;
using fusion_internal::Vote;
constexpr double kDeg = 180.0 / 3.14159265358979323846;
constexpr double kMeanShiftTolDeg = 1e-10;
constexpr double kMeanShiftTolM = 1e-12;
constexpr int kMeanShiftMaxIterations = 1000;
constexpr double kModeMergeDeg = 1e-6;
constexpr double kModeMergeM = 1e-8;

Eigen::Matrix3d Rot(const Eigen::Matrix4d& T) { return T.topLeftCorner<3, 3>(); }
Eigen::Vector3d Trans(const Eigen::Matrix4d& T) { return T.topRightCorner<3, 1>(); }
Eigen::Matrix4d Compose(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = R;
  T.topRightCorner<3, 1>() = t;
  return T;
}
// log and exp of SO(3), as rotation vectors (rad).
Eigen::Vector3d Log(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}
Eigen::Matrix3d Exp(const Eigen::Vector3d& w) {
  const double a = w.norm();
  if (a < 1e-300) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(a, w / a).toRotationMatrix();
}
double RotDistDeg(const Eigen::Matrix3d& A, const Eigen::Matrix3d& B) { return RotationErrorDeg(A, B); }
double Magnitude(const Eigen::Matrix4d& T) { return RotationErrorDeg(Rot(T), Eigen::Matrix3d::Identity()); }

// The votes: ok, not fused, enough inliers, a finite 6-DoF pose.
std::vector<Vote> CollectPoseVotes(const std::vector<Estimate>& estimates, std::size_t min_inliers, Json* record) {
  std::vector<Vote> votes;
  *record = Json::array();
  for (const Estimate& e : estimates) {
    if (!FindMeasure(e.measure_id))
      throw Error("fusion input: estimate with measure_id " + std::to_string(e.measure_id) +
                  ", which is not a registered measure");
    const Modality modality = MeasureModality(e.measure_id);
    std::string why;
    if (modality == Modality::kFused)
      why = "fused measure";
    else if (!e.has_pose)
      why = e.ok ? "no 6-DoF pose" : "failed: " + e.reason;
    else if (e.inliers < min_inliers)
      why = std::to_string(e.inliers) + " inliers < min_inliers " + std::to_string(min_inliers);
    else if (!e.T_sample_from_a.allFinite())
      why = "pose not finite";
    Json r = {{"measure_id", e.measure_id},
              {"measure", MeasureName(e.measure_id)},
              {"modality", fusion_internal::ModalityName(modality)},
              {"inliers", e.inliers},
              {"votes", why.empty()}};
    if (e.T_sample_from_a.allFinite()) r["T_sample_from_a"] = fusion_internal::MatrixToJson(e.T_sample_from_a);
    if (!why.empty()) r["why_not"] = why;
    record->push_back(std::move(r));
    if (why.empty()) votes.push_back({e.measure_id, modality, Magnitude(e.T_sample_from_a), &e});
  }
  return votes;
}

// Chordal L2 mean of rotations with weights (the rotation closest to the weighted sum).
Eigen::Matrix3d ChordalMean(const std::vector<Eigen::Matrix3d>& Rs, const std::vector<double>& w) {
  Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < Rs.size(); ++i) M += w[i] * Rs[i];
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) D(2, 2) = -1;
  return svd.matrixU() * D * svd.matrixV().transpose();
}

void Modalities(const std::vector<Vote>& votes, bool* any_2d, bool* any_3d) {
  *any_2d = *any_3d = false;
  for (const Vote& v : votes) {
    *any_2d = *any_2d || v.modality == Modality::k2D;
    *any_3d = *any_3d || v.modality == Modality::k3D;
  }
}

}  // namespace

FusionResult MultiDescriptorVote6D(const std::vector<Estimate>& estimates, const VoteOptions& options) {
  const auto start = Clock::now();
  options.Check();
  FusionResult result;
  Estimate& out = result.estimate;
  out.measure_id = kMdv;
  out.T_sample_from_a.setConstant(std::numeric_limits<double>::quiet_NaN());
  Json record;
  std::vector<Vote> votes = CollectPoseVotes(estimates, options.min_inliers, &record);
  std::stable_sort(votes.begin(), votes.end(), [](const Vote& x, const Vote& y) { return x.id < y.id; });
  std::vector<std::vector<const Vote*>> members;
  std::vector<Eigen::Matrix4d> anchors;
  for (const Vote& v : votes) {
    const Eigen::Matrix4d& T = v.estimate->T_sample_from_a;
    std::size_t k = 0;
    for (; k < anchors.size(); ++k)
      if (RotDistDeg(Rot(T), Rot(anchors[k])) <= options.vote_threshold_deg &&
          (Trans(T) - Trans(anchors[k])).norm() <= options.translation_threshold_m)
        break;
    if (k == anchors.size()) {
      anchors.push_back(T);
      members.emplace_back();
    }
    members[k].push_back(&v);
  }
  for (std::size_t k = 0; k < anchors.size(); ++k) {
    VoteCluster c;
    c.six_dof = true;
    std::vector<Eigen::Matrix3d> Rs;
    Eigen::Vector3d t = Eigen::Vector3d::Zero();
    for (const Vote* v : members[k]) {
      c.members.push_back(v->id);
      c.has_2d = c.has_2d || v->modality == Modality::k2D;
      c.has_3d = c.has_3d || v->modality == Modality::k3D;
      Rs.push_back(Rot(v->estimate->T_sample_from_a));
      t += Trans(v->estimate->T_sample_from_a);
    }
    const double n = static_cast<double>(members[k].size());
    c.weights.assign(members[k].size(), 1.0 / n);
    t /= n;
    c.T = Compose(ChordalMean(Rs, c.weights), t);
    double sr = 0, st = 0;
    for (const Vote* v : members[k]) {
      sr += std::pow(RotDistDeg(Rot(v->estimate->T_sample_from_a), Rot(c.T)), 2);
      st += (Trans(v->estimate->T_sample_from_a) - t).squaredNorm();
    }
    c.first_deg = Magnitude(anchors[k]);
    c.mean_deg = Magnitude(c.T);
    c.spread_deg = std::sqrt(sr / n);
    c.spread_m = std::sqrt(st / n);
    result.clusters.push_back(c);
  }
  bool any_2d, any_3d;
  Modalities(votes, &any_2d, &any_3d);
  const bool need_both = any_2d && any_3d;
  result.winner = fusion_internal::PickWinner(result.clusters, need_both, fusion_internal::LargerCluster);
  out.correspondences = votes.size();
  if (votes.empty()) {
    out.reason =
        "no estimate voted (none with a 6-DoF pose and >= " + std::to_string(options.min_inliers) + " inliers)";
  } else if (result.winner < 0) {
    out.reason = "no vote cluster holds both 2D and 3D votes (" + std::to_string(result.clusters.size()) +
                 " clusters from " + std::to_string(votes.size()) + " votes)";
  } else {
    const VoteCluster& w = result.clusters[result.winner];
    out.ok = true;
    out.has_pose = true;
    out.T_sample_from_a = w.T;
    out.rotation_deg = AngleFromRigidDeg(w.T);
    out.inliers = w.members.size();
    out.inlier_rate = static_cast<double>(out.inliers) / static_cast<double>(votes.size());
  }
  Json clusters_json = Json::array();
  for (const VoteCluster& c : result.clusters) clusters_json.push_back(c.ToJson());
  out.details = {{"options", options.ToJson()}, {"space", "SE(3)"},        {"votes", record},
                 {"clusters", clusters_json},   {"winner", result.winner}, {"both_modalities_required", need_both}};
  out.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return result;
}

namespace {

struct PoseVote {
  Vote vote;
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
  double sigma_deg = 0, sigma_m = 0;  // uncertainty of rotation and translation
  double kernel_deg = 0, kernel_m = 0;
  bool sigma_from_fit = false;
};

// Kernel value of vote w at (R, t), up to a constant; z2 receives the squared normalised distance.
double Kernel(const PoseVote& w, const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  const double zr = RotDistDeg(R, w.R) / w.kernel_deg, zt = (t - w.t).norm() / w.kernel_m;
  return std::exp(-0.5 * (zr * zr + zt * zt)) / (std::pow(w.kernel_deg, 3) * std::pow(w.kernel_m, 3));
}

// Mean shift on SE(3) (rotation in the tangent space at the current point): a step up the sum of
// the kernels; its fixed points are the sum's stationary points.
void MeanShift6D(const std::vector<PoseVote>& votes, Eigen::Matrix3d* R, Eigen::Vector3d* t) {
  for (int it = 0; it < kMeanShiftMaxIterations; ++it) {
    Eigen::Vector3d num_r = Eigen::Vector3d::Zero(), num_t = Eigen::Vector3d::Zero();
    double den_r = 0, den_t = 0;
    for (const PoseVote& w : votes) {
      const double g = Kernel(w, *R, *t);
      const double gr = g / (w.kernel_deg * w.kernel_deg), gt = g / (w.kernel_m * w.kernel_m);
      num_r += gr * Log(R->transpose() * w.R);
      den_r += gr;
      num_t += gt * (w.t - *t);
      den_t += gt;
    }
    if (!(den_r > 0) || !(den_t > 0)) return;
    const Eigen::Vector3d step_r = num_r / den_r, step_t = num_t / den_t;
    *R = *R * Exp(step_r);
    *t += step_t;
    if (step_r.norm() * kDeg < kMeanShiftTolDeg && step_t.norm() < kMeanShiftTolM) return;
  }
}

}  // namespace

FusionResult MdvPlus6D(const std::vector<Estimate>& estimates, const Frame& model, const Frame& sample,
                       const MdvPlusOptions& options, const IcpTarget* prepared_sample) {
  const auto start = Clock::now();
  options.Check();
  FusionResult result;
  Estimate& out = result.estimate;
  out.measure_id = kMdvPlus;
  out.T_sample_from_a.setConstant(std::numeric_limits<double>::quiet_NaN());
  auto finish = [&]() {
    out.seconds = std::chrono::duration<double>(Clock::now() - start).count();
    return result;
  };
  Json record;
  std::vector<PoseVote> votes;
  for (const Vote& v : CollectPoseVotes(estimates, options.min_inliers, &record)) {
    PoseVote w;
    w.vote = v;
    w.R = Rot(v.estimate->T_sample_from_a);
    w.t = Trans(v.estimate->T_sample_from_a);
    w.sigma_deg = fusion_internal::SigmaDeg(v, options, &w.sigma_from_fit);
    const double st = v.estimate->translation_sigma_m;
    w.sigma_m = std::hypot(std::isfinite(st) && st >= 0 ? st : options.default_sigma_t_m, options.sigma_floor_m);
    w.kernel_deg = std::hypot(w.sigma_deg, options.bandwidth_deg);
    w.kernel_m = std::hypot(w.sigma_m, options.bandwidth_m);
    votes.push_back(w);
  }
  // Canonical order (id, then sigma): everything below depends only on the set of votes.
  std::sort(votes.begin(), votes.end(), [](const PoseVote& x, const PoseVote& y) {
    return x.vote.id != y.vote.id ? x.vote.id < y.vote.id : x.sigma_deg < y.sigma_deg;
  });
  std::vector<Vote> plain;
  for (const PoseVote& w : votes) plain.push_back(w.vote);
  bool any_2d, any_3d;
  Modalities(plain, &any_2d, &any_3d);
  const bool need_both = options.require_both_modalities && any_2d && any_3d;
  out.correspondences = votes.size();

  // Modes from every vote, merged when they coincide.
  std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>> modes;
  for (const PoseVote& w : votes) {
    Eigen::Matrix3d R = w.R;
    Eigen::Vector3d t = w.t;
    MeanShift6D(votes, &R, &t);
    const bool known = std::any_of(modes.begin(), modes.end(), [&](const auto& m) {
      return RotDistDeg(m.first, R) < kModeMergeDeg && (m.second - t).norm() < kModeMergeM;
    });
    if (!known) modes.emplace_back(R, t);
  }
  std::vector<std::vector<std::size_t>> members_of;
  std::vector<Eigen::Matrix4d> fused_of;
  std::vector<double> sum_w_of, sum_wt_of;
  for (const auto& [Rm, tm] : modes) {
    VoteCluster c;
    c.six_dof = true;
    for (const PoseVote& w : votes) c.density += Kernel(w, Rm, tm);
    std::vector<std::size_t> members;
    Eigen::Vector3d sum_wr = Eigen::Vector3d::Zero(), sum_wt = Eigen::Vector3d::Zero();
    double sum_r = 0, sum_t = 0;
    for (std::size_t i = 0; i < votes.size(); ++i) {
      const PoseVote& w = votes[i];
      if (RotDistDeg(Rm, w.R) > options.gate_sigma * w.kernel_deg ||
          (w.t - tm).norm() > options.gate_sigma * w.kernel_m)
        continue;
      members.push_back(i);
      const double wr = 1.0 / (w.sigma_deg * w.sigma_deg), wt = 1.0 / (w.sigma_m * w.sigma_m);
      sum_wr += wr * Log(Rm.transpose() * w.R);
      sum_r += wr;
      sum_wt += wt * w.t;
      sum_t += wt;
    }
    if (members.empty()) continue;
    const auto same = std::find(members_of.begin(), members_of.end(), members);
    if (same != members_of.end()) {
      VoteCluster& kept = result.clusters[same - members_of.begin()];
      kept.density = std::max(kept.density, c.density);
      continue;
    }
    const Eigen::Matrix3d Rf = Rm * Exp(sum_wr / sum_r);
    const Eigen::Vector3d tf = sum_wt / sum_t;
    double sr = 0, st = 0;
    for (std::size_t i : members) {
      const PoseVote& w = votes[i];
      const double wr = 1.0 / (w.sigma_deg * w.sigma_deg);
      sr += wr * std::pow(RotDistDeg(Rf, w.R), 2);
      st += wr * (w.t - tf).squaredNorm();
      c.members.push_back(w.vote.id);
      c.weights.push_back(wr / sum_r);
      c.has_2d = c.has_2d || w.vote.modality == Modality::k2D;
      c.has_3d = c.has_3d || w.vote.modality == Modality::k3D;
    }
    c.T = Compose(Rf, tf);
    c.first_deg = RotDistDeg(Rm, Eigen::Matrix3d::Identity());
    c.mean_deg = Magnitude(c.T);
    c.spread_deg = std::sqrt(sr / sum_r);
    c.spread_m = std::sqrt(st / sum_r);
    result.clusters.push_back(c);
    members_of.push_back(members);
    fused_of.push_back(c.T);
    sum_w_of.push_back(sum_r);
    sum_wt_of.push_back(sum_t);
  }
  result.winner = fusion_internal::PickWinner(result.clusters, need_both, fusion_internal::DenserMode);
  Json votes_json = Json::array();
  for (std::size_t i = 0; i < votes.size(); ++i) {
    const PoseVote& w = votes[i];
    bool in_winner = false;
    const double weight = fusion_internal::WinnerWeight(result, members_of, i, &in_winner);
    votes_json.push_back({{"measure_id", w.vote.id},
                          {"measure", MeasureName(w.vote.id)},
                          {"modality", fusion_internal::ModalityName(w.vote.modality)},
                          {"rotation_magnitude_deg", w.vote.angle_deg},
                          {"sigma_deg", w.sigma_deg},
                          {"sigma_m", w.sigma_m},
                          {"sigma_from_fit", w.sigma_from_fit},
                          {"in_winner", in_winner},
                          {"weight", weight}});
  }
  Json clusters_json = Json::array();
  for (const VoteCluster& c : result.clusters) clusters_json.push_back(c.ToJson());
  out.details = {{"options", options.ToJson()},
                 {"space", "SE(3)"},
                 {"estimates", record},
                 {"votes", votes_json},
                 {"clusters", clusters_json},
                 {"winner", result.winner},
                 {"modalities_voting", {{"2d", any_2d}, {"3d", any_3d}}},
                 {"both_required", need_both}};
  if (votes.empty()) {
    out.reason =
        "no estimate voted (none with a 6-DoF pose and >= " + std::to_string(options.min_inliers) + " inliers)";
    return finish();
  }
  if (result.winner < 0) {
    out.reason = "no vote mode holds both 2D and 3D votes (" + std::to_string(result.clusters.size()) + " modes from " +
                 std::to_string(votes.size()) + " votes): the modalities disagree";
    return finish();
  }
  const Eigen::Matrix4d fused = fused_of[result.winner];
  const VoteCluster& mode = result.clusters[result.winner];
  out.ok = true;
  out.has_pose = true;
  out.inliers = mode.members.size();
  out.inlier_rate = static_cast<double>(out.inliers) / static_cast<double>(votes.size());
  out.T_sample_from_a = fused;
  out.rotation_deg = AngleFromRigidDeg(fused);
  const double fused_sigma_deg = 1.0 / std::sqrt(sum_w_of[result.winner]);
  const double fused_sigma_m = 1.0 / std::sqrt(sum_wt_of[result.winner]);
  out.details["fused_T"] = fusion_internal::MatrixToJson(fused);
  out.details["fused_sigma_deg"] = fused_sigma_deg;
  out.details["fused_sigma_m"] = fused_sigma_m;
  out.details["source"] = "fused";
  // How far a refinement may move the pose it starts from, from that pose's own uncertainty: the
  // votes' agreement (their spread about the fused pose, and the fused sigma) for the fused pose,
  // the fit's standard deviations for the feature refinement (eval/FUSION.md).
  double base_deg = std::hypot(mode.spread_deg, fused_sigma_deg), base_m = std::hypot(mode.spread_m, fused_sigma_m);
  Eigen::Matrix4d current = fused;
  std::string current_name = "the fused motion";
  auto shift = [](const Eigen::Matrix4d& a, const Eigen::Matrix4d& b, double* deg, double* m) {
    *deg = RotDistDeg(Rot(a), Rot(b));
    *m = (Trans(a) - Trans(b)).norm();
  };
  if (options.refine_features) {
    std::vector<const FeatureEvidence*> evidence;
    for (std::size_t i : members_of[result.winner])
      if (votes[i].vote.estimate->evidence) evidence.push_back(votes[i].vote.estimate->evidence.get());
    FeatureRefineOptions fo;
    fo.inlier_px = options.feature_inlier_px;
    fo.inlier_m = options.feature_inlier_m;
    fo.lift_2d = options.feature_lift_2d;
    fo.scale_per_measure = options.feature_scale_per_measure;
    fo.ray_noise_2d = options.feature_ray_noise;
    fo.bucket_px = options.feature_bucket_px;
    fo.dedup_px = options.feature_dedup_px;
    fo.depth_slope = options.feature_depth_slope;
    Json fj = {{"status", "off"}, {"reason", "no vote in the mode carries its matches"}};
    if (!evidence.empty()) {
      const FeatureRefineResult fr = RefineOnFeatures(evidence, sample.intrinsics, fused, fo, &model, &sample);
      fj = fr.ToJson();
      fj["measures"] = evidence.size();
      double sd = 0, sm = 0;
      shift(fr.T_sample_from_a, fused, &sd, &sm);
      fj["shift_deg"] = sd;
      fj["shift_m"] = sm;
      fj["bound_deg"] = options.gate_sigma * base_deg;
      fj["bound_m"] = options.gate_sigma * base_m;
      if (!fr.ok) {
        fj["status"] = "failed";
      } else if (sd > options.gate_sigma * base_deg || sm > options.gate_sigma * base_m) {
        fj["status"] = "rejected";
        fj["reason"] = "the fit moved the fused motion " + std::to_string(sd) + " deg, " + std::to_string(sm * 1000) +
                       " mm: beyond gate_sigma x the votes' agreement";
      } else {
        fj["status"] = "accepted";
        fj["T"] = fusion_internal::MatrixToJson(fr.T_sample_from_a);
        current = fr.T_sample_from_a;
        current_name = "the feature refinement";
        base_deg = fr.sigma_deg;
        base_m = fr.sigma_m;
        out.T_sample_from_a = current;
        out.rotation_deg = AngleFromRigidDeg(current);
        out.residual_rms = fo.lift_2d ? fr.scale_m : fr.scale_px;  // in the unit of its 2D residuals
        out.iterations = fr.iterations;
        out.details["source"] = "features";
      }
    }
    out.details["feature_refinement"] = fj;
  }
  Json refinement = {{"status", "off"}};
  if (options.refine) {
    refinement["initial"] = current_name;
    IcpOptions icp_options = options.icp;
    icp_options.max_iterations = std::max(icp_options.max_iterations, options.view_icp_iterations);
    std::string failure, rejection;
    const IcpResult icp =
        fusion_internal::RefineByIcp(model, sample, icp_options, current, &failure, &refinement, prepared_sample);
    if (failure.empty()) {
      double shift_deg = 0, shift_m = 0;
      shift(icp.T_target_from_source, current, &shift_deg, &shift_m);
      const double bound_deg = std::min(options.max_refinement_shift_deg, options.gate_sigma * base_deg);
      const double bound_m = std::min(options.max_refinement_shift_m, options.gate_sigma * base_m);
      refinement["shift_deg"] = shift_deg;
      refinement["shift_m"] = shift_m;
      refinement["bound_deg"] = bound_deg;
      refinement["bound_m"] = bound_m;
      std::ostringstream why;
      if (!icp.converged)
        why << "ICP did not converge (" << icp.reason << ")";
      else if (shift_deg > bound_deg)
        why << "ICP moved the rotation " << shift_deg << " deg from " << current_name << " (bound " << bound_deg
            << ": gate_sigma x its uncertainty, at most max_refinement_shift_deg)";
      else if (shift_m > bound_m)
        why << "ICP moved the translation " << shift_m << " m from " << current_name << " (bound " << bound_m
            << ": gate_sigma x its uncertainty, at most max_refinement_shift_m)";
      else if (icp.fitness < options.min_refinement_fitness)
        why << "ICP fitness " << icp.fitness << " < " << options.min_refinement_fitness;
      rejection = why.str();
    }
    fusion_internal::SettleRefinement(icp, failure, rejection, current_name.c_str(), &out, &refinement);
    refinement["T"] = fusion_internal::MatrixToJson(icp.T_target_from_source);
  }
  out.details["refinement"] = refinement;
  return finish();
}

}  // namespace mdreg::eval
