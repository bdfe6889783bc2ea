// Shared by mdv.cpp and mdv_plus.cpp: who votes, and JSON of what the fusion reports.
#pragma once
#include <Eigen/Core>
#include <vector>

#include "fusion/fusion.hpp"

namespace mdreg::eval::fusion_internal {

struct Vote {
  int id = -1;
  Modality modality = Modality::k2D;
  double angle_deg = 0;
  const Estimate* estimate = nullptr;
};

// The votes of `estimates` in input order: ok, not fused (ids 0..9), >= min_inliers inliers and
// a finite rotation. Throws mdreg::Error for a measure id out of range. `record` (if not null)
// receives one entry per estimate: id, name, rotation, whether it votes and why not.
std::vector<Vote> CollectVotes(const std::vector<Estimate>& estimates, std::size_t min_inliers, Json* record);

// The winning cluster: the best by `better(candidate, current)` among the clusters that hold both
// modalities when need_both (all of them otherwise); -1 if none qualifies. Earlier wins ties.
template <class Better>
int PickWinner(const std::vector<VoteCluster>& clusters, bool need_both, Better better) {
  int winner = -1;
  for (std::size_t k = 0; k < clusters.size(); ++k) {
    const VoteCluster& c = clusters[k];
    if (need_both && !(c.has_2d && c.has_3d)) continue;
    if (winner < 0 || better(c, clusters[winner])) winner = static_cast<int>(k);
  }
  return winner;
}

// The winner rules, one per vote, the same in-plane and on SE(3).
// MDv (the report): the largest cluster; ties: lower spread (then the earlier, PickWinner).
inline bool LargerCluster(const VoteCluster& c, const VoteCluster& best) {
  return c.members.size() > best.members.size() ||
         (c.members.size() == best.members.size() && c.spread_deg < best.spread_deg);
}
// MDv+: the densest mode; exact ties: more members, then lower spread (then the earlier).
inline bool DenserMode(const VoteCluster& c, const VoteCluster& best) {
  return c.density > best.density || (c.density == best.density && LargerCluster(c, best));
}

double SigmaDeg(const Vote& v, const MdvPlusOptions& o, bool* from_fit);  // mdv_plus.cpp

// Point-to-plane ICP of model onto sample from `initial` (mdv_plus.cpp): sets *failure when ICP
// gave no motion, and records converged, icp_reason, fitness, rmse_m, iterations, seconds and the
// point counts into *refinement. prepared_sample: the sample's ICP target, or null.
IcpResult RefineByIcp(const Frame& model, const Frame& sample, const IcpOptions& options,
                      const Eigen::Matrix4d& initial, std::string* failure, Json* refinement,
                      const IcpTarget* prepared_sample);

// The refinement's outcome into *refinement (status, reason): failed to run (`failure`), rejected
// by the caller's checks (`rejection`), else accepted, when the ICP motion becomes *out's estimate.
void SettleRefinement(const IcpResult& icp, const std::string& failure, const std::string& rejection,
                      const char* fallback, Estimate* out, Json* refinement);

// Vote `vote`'s weight in the winning cluster (mdv_plus.cpp), 0 when it is not a member or there is
// no winner; members_of[k] lists cluster k's vote indices in the order of its weights.
double WinnerWeight(const FusionResult& result, const std::vector<std::vector<std::size_t>>& members_of,
                    std::size_t vote, bool* in_winner);

Json MatrixToJson(const Eigen::MatrixXd& m);  // row-major nested arrays
const char* ModalityName(Modality modality);

}  // namespace mdreg::eval::fusion_internal
