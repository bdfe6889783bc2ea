// MDv+, our fusion (eval/src/fusion/mdv_plus.cpp, mdv6d.cpp; eval/FUSION.md): the densest mode of
// the votes' kernels, then ICP from it. Its hooks: the ICP set-up scaled to frame A's depth (and
// the refinement skipped on scenes deeper than mdv_plus.refine_max_depth_m), the sample's ICP
// target prepared beside the features, its in-plane 2D votes refitted with mdv_plus.model2d, and
// the votes' matches as evidence for mdv_plus.refine_features. Its options section is mdv_plus.
#include <string>

#include "eval_config.hpp"
#include "fusion/fusion.hpp"
#include "mdreg/icp.hpp"
#include "measures/vote.hpp"

namespace mdreg::eval {

// mdv_plus: the fusion's options (MdvPlusOptions, fusion.hpp) and the measure's own two.
struct MdvPlusSection {
  MdvPlusOptions fusion;
  // The ICP refinement runs only on scenes whose median depth is below this (m): beyond it the
  // Kinect noise (sigma > 1 cm) makes ICP less precise than the fused votes (measured on a 3-5 m
  // room: fused 0.007 deg, ICP at pixel step 4 0.069 deg, at step 2 no convergence in 1.8 s).
  double refine_max_depth_m = 2.5;
  // The 2D model of MDv+'s 2D votes. Reading the angle of a full homography is what limits 2D
  // accuracy (Kinect fixture, 156 exact samples: SIFT 0.033/0.208 deg mean/max with the
  // homography, 0.010/0.040 with a similarity fit to the same matches), so MDv+ votes with a
  // similarity fit whatever ransac2d.model the 2D measures use. "same": ransac2d.model.
  PlusModel2D model2d = PlusModel2D::kSimilarity;
  void Check() const {
    fusion.Check();
    RequireOption(refine_max_depth_m > 0, "mdv_plus.refine_max_depth_m", refine_max_depth_m, "must be > 0");
  }
  template <class Self, class Visitor>  // each field once (options.hpp); the fusion's unprefixed
  static void VisitFields(Self& s, Visitor&& v) {
    MdvPlusOptions::VisitFields(s.fusion, v);
    v("refine_max_depth_m", s.refine_max_depth_m);
    v("model2d", s.model2d);
  }
};

namespace {

const MdvPlusSection& Section(const EvalConfig& config) {
  return config.impl().sections.at("mdv_plus").As<MdvPlusSection>();
}

// What MDv+ keeps per model frame.
struct MdvPlusModel {
  MdvPlusOptions options;  // with the ICP scaled to A's depth, refine off beyond the depth limit
  double median_depth_m = 0;
};

}  // namespace

std::shared_ptr<const OptionsSection> MdvPlusOptionsSection() { return OptionsSection::Of<MdvPlusSection>("mdv_plus"); }

VoteState MdvPlusPrepareModel(const VoteModelInput& in) {
  const MdvPlusSection& s = Section(in.config);
  auto m = std::make_shared<MdvPlusModel>();
  m->options = s.fusion;
  m->options.icp = IcpOptionsForDepth(in.a, s.fusion.icp);
  m->median_depth_m = in.derived.median_depth_m;
  if (in.derived.median_depth_m > s.refine_max_depth_m) m->options.refine = false;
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
  switch (Section(config).model2d) {
    case PlusModel2D::kSame:
      return config.impl().ransac2d.model;
    case PlusModel2D::kHomography:
      return Model2D::kHomography;
    case PlusModel2D::kSimilarity:
      return Model2D::kSimilarity;
    case PlusModel2D::kAffine:
      return Model2D::kAffine;
  }
  return config.impl().ransac2d.model;
}

bool MdvPlusWantsEvidence(const EvalConfig& config) { return Section(config).fusion.refine_features; }

Estimate MdvPlusVote(const VoteInput& in) {
  const EvalConfig::Impl& c = in.config.impl();
  const auto& m = *static_cast<const MdvPlusModel*>(in.model_state);
  const auto* target = static_cast<const IcpTarget*>(in.pair_state);
  Estimate e = in.six_dof ? MdvPlus6D(in.votes, in.a, in.b, m.options, target).estimate
                          : MdvPlus(in.votes, in.a, in.b, m.options, target).estimate;
  e.details["model2d_votes"] = in.six_dof ? std::string("pose2d ") + ToString(c.pose2d.method)
                                          : std::string(ToString(MdvPlusRefitModel2D(in.config)));
  if (!m.options.refine && Section(in.config).fusion.refine)
    e.details["refinement"]["reason"] =
        "skipped: median depth " + std::to_string(m.median_depth_m) + " m > mdv_plus.refine_max_depth_m";
  return e;
}

}  // namespace mdreg::eval
