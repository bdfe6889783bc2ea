// What mdreg-dataset does, as library functions: ingest (with the static-pair and ground-truth
// decision), rotate (rotation samples), view (view samples) and verify; import-tum is ImportTum
// (mdreg/tum.hpp, its own library for the PNG decoding). The CLI (dataset_main.cpp) and Python
// (mdreg.ingest / rotate / view / import_tum / verify) are thin layers over these. Each throws
// mdreg::Error on bad input, names the file or field, and prints nothing.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "mdreg/catalogue.hpp"
#include "mdreg/fields.hpp"
#include "mdreg/frame.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/progress.hpp"
#include "mdreg/view.hpp"

namespace mdreg {

// The Kinect noise model's fields, in configuration order (its header is shared; the fields are
// listed here, once).
template <>
struct FieldList<KinectNoiseOptions> {
  template <class Self, class Visitor>
  static void Visit(Self& s, Visitor&& v) {
    v("axial_a_m", s.axial_a_m);
    v("axial_b_per_m", s.axial_b_per_m);
    v("axial_c_m", s.axial_c_m);
    v("quantisation_m", s.quantisation_m);
    v("dropout_random", s.dropout_random);
    v("discontinuity_jump_m", s.discontinuity_jump_m);
    v("dropout_at_edge", s.dropout_at_edge);
    v("rgb_read_sigma", s.rgb_read_sigma);
    v("rgb_shot_gain", s.rgb_shot_gain);
    v("random_seed", s.random_seed);
  }
};

// ---- ingest ----

// A real pair is static (exact ground truth) when the residual A->B motion is below both.
struct StaticTolerance {
  double rotation_deg = 0.02;    // deg
  double translation_m = 0.001;  // m
  void Check() const;
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("rotation_deg", s.rotation_deg);
    v("translation_m", s.translation_m);
  }
};

// How B is obtained: loaded (none), or synthesized from A with the Kinect noise model.
enum class SynthesizeB { kNone, kKinect };
template <>
struct EnumNames<SynthesizeB> {
  static constexpr const char* kNames[] = {"none", "kinect"};
};

// One scene to ingest: snapshot A, snapshot B (empty when B is synthesized), optional sidecar.
struct IngestSource {
  std::string scene, a, b, meta;
};
// The scene directories mdreg-capture wrote under `dir` (A.pcd, B.pcd, meta.json), by name;
// recordings (meta kind "record") and hidden directories are skipped.
std::vector<IngestSource> CaptureSources(const std::string& dir);

struct IngestOptions {
  std::string intrinsics;                         // "" (sidecar, else Kinect default) | "fit" | "fx,fy,cx,cy" (px)
  SynthesizeB synthesize_b = SynthesizeB::kNone;  // kinect: B = A with Kinect noise (sources give no b)
  bool require_static = false;                    // a pair that is not static is an error
  StaticTolerance static_tolerance;
  KinectNoiseOptions noise;  // synthesized B; seed in noise.random_seed
  // Not configuration: how this run writes.
  bool replace = false;                          // replace scenes of the same name
  double lock_timeout_s = kDefaultLockTimeoutS;  // wait for another writer of the catalogue (s)
  std::string command_line;                      // recorded in each scene's meta_json
  void Check() const;
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("intrinsics", s.intrinsics);
    v("synthesize_b", s.synthesize_b);
    v("require_static", s.require_static);
    v("static_tolerance", s.static_tolerance);
    v("noise", s.noise);
  }
};

struct IngestedScene {
  std::string name;
  int width = 0, height = 0;
  std::size_t valid_points = 0;  // of A
  std::string b_origin;          // captured | synthesized
  GroundTruth gt = GroundTruth::kExact;
  bool is_static = true;
  Intrinsics intrinsics;
  std::string intrinsics_source;  // meta | fit | flag | default
  // Captured B only: the measured residual A->B motion (ICP).
  bool measured = false;
  double residual_rotation_deg = 0, residual_about_axis_deg = 0, residual_translation_m = 0;
  double fitness = 0, rmse_m = 0;
  std::string static_by;    // measurement | construction (synthetic pair)
  std::string pair_sample;  // captured B: the id of its pair sample (scene/pair)
  std::vector<std::string> warnings;
  double seconds = 0;
};

