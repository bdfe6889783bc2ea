// The evaluator's public face: configuration, per-sample evaluation and its typed result.
// Descriptor, matching, RANSAC and fusion internals (OpenCV, PCL) stay in eval/src.
#pragma once
#include <Eigen/Core>
#include <algorithm>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "mdreg/catalogue.hpp"
#include "mdreg/fields.hpp"
#include "mdreg/metadata.hpp"

namespace mdreg {

// The effective configuration of every component, as one JSON tree whose defaults come from the
// components' option structs (never restated). Keys are "section.field", e.g. "ransac2d.threshold_px".
// A --config file: mdreg/fields.hpp's limits, shared by the three tools.
inline constexpr std::size_t kMaxConfigBytes = kMaxConfigFileBytes;
inline constexpr int kMaxConfigDepth = kMaxConfigFileDepth;

class EvalConfig {
 public:
  static EvalConfig Defaults();
  // TOML (.toml) or JSON (.json) file mirroring ToJson(); unknown keys are errors naming the file.
  static EvalConfig FromFile(const std::string& path);
  // Sets one field from text ("0.1", "true", "magsac"); throws mdreg::Error naming the key.
  void Set(const std::string& key, const std::string& value);
  void SetJson(const std::string& key, const Json& value);
  Json ToJson() const;  // nested: {"section": {"field": value}}
  std::string ToToml() const;
  void Check() const;  // every component's Check()
  // The order a set of (key, value) pairs is applied in: run.profile first, so that every explicit
  // value overrides the profile's whatever the order it came in (FromFile; the Python options from
  // keywords, a dict or JSON). One at a time, Set and SetJson apply a profile over earlier values.
  template <class Items>
  static void ProfileFirst(Items* items) {
    std::stable_partition(items->begin(), items->end(), [](const auto& kv) { return kv.first == "run.profile"; });
  }
  EvalConfig();
  ~EvalConfig();
  EvalConfig(const EvalConfig&);
  EvalConfig& operator=(const EvalConfig&);

  struct Impl;  // eval/src/eval_config.hpp
  const Impl& impl() const { return *impl_; }
  Impl& impl() { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

struct MeasureResult {
  int measure_id = -1;
  std::string measure;  // SIFT ... MDv+
  bool ok = false;
  std::string reason;
  double computed_rotation_deg = 0;
  double error_deg = 0;  // signed, wrapped to (-180, 180]
  double abs_error_deg = 0;
  std::size_t correspondences = 0, inliers = 0;
  double inlier_rate = 0;
  int iterations = 0;
  double seconds = 0;
  // The 6-DoF estimate (every measure: 2D ones from their pose fit), NaN when there is none.
  Eigen::Matrix4d T_sample_from_a = Eigen::Matrix4d::Constant(std::numeric_limits<double>::quiet_NaN());
  // The homography: 2D measures on rotation samples, NaN otherwise.
  Eigen::Matrix3d H_sample_from_a = Eigen::Matrix3d::Constant(std::numeric_limits<double>::quiet_NaN());
  // The standard metrics against the ground truth (eval/METRICS.md), NaN where undefined.
  double rre_deg = std::numeric_limits<double>::quiet_NaN();  // geodesic rotation error
  double rte_m = std::numeric_limits<double>::quiet_NaN();    // translation error
  double rmse_m = std::numeric_limits<double>::quiet_NaN();   // true RMSE of A's valid points
  double ir_gt = std::numeric_limits<double>::quiet_NaN();    // ground-truth inlier ratio
  // The protocols' own per-pair errors (mdreg/metrics.hpp), NaN without a pose.
  double superglue_error_deg = std::numeric_limits<double>::quiet_NaN();  // auc
  double imc_error_deg = std::numeric_limits<double>::quiet_NaN();        // imc
  double info_error_m2 = std::numeric_limits<double>::quiet_NaN();        // 3dmatch
  double ir_mutual = std::numeric_limits<double>::quiet_NaN();            // 3dmatch: IR over all mutual matches (3D)
  // 3dmatch: the same matches' IR at tau1 = 1, 2, ..., 20 cm (metrics::InlierRatioTau1Grid); 3D
  // descriptors on samples with a ground truth, empty otherwise.
  std::vector<double> ir_mutual_tau1;
  // mdreg's ground-truth check of a 2D measure's best-K matches: the fraction within 1, 3, 5 and
  // 10 px (eval/METRICS.md); empty without matches or ground truth.
  std::vector<double> bestk_fraction_px;
  // hpatches (D2-Net): the fraction of ALL mutual nearest neighbours within 1, 2, ..., 10 px of the
  // ground truth; 2D descriptors on samples with a ground truth (zeros when the descriptor failed),
  // empty otherwise.
  std::vector<double> mma_mutual_px;
  Json details = Json::object();
};

struct SampleResult {
  std::string scene, sample;
  GroundTruth gt = GroundTruth::kExact;
  double rotation_deg = 0, reference_angle_deg = 0;
  SampleKind kind = SampleKind::kRotation;
  double overlap = std::numeric_limits<double>::quiet_NaN();           // view samples
  double view_angle_deg = std::numeric_limits<double>::quiet_NaN();    // geodesic angle of T_gt
  double gt_translation_m = std::numeric_limits<double>::quiet_NaN();  // |t| of T_gt
  std::vector<MeasureResult> measures;  // in measure id order, only the selected measures
  double seconds = 0;                   // wall time of the whole sample
};

inline constexpr int kMaxThreads = 256;  // --threads is bounded: each thread is a TBB worker

// OpenCV's and PCL's own log lines, for the whole process: never on stdout (where both print their
// info lines, amid our tables). OpenCV's warnings go to stderr unless quiet; PCL's per-point
// warnings never print: the evaluator counts them in the details (keypoints_without_descriptor).
// Only errors reach stderr when quiet. mdreg-eval and the Python module set it at start.
void SetLibraryLogs(bool quiet);
// OpenCV's own parallelism, process-wide: at most `threads`, as the evaluator's (results do not
// depend on it). mdreg-eval sets it from --threads, the Python Evaluator from its threads.
void SetLibraryThreads(int threads);

class Evaluator {
 public:
  // threads: worker threads for the 2D/3D pipelines and descriptors; results do not depend on it.
  Evaluator(const EvalConfig& config, int threads);
  ~Evaluator();
  // The model side (scene A) is computed on first use and cached per scene name.
  SampleResult Evaluate(const SceneRecord& scene, const SampleRecord& sample);
  void ClearCache();

  // One sample for EvaluateInOrder: its scene (shared by the scene's samples) and itself.
  struct Job {
    std::shared_ptr<const SceneRecord> scene;
    SampleRecord sample;
  };
  // Evaluates a stream of samples, up to `in_flight` (>= 1) at once on the evaluator's threads, so
  // that one sample's serial parts (reading, scoring, the model side) overlap another's work.
  // next(&job) fills the next sample, or returns false at the end; it is called in order, by one
  // thread at a time (a catalogue is read by one thread). done(result) gets each result in next()'s
  // order, one at a time, and returns false to take no further sample (those in flight finish and
  // are passed to done too). Each result is the one Evaluate gives (only its timings differ); the
  // model side is prepared once per scene, in order, and the cache holds only the latest scene.
  void EvaluateInOrder(const std::function<bool(Job*)>& next, const std::function<bool(SampleResult&&)>& done,
                       int in_flight);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mdreg
