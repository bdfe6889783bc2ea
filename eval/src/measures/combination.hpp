// A combination: one fit over several descriptors' matches. 3D (MD3dR, MD3dUR): which
// correspondences, from the inputs' matches, fitted with the 3D RANSAC. 2D (MD2dR): the point
// pairs from the inputs' features and matches, and their in-plane fit. Adding one is a file with
// its functions and its entry in builtins.cpp, which names the descriptors it consumes; the
// evaluator computes those, runs the combination after their matching, knowing none by id.
// Internal to eval.
#pragma once
#include <functional>
#include <map>
#include <vector>

#include "estimate.hpp"
#include "features2d/features2d.hpp"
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

struct Combination2DInput {
  // The declared inputs whose features exist on both sides, in declared order: A's features,
  // B's, and their matches.
  const std::vector<const Features2D*>& a;
  const std::vector<const Features2D*>& b;
  const std::vector<std::vector<Correspondence>>& matches;
  const EvalConfig& config;
};
// The point pairs its pose is fitted to and scored on.
using Pairs2DFn = std::function<std::vector<PointPair2D>(const Combination2DInput&)>;
// Its in-plane fit with the given RANSAC options (its own, or a vote's refit model).
using Fit2DFn = std::function<Estimate(const Combination2DInput&, const Ransac2DOptions&)>;

}  // namespace mdreg::eval

namespace mdreg {
struct CombinationBehaviour {
  std::vector<int> inputs;      // the descriptors it consumes, by measure id
  eval::Combine3DFn combine3d;  // 3D combinations
  eval::Pairs2DFn pairs2d;      // 2D combinations: both
  eval::Fit2DFn fit2d;
};
}  // namespace mdreg
