// MDv, the 2014 report's multi-descriptor voting, kept faithful: votes in id order, each cluster
// anchored at its first vote, plain mean of the winner. Its known weaknesses (order dependence
// through the anchor, dilution by coarse votes) are deliberate here; MDv+ fixes them.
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

const char* ModalityName(Modality modality) {
  switch (modality) {
    case Modality::k2D:
      return "2D";
    case Modality::k3D:
      return "3D";
    case Modality::kFused:
      return "fused";
  }
  return "?";
}

Json MatrixToJson(const Eigen::MatrixXd& m) {
  Json rows = Json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    Json row = Json::array();
    for (Eigen::Index c = 0; c < m.cols(); ++c) row.push_back(m(r, c));
    rows.push_back(row);
  }
  return rows;
}

std::vector<Vote> CollectVotes(const std::vector<Estimate>& estimates, std::size_t min_inliers, Json* record) {
  std::vector<Vote> votes;
  if (record) *record = Json::array();
  for (const Estimate& e : estimates) {
    if (!FindMeasure(e.measure_id)) {
      throw Error("fusion input: estimate with measure_id " + std::to_string(e.measure_id) +
                  ", which is not a registered measure");
    }
    const Modality modality = MeasureModality(e.measure_id);
    std::string why;
    if (modality == Modality::kFused) {
      why = "fused measure";
    } else if (!e.ok) {
      why = "failed: " + e.reason;
    } else if (e.inliers < min_inliers) {
      why = std::to_string(e.inliers) + " inliers < min_inliers " + std::to_string(min_inliers);
    } else if (!std::isfinite(e.rotation_deg)) {
      why = "rotation not finite";
    }
    if (record) {
      Json r = {{"measure_id", e.measure_id},
                {"measure", MeasureName(e.measure_id)},
                {"modality", ModalityName(modality)},
                {"rotation_deg", e.rotation_deg},
                {"inliers", e.inliers},
                {"votes", why.empty()}};
      if (!why.empty()) r["why_not"] = why;
      record->push_back(std::move(r));
    }
    if (why.empty()) votes.push_back({e.measure_id, modality, WrapDeg(e.rotation_deg), &e});
  }
  return votes;
}

}  // namespace fusion_internal

using fusion_internal::Vote;

void VoteOptions::Check() const {
  if (!(vote_threshold_deg > 0 && vote_threshold_deg < 180)) {
    std::ostringstream s;
    s << "VoteOptions.vote_threshold_deg = " << vote_threshold_deg << ": must be in (0, 180)";
    throw Error(s.str());
  }
  if (!(translation_threshold_m > 0 && std::isfinite(translation_threshold_m))) {
    std::ostringstream s;
    s << "VoteOptions.translation_threshold_m = " << translation_threshold_m << ": must be > 0";
    throw Error(s.str());
  }
}

Json VoteCluster::ToJson() const {
  Json names = Json::array();
  for (int id : members) names.push_back(MeasureName(id));
  Json j = {{"members", members},   {"member_names", names},    {"first_deg", first_deg},
            {"mean_deg", mean_deg}, {"spread_deg", spread_deg}, {"has_2d", has_2d},
            {"has_3d", has_3d},     {"weights", weights},       {"density", density}};
  if (six_dof) {
    j["T"] = fusion_internal::MatrixToJson(T);
    j["spread_m"] = spread_m;
  }
  return j;
}

Json FusionResult::ToJson() const {
  Json clusters_json = Json::array();
  for (const VoteCluster& c : clusters) clusters_json.push_back(c.ToJson());
  const Estimate& e = estimate;
  return {{"measure_id", e.measure_id},
          {"measure", MeasureName(e.measure_id)},
          {"ok", e.ok},
          {"reason", e.reason},
          {"rotation_deg", e.rotation_deg},
          {"T_sample_from_a", fusion_internal::MatrixToJson(e.T_sample_from_a)},
          {"correspondences", e.correspondences},
          {"inliers", e.inliers},
          {"inlier_rate", e.inlier_rate},
          {"residual_rms", e.residual_rms},
          {"iterations", e.iterations},
          {"seconds", e.seconds},
          {"clusters", clusters_json},
          {"winner", winner},
          {"details", e.details}};
}

