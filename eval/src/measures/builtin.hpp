// The built-in measures: each descriptor in a file of its own (sift.cpp ... shot1344.cpp) that
// defines its factory, declared and listed in builtins.cpp. Internal to eval.
#pragma once
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "features2d/features2d.hpp"
#include "features3d/features3d.hpp"
#include "mdreg/eval.hpp"
#include "mdreg/measures.hpp"

namespace mdreg::eval {

// One line per built-in measure (builtins.cpp): id, name, modality, kind, factory.
const std::vector<MeasureInfo>& BuiltinMeasures();

// Built-in descriptors by id, with the given options (tests, benches): kSift .. kBrisk, and
// kFpfh .. kShot1344. Throws mdreg::Error for another id.
Features2D ComputeFeatures2D(int measure_id, const cv::Mat& rgb, const cv::Mat& mask, const Features2DOptions& options);
std::shared_ptr<const Prepared3D> Prepare3D(const Frame& frame, const Features3DOptions& options,
                                            const Derived3D& derived, const std::vector<int>& measure_ids);
// How many FPFH computations in this process fell back from computing each pair's features once
// to PCL's per-point SPFH (fpfh.cpp; tests check it stays 0 on real clouds).
std::uint64_t FpfhPclSpfhRuns();
// The slot of a registered 3D descriptor measure, made with `config`.
Descriptor3DSlot Slot3D(const MeasureInfo& info, const EvalConfig& config);

}  // namespace mdreg::eval
