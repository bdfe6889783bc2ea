// A vote: a measure that fuses the pair's other estimates into one (MDv; a toy median in
// tests/eval/median_vote.cpp). Adding one is a file with its function and one registration line:
// a built-in's entry in builtins.cpp, or RegisterVote at run time. The evaluator runs every
// selected vote once the descriptors and combinations are done, and knows none by id (MDv+, whose
// refinement needs the model side's ICP set-up, is the one vote it runs itself). Internal to eval.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "estimate.hpp"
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
  std::uint64_t random_seed = 0;  // this vote's derived seed
};

// One estimate from the votes: ok with its pose (six_dof) or its rotation_deg (in-plane), or failed
// with a reason. T_sample_from_a is the vote's pose on either motion model and must be set when ok
// (an Estimate starts as the identity). Called concurrently for different pairs; deterministic.
using VoteFn = std::function<Estimate(const VoteInput&)>;

// Adds a vote measure (kind fusion, modality fused) and returns its id; names and ids as
// RegisterDescriptor2D (mdreg/measures.hpp).
int RegisterVote(const std::string& name, VoteFn vote, Json provenance = Json::object(), int id = -1);

}  // namespace mdreg::eval

namespace mdreg {
struct VoteBehaviour {
  eval::VoteFn fn;
};
}  // namespace mdreg
