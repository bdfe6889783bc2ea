// What scoring needs of a scene's frame A, the same for every sample of the scene: made once per
// scene by the evaluator, once per call by the public Score (mdreg/score.hpp).
#pragma once
#include <Eigen/Core>
#include <memory>
#include <vector>

#include "mdreg/score.hpp"

namespace mdreg {

struct SceneScoring {
  std::vector<Eigen::Vector3d> points;  // A's valid points, for the true RMSE
  std::vector<Eigen::Vector3f> grid;    // A's 1 cm grid, for the 3dmatch ground truth (InfoGrid)
  static std::shared_ptr<const SceneScoring> Of(const Frame& a);
};

// Score(scene, sample, registration) with `a` made from scene.a.
SampleResult Score(const SceneScoring& a, const SceneRecord& scene, const SampleRecord& sample,
                   const Registration& registration);

}  // namespace mdreg
