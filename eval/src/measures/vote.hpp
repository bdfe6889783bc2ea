// A vote: a measure that fuses the pair's other estimates into one (MDv; a toy median in
// tests/eval/median_vote.cpp). Adding one is a file with its function and one registration line:
// a built-in's entry in builtins.cpp, or RegisterVote at run time. The evaluator runs every
// selected vote once the descriptors and combinations are done, and knows none by id. A vote that
// needs more (MDv+: an ICP set-up scaled to frame A, the sample's ICP target prepared beside the
// features, its 2D votes refitted with another 2D model) declares it in its VoteHooks. Internal to
// eval.
#pragma once
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "estimate.hpp"
#include "features2d/features2d.hpp"
#include "features3d/features3d.hpp"
#include "mdreg/eval.hpp"
#include "mdreg/frame.hpp"

namespace mdreg::eval {

// What a vote is given for one pair.
struct VoteInput {
  // Every voting estimate of the pair: the computed descriptors and combinations in id order, less
  // run.fusion_exclude; failed ones included (ok = false, with their reasons).
  const std::vector<Estimate>& votes;
  const Frame& a;
  const Frame& b;
  bool six_dof = true;  // false: an in-plane motion, the estimates' headline is rotation_deg
  const EvalConfig& config;
  std::uint64_t random_seed = 0;      // this vote's derived seed
  const void* model_state = nullptr;  // what its prepare_model hook made (null without one)
  const void* pair_state = nullptr;   // what its prepare_pair hook made for this pair (may be null)
};

// A vote's state, made by its hooks and handed back to it; the evaluator only keeps it.
using VoteState = std::shared_ptr<const void>;
// What prepare_model is given, once per model frame (after A's features and 3D parameters).
struct VoteModelInput {
  const Frame& a;
  const Derived3D& derived;  // A's derived 3D scale (median depth, RANSAC threshold)
  const EvalConfig& config;
};
// What prepare_pair is given, per pair, beside the descriptors' work on frame B.
struct VotePairInput {
  const Frame& b;
  const void* model_state;
  const EvalConfig& config;
};
// What a vote may declare beyond its function; every member is optional.
struct VoteHooks {
  std::function<VoteState(const VoteModelInput&)> prepare_model;  // may throw: the model is refused
  // Its time counts in the vote's seconds. Should it throw, the vote gets a null pair_state.
  std::function<VoteState(const VotePairInput&)> prepare_pair;
  // On in-plane motions, the 2D model its 2D votes (descriptors and 2D combinations) are refitted
  // with, on the same matches, when it differs from ransac2d.model.
  std::function<Model2D(const EvalConfig&)> refit_model2d;
  // On 6-DoF motions, whether the votes must carry their matches as geometry (Estimate::evidence).
  std::function<bool(const EvalConfig&)> wants_evidence;
  bool default_pose = false;  // when selected, a registration's pose unless pose_from says otherwise
};

// One estimate from the votes: ok with its pose (six_dof) or its rotation_deg (in-plane), or failed
// with a reason. T_sample_from_a is the vote's pose on either motion model and must be set when ok
// (an Estimate starts as the identity). Called concurrently for different pairs; deterministic.
using VoteFn = std::function<Estimate(const VoteInput&)>;

// Adds a vote measure (kind fusion, modality fused) and returns its id; names and ids as
// RegisterDescriptor2D (mdreg/measures.hpp).
int RegisterVote(const std::string& name, VoteFn vote, Json provenance = Json::object(), int id = -1);
// The same for a vote with hooks.
int RegisterVote(const std::string& name, VoteFn vote, VoteHooks hooks, Json provenance = Json::object(), int id = -1);

}  // namespace mdreg::eval

namespace mdreg {
struct VoteBehaviour {
  eval::VoteFn fn;
  eval::VoteHooks hooks;
};
}  // namespace mdreg