FusionResult MultiDescriptorVote(const std::vector<Estimate>& estimates, const VoteOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  options.Check();
  FusionResult result;
  Estimate& out = result.estimate;
  out.measure_id = kMdv;
  Json record;
  std::vector<Vote> votes = fusion_internal::CollectVotes(estimates, options.min_inliers, &record);
  // The report casts the votes in id order; stable so that equal ids keep the input order.
  std::stable_sort(votes.begin(), votes.end(), [](const Vote& x, const Vote& y) { return x.id < y.id; });

  // Clusters as (first vote, offsets of the members from it).
  std::vector<std::vector<double>> offsets;
  for (const Vote& v : votes) {
    std::size_t k = 0;
    for (; k < result.clusters.size(); ++k) {
      if (std::abs(WrapDeg(v.angle_deg - result.clusters[k].first_deg)) <= options.vote_threshold_deg) break;
    }
    if (k == result.clusters.size()) {
      VoteCluster c;
      c.first_deg = v.angle_deg;
      result.clusters.push_back(c);
      offsets.emplace_back();
    }
    VoteCluster& c = result.clusters[k];
    c.members.push_back(v.id);
    c.has_2d = c.has_2d || v.modality == Modality::k2D;
    c.has_3d = c.has_3d || v.modality == Modality::k3D;
    offsets[k].push_back(WrapDeg(v.angle_deg - c.first_deg));
  }
  for (std::size_t k = 0; k < result.clusters.size(); ++k) {
    VoteCluster& c = result.clusters[k];
    const double n = static_cast<double>(c.members.size());
    double mean_offset = 0;
    for (double d : offsets[k]) mean_offset += d;
    mean_offset /= n;
    double var = 0;
    for (double d : offsets[k]) var += (d - mean_offset) * (d - mean_offset);
    c.mean_deg = WrapDeg(c.first_deg + mean_offset);
    c.spread_deg = std::sqrt(var / n);
    c.weights.assign(c.members.size(), 1.0 / n);
  }

  // The report's rule needs both modalities. When one modality cast no vote at all (no valid
  // depth, no texture) no cluster could hold both: then the largest cluster wins, and the details
  // say so, rather than failing a sample that the other modality measured.
  bool any_2d = false, any_3d = false;
  for (const Vote& v : votes) {
    any_2d = any_2d || v.modality == Modality::k2D;
    any_3d = any_3d || v.modality == Modality::k3D;
  }
  const bool need_both = any_2d && any_3d;
  // Largest; ties: lower spread, then the earlier cluster.
  result.winner = fusion_internal::PickWinner(result.clusters, need_both, fusion_internal::LargerCluster);

  out.correspondences = votes.size();
  if (votes.empty()) {
    out.reason = "no estimate voted (none ok with >= " + std::to_string(options.min_inliers) + " inliers)";
  } else if (result.winner < 0) {
    out.reason = "no vote cluster holds both 2D and 3D votes (" + std::to_string(result.clusters.size()) +
                 " clusters from " + std::to_string(votes.size()) + " votes)";
  } else {
    const VoteCluster& w = result.clusters[result.winner];
    out.ok = true;
    out.rotation_deg = w.mean_deg;
    out.T_sample_from_a = RotationAboutOpticalAxis(w.mean_deg);
    out.inliers = w.members.size();
    out.inlier_rate = static_cast<double>(out.inliers) / static_cast<double>(votes.size());
  }
  Json clusters_json = Json::array();
  for (const VoteCluster& c : result.clusters) clusters_json.push_back(c.ToJson());
  out.details = {{"options", options.ToJson()},
                 {"votes", record},
                 {"clusters", clusters_json},
                 {"winner", result.winner},
                 {"both_modalities_required", need_both}};
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace mdreg::eval
