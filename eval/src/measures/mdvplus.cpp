// MDv+, our fusion (eval/src/fusion/mdv_plus.cpp, mdv6d.cpp; eval/FUSION.md): the densest mode of
// the votes' kernels, then ICP from it. Its hooks: the ICP set-up scaled to frame A's depth (and
// the refinement skipped on scenes deeper than run.refine_max_depth_m), the sample's ICP target
// prepared beside the features, its in-plane 2D votes refitted with run.mdv_plus_model2d, and the
// votes' matches as evidence for mdv_plus.refine_features.
#include <string>

#include "eval_config.hpp"
#include "fusion/fusion.hpp"
#include "mdreg/icp.hpp"
#include "measures/vote.hpp"

namespace mdreg::eval {

namespace {

// What MDv+ keeps per model frame.
struct MdvPlusModel {
  MdvPlusOptions options;  // with the ICP scaled to A's depth, refine off beyond the depth limit
  double median_depth_m = 0;
};

}  // namespace

VoteState MdvPlusPrepareModel(const VoteModelInput& in) {
  const EvalConfig::Impl& c = in.config.impl();
  auto m = std::make_shared<MdvPlusModel>();
  m->options = c.mdv_plus;
  m->options.icp = IcpOptionsForDepth(in.a, c.mdv_plus.icp);
  m->median_depth_m = in.derived.median_depth_m;
  if (in.derived.median_depth_m > c.run.refine_max_depth_m) m->options.refine = false;
  if (m->options.feature_inlier_m == 0) m->options.feature_inlier_m = in.derived.ransac_threshold_m;
  return m;
}

// The sample's ICP target depends on nothing the measures compute. Null when the refinement is
// off; should preparing it fail, MdvPlus prepares it itself and reports why.
VoteState MdvPlusPreparePair(const VotePairInput& in) {
  const auto& m = *static_cast<const MdvPlusModel*>(in.model_state);
  if (!m.options.refine) return nullptr;
  return PrepareIcpTarget(in.b, m.options.icp);
}

Model2D MdvPlusRefitModel2D(const EvalConfig& config) {
  const EvalConfig::Impl& c = config.impl();
  return PlusModel(c.run, c.ransac2d.model);
}

bool MdvPlusWantsEvidence(const EvalConfig& config) { return config.impl().mdv_plus.refine_features; }

Estimate MdvPlusVote(const VoteInput& in) {
  const EvalConfig::Impl& c = in.config.impl();
  const auto& m = *static_cast<const MdvPlusModel*>(in.model_state);
  const auto* target = static_cast<const IcpTarget*>(in.pair_state);
  Estimate e = in.six_dof ? MdvPlus6D(in.votes, in.a, in.b, m.options, target).estimate
                          : MdvPlus(in.votes, in.a, in.b, m.options, target).estimate;
  e.details["model2d_votes"] = in.six_dof ? std::string("pose2d ") + ToString(c.pose2d.method)
                                          : std::string(ToString(MdvPlusRefitModel2D(in.config)));
  if (!m.options.refine && c.mdv_plus.refine)
    e.details["refinement"]["reason"] =
        "skipped: median depth " + std::to_string(m.median_depth_m) + " m > run.refine_max_depth_m";
  return e;
}

}  // namespace mdreg::eval
