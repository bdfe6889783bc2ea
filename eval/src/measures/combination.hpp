// A 3D combination: one rigid fit over several 3D descriptors' matches (MD3dR, MD3dUR). Adding one
// is a file with its function (which correspondences, from the inputs' matches) and its entry in
// builtins.cpp, which names the descriptors it consumes; the evaluator computes those, runs the
// combination after the 3D matching and fits it with the 3D RANSAC, knowing none by id. Internal
// to eval.
#pragma once
#include <functional>
#include <map>
#include <vector>

#include "estimate.hpp"
#include "mdreg/eval.hpp"

namespace mdreg::eval {

struct Combination3DInput {
  // Every computed 3D descriptor's best-K matches (after the uniqueness filter), by measure id;
  // the combination's declared inputs are among them.
  const std::map<int, std::vector<Correspondence>>& matches;
  const EvalConfig& config;
};

// The correspondences to fit, from the inputs' matches. Deterministic; may be called concurrently.
using Combine3DFn = std::function<std::vector<Correspondence>(const Combination3DInput&)>;

}  // namespace mdreg::eval

namespace mdreg {
struct CombinationBehaviour {
  std::vector<int> inputs;  // the descriptors it consumes, by measure id
  eval::Combine3DFn combine3d;
};
}  // namespace mdreg