struct IngestResult {
  std::vector<IngestedScene> scenes;  // ingested, in order
  bool completed = true;              // false: stopped by progress; then nothing was committed
  double seconds = 0;
};

// Adds the sources as scenes (all or nothing: one commit at the end). progress: per scene.
IngestResult Ingest(const std::string& catalogue, const std::vector<IngestSource>& sources,
                    const IngestOptions& options, const Progress& progress = {});

// ---- rotate ----

inline constexpr int kMaxThreads = 256;
// Sample names hold the rotation to 0.01 deg, so a sweep step must be at least that, and a sweep
// at most this many samples per scene (0.05 deg over 0..180; each sample is a full frame).
inline constexpr double kMinRotationResDeg = 0.01;
inline constexpr std::size_t kMaxSweepSamples = 3601;

struct RotateOptions {
  double max_rotation_deg = 60;   // sweep 0..max inclusive (deg; negative allowed)
  double rotation_res_deg = 5;    // sweep step (deg)
  std::vector<double> rotations;  // explicit rotations (deg), instead of the sweep
  // Not configuration: how this run writes.
  int threads = 2;       // 1..kMaxThreads; results do not depend on it
  bool replace = false;  // replace samples that exist (else: an error, nothing written)
  double lock_timeout_s = kDefaultLockTimeoutS;
  void Check() const;
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("max_rotation_deg", s.max_rotation_deg);
    v("rotation_res_deg", s.rotation_res_deg);
    v("rotations", s.rotations);
  }
};

struct RotateResult {
  std::vector<std::string> samples;  // ids written, scene/name
  std::size_t planned = 0;           // scenes x rotations
  bool completed = true;             // false: stopped by progress; the written ones were kept
  double seconds = 0;
};

// The rotations of a run: the explicit list, else the sweep; checked (range, unique names).
std::vector<double> PlannedRotations(const RotateOptions& options);
std::vector<double> RotationSweep(double max_deg, double res_deg);
// Adds B rotated about the optical axis by each rotation, with exact geometry, to each scene
// (`scenes` empty: all). progress: per sample.
RotateResult Rotate(const std::string& catalogue, const std::vector<std::string>& scenes, const RotateOptions& options,
                    const Progress& progress = {});

// ---- view ----

// View samples of each scene (schema: dataset/SCHEMA.md "View samples"; poses and rendering:
// mdreg/view.hpp).
struct ViewOptions {
  ViewPosesOptions poses;    // which poses (its keep_going is View's: progress)
  ViewSampleOptions sample;  // rendering and noise; sample.noise.random_seed: the noise's base seed
  // Not configuration: how this run writes.
  int threads = 2;       // 1..kMaxThreads; results do not depend on it
  bool replace = false;  // replace samples that exist (else: an error, nothing written)
  double lock_timeout_s = kDefaultLockTimeoutS;
  void Check() const;
};

struct ViewedScene {
  std::string name;
  std::string b_origin;      // captured (B rendered, its own noise) | synthesized (A rendered)
  bool noise_added = false;  // synthesized: Kinect noise synthesised in the view
  double pivot_z_m = 0;      // the poses turn about (0, 0, pivot_z_m): A's median depth (m)
  std::size_t samples = 0;   // written
};

struct ViewResult {
  std::vector<ViewedScene> scenes;   // begun, in order
  std::vector<std::string> samples;  // ids written, scene/name, in order
  std::vector<double> overlaps;      // of each sample written
  std::size_t planned = 0;           // scenes x poses; 0 when stopped while drawing the poses
  std::size_t poses = 0;             // per scene
  bool completed = true;             // false: stopped by progress; the written ones were kept
  double seconds = 0;
  double render_seconds = 0;  // summed over the samples: rendering and noise (s)
};

