// The evaluator's configuration: every component's options struct, plus run-level settings.
// Field names are listed once (config.cpp, Fields()); values and defaults live in the structs.
#pragma once
#include <cstdint>
#include <string>
#include <type_traits>
#include <variant>
#include <vector>

#include "features2d/features2d.hpp"
#include "features2d/pose2d.hpp"
#include "features3d/features3d.hpp"
#include "fusion/fusion.hpp"
#include "mdreg/eval.hpp"

namespace mdreg {

// default, or report: the 2014 run's fixed parameters (ApplyProfile).
enum class RunProfile { kDefault, kReport };
// The 2D model of MDv+'s 2D votes; same: ransac2d.model.
enum class PlusModel2D { kSame, kHomography, kSimilarity, kAffine };

}  // namespace mdreg

namespace mdreg::eval {
template <>
struct EnumNames<RunProfile> {
  static constexpr const char* kNames[] = {"default", "report"};
};
template <>
struct EnumNames<PlusModel2D> {
  static constexpr const char* kNames[] = {"same", "homography", "similarity", "affine"};
};
}  // namespace mdreg::eval

namespace mdreg {

inline constexpr double kMaxPluginTimeoutS = 86400;  // run.plugin_timeout_s: at most a day

struct RunOptions {
  RunProfile profile = RunProfile::kDefault;
  std::string measures = "all";       // comma list of names or ids, or "all"
  std::uint64_t random_seed = 1;      // base seed; each sample and measure derives its own
  bool md3dur_with_shot1344 = false;  // MD3dUR: intersect SHOT1344 too
  // MDv+ refines by ICP only on scenes whose median depth is below this (m): beyond it the Kinect
  // noise (sigma > 1 cm) makes ICP less precise than the fused votes (measured on a 3-5 m room:
  // fused 0.007 deg, ICP at pixel step 4 0.069 deg, at step 2 no convergence in 1.8 s).
  double refine_max_depth_m = 2.5;
  // The 2D model of MDv+'s 2D votes. Reading the angle of a full homography is what limits 2D
  // accuracy (Kinect fixture, 156 exact samples: SIFT 0.033/0.208 deg mean/max with the
  // homography, 0.010/0.040 with a similarity fit to the same matches), so MDv+ votes with a
  // similarity fit whatever ransac2d.model the 2D measures use. "same": ransac2d.model.
  PlusModel2D mdv_plus_model2d = PlusModel2D::kSimilarity;
  // Measures whose estimates do not vote in MDv and MDv+ (comma list of names or ids; "" none).
  std::string fusion_exclude = "";
  // The time limit of one plugin Compute call (s); beyond it the worker is killed and that
  // measure's row fails (eval/PLUGINS.md). Starting a worker may take max(this, 60 s).
  double plugin_timeout_s = 300;
  void Check() const;
  template <class Self, class Visitor>  // each field once (eval/src/options.hpp)
  static void VisitFields(Self& s, Visitor&& v) {
    v("profile", s.profile);
    v("measures", s.measures);
    v("random_seed", s.random_seed);
    v("md3dur_with_shot1344", s.md3dur_with_shot1344);
    v("refine_max_depth_m", s.refine_max_depth_m);
    v("mdv_plus_model2d", s.mdv_plus_model2d);
    v("fusion_exclude", s.fusion_exclude);
    v("plugin_timeout_s", s.plugin_timeout_s);
  }
};
// MDv+'s 2D model in effect.
eval::Model2D PlusModel(const RunOptions& run, eval::Model2D model2d);

struct EvalConfig::Impl {
  RunOptions run;
  eval::Features2DOptions features2d;
  eval::Match2DOptions match2d;
  eval::Ransac2DOptions ransac2d;
  eval::Pose2DOptions pose2d;
  eval::Features3DOptions features3d;
  eval::Match3DOptions match3d;
  eval::Ransac3DOptions ransac3d;
  eval::VoteOptions vote;
  eval::MdvPlusOptions mdv_plus;
};

// std::uint64_t is std::size_t here (LP64), so one alternative serves both.
static_assert(std::is_same_v<std::uint64_t, std::size_t>);
// Every field type of the options structs; enums are named at this boundary only.
using FieldPtr =
    std::variant<int*, double*, float*, bool*, std::string*, std::size_t*, eval::Model2D*, eval::Method2D*,
                 eval::AngleReading*, eval::Pose2D*, eval::Profile3D*, eval::Keypoints3D*, RunProfile*, PlusModel2D*>;
struct Field {
  std::string key;  // section.field or section.sub.field
  FieldPtr ptr;
};
// Every configuration field, "section.field", from the structs' VisitFields, in section order.
std::vector<Field> Fields(EvalConfig::Impl& impl);

// Measure ids selected by run.measures (sorted; "all": every registered measure).
std::vector<int> SelectedMeasures(const RunOptions& run);
// A comma list of registered measure names or ids, sorted and deduplicated; "all" is every
// registered measure. Throws mdreg::Error naming `key` for an unknown or repeated entry, and for
// an empty list unless allow_empty.
std::vector<int> ParseMeasureList(const std::string& list, const std::string& key, bool allow_empty);
// The command lines' --set KEY=VALUE items (mdreg-eval and `mdreg-eval register`), applied in
// order; throws mdreg::Error for an item without '=' or a bad key or value.
void ApplySets(EvalConfig* config, const std::vector<std::string>& sets);
// Per-sample, per-measure seed, independent of thread count and evaluation order.
std::uint64_t DeriveSeed(std::uint64_t base, const std::string& sample_id, int measure_id);

}  // namespace mdreg
