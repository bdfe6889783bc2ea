// Scoring a registration against a catalogue sample's ground truth: every error and ratio of
// eval/METRICS.md for every measure of the registration. All the ground-truth maths of mdreg-eval,
// batch and score is here; the registration itself never sees the ground truth.
#pragma once
#include "mdreg/catalogue.hpp"
#include "mdreg/eval.hpp"
#include "mdreg/register.hpp"

namespace mdreg {

// `registration` is of scene.a against sample.frame, made with the sample's motion model
// (SampleMotion) and, for repeatable seeds, seed_key = sample.Id(). Throws mdreg::Error when its
// motion model is not the sample's.
SampleResult Score(const SceneRecord& scene, const SampleRecord& sample, const Registration& registration);

// The motion model a sample's kind calls for (dataset/SCHEMA.md "Sample kinds").
MotionModel SampleMotion(SampleKind kind);
// What Evaluator gives Registrar for one sample: its seed key, motion model and image mask, and
// the mutual 3D matches when the sample has a ground truth to score them against.
PairOptions PairOptionsFor(const SampleRecord& sample);

}  // namespace mdreg