// Adds a view sample per pose to each scene (`scenes` empty: all), refusing before any work a
// missing scene or a sample that exists without replace. progress: per sample; it is also asked
// (done 0, total the poses) while many random poses are drawn, and returning false there stops
// with nothing written and planned 0.
ViewResult View(const std::string& catalogue, const std::vector<std::string>& scenes, const ViewOptions& options,
                const Progress& progress = {});

// The configuration of `view` as mdreg-dataset --config / --dump-config and mdreg.view(**config)
// give it: the pose lists as text (a,b,c and/or MIN:MAX:STEP), explicit poses, random poses, noise
// and renderer; Apply parses it into ViewOptions.
enum class ViewNoise { kKinect, kNone };
template <>
struct EnumNames<ViewNoise> {
  static constexpr const char* kNames[] = {"kinect", "none"};
};
template <>
struct FieldList<RenderViewOptions> {
  template <class Self, class Visitor>
  static void Visit(Self& s, Visitor&& v) {
    v("max_edge_jump", s.max_edge_jump);
    v("max_triangle_px", s.max_triangle_px);
    v("near_m", s.near_m);
  }
};
struct ViewConfig {
  std::string yaw, pitch, roll;                  // deg
  std::string tx, ty, tz;                        // m
  std::vector<std::string> poses;                // "yaw,pitch,roll,tx,ty,tz" (deg, deg, deg, m, m, m)
  int random = ViewPosesOptions{}.random_count;  // seeded random poses
  double max_angle_deg = ViewPosesOptions{}.max_angle_deg;
  double max_translation_m = ViewPosesOptions{}.max_translation_m;
  std::uint64_t random_seed = ViewPosesOptions{}.random_seed;
  ViewNoise noise = ViewSampleOptions{}.add_noise ? ViewNoise::kKinect : ViewNoise::kNone;
  std::uint64_t noise_seed = ViewSampleOptions{}.noise.random_seed;
  RenderViewOptions render;
  void Apply(ViewOptions* options) const;  // the poses and the sample options; throws naming the flag
  void Check() const;
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("yaw", s.yaw);
    v("pitch", s.pitch);
    v("roll", s.roll);
    v("tx", s.tx);
    v("ty", s.ty);
    v("tz", s.tz);
    v("poses", s.poses);
    v("random", s.random);
    v("max_angle_deg", s.max_angle_deg);
    v("max_translation_m", s.max_translation_m);
    v("random_seed", s.random_seed);
    v("noise", s.noise);
    v("noise_seed", s.noise_seed);
    v("render", s.render);
  }
};

// ---- pair samples ----

struct PairSamplesOptions {
  // Not configuration: how this run writes.
  bool replace = false;  // rewrite pair samples that exist (else they are kept, and counted)
  double lock_timeout_s = kDefaultLockTimeoutS;
};

struct PairSamplesResult {
  std::vector<std::string> written;   // sample ids
  std::vector<std::string> existing;  // kept as they were
  std::vector<std::string> skipped;   // scenes whose B was synthesized: "scene: why"
  double seconds = 0;
};

// Gives every scene with a captured B (`scenes` empty: all) its pair sample (kind pair: B as
// captured, T_sample_from_a = T_b_from_a), for catalogues made before ingest and import-tum wrote
// them. One catalogue edit; a named scene whose B was synthesized is an error.
PairSamplesResult PairSamples(const std::string& catalogue, const std::vector<std::string>& scenes,
                              const PairSamplesOptions& options);

// ---- verify ----

struct VerifyResult {
  std::size_t scenes = 0, samples = 0;  // checked
  std::vector<std::string> problems;    // "scene X: ..." / "sample X/Y: ..."
  bool completed = true;                // false: stopped by progress
  bool ok() const { return completed && problems.empty(); }
};

// Checks shapes, units, ground-truth consistency and metadata of every scene and sample.
// progress: per scene.
VerifyResult Verify(const std::string& catalogue, const Progress& progress = {});

// A 4x4 matrix as JSON rows (meta_json, export).
Json MatrixJson(const Eigen::Matrix4d& t);

}  // namespace mdreg
