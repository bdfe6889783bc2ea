#include "mdreg/commands.hpp"

#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <optional>
#include <sstream>

#include "in_order.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/icp.hpp"
#include "mdreg/metadata.hpp"
#include "mdreg/pcd_io.hpp"
#include "mdreg/version.hpp"
#include "mdreg/view.hpp"

namespace fs = std::filesystem;

namespace mdreg {

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// "fx,fy,cx,cy" as intrinsics; nullopt for "" and "fit".
std::optional<Intrinsics> ParseIntrinsicsChoice(const std::string& choice) {
  if (choice.empty() || choice == "fit") return std::nullopt;
  double v[4];
  char tail = 0;
  if (std::sscanf(choice.c_str(), "%lf,%lf,%lf,%lf%c", &v[0], &v[1], &v[2], &v[3], &tail) != 4)
    throw Error("--intrinsics (ingest.intrinsics) '" + choice + "' is not 'fit' or 'fx,fy,cx,cy'");
  Intrinsics k{v[0], v[1], v[2], v[3]};
  k.Check();
  return k;
}

// Where the scene intrinsics come from: the sidecar, else the option, else the Kinect default.
// "fit" takes them from the cloud itself (organized Kinect clouds are exact back-projections).
Intrinsics ChooseIntrinsics(const std::string& choice, const Json& meta, const Frame& a, Json* record,
                            IngestedScene* out) {
  Intrinsics fitted;
  double fit_rms = -1;
  const bool have_fit = FitIntrinsics(a, &fitted, &fit_rms);
  Intrinsics k;
  std::string source;
  if (auto from_meta = IntrinsicsFromMeta(meta)) {
    k = *from_meta;
    source = "meta";
  } else if (choice == "fit") {
    if (!have_fit) throw Error("--intrinsics fit: the cloud has too few valid points to fit intrinsics");
    k = fitted;
    source = "fit";
  } else if (!choice.empty()) {
    k = *ParseIntrinsicsChoice(choice);
    source = "flag";
  } else {
    source = "default";
  }
  (*record)["intrinsics"] = IntrinsicsToJson(k);
  (*record)["intrinsics_source"] = source;
  if (have_fit) {
    (*record)["intrinsics_fitted"] = IntrinsicsToJson(fitted);
    (*record)["intrinsics_fit_rms_px"] = fit_rms;
    const double off = std::max({std::abs(fitted.fx - k.fx), std::abs(fitted.fy - k.fy), std::abs(fitted.cx - k.cx),
                                 std::abs(fitted.cy - k.cy)});
    if (fit_rms < 0.05 && off > 0.1) {
      std::ostringstream w;
      w << "the cloud's own projection (" << fitted.ToString() << ", rms " << fit_rms
        << " px) disagrees with the chosen intrinsics (" << source << ": " << k.ToString()
        << "); --intrinsics fit uses the cloud's";
      out->warnings.push_back(w.str());
    }
  }
  out->intrinsics = k;
  out->intrinsics_source = source;
  return k;
}

Json Provenance(const std::string& path) {
  return Json{{"path", fs::absolute(path).lexically_normal().string()},
              {"sha256", Sha256File(path)},
              {"bytes", fs::file_size(path)}};
}

IngestedScene IngestOne(CatalogueEditor& editor, const std::string& catalogue, const IngestOptions& options,
                        const IngestSource& src) {
  IngestedScene out;
  out.name = src.scene;
  if (editor.HasScene(src.scene) && !options.replace)
    throw Error("scene '" + src.scene + "' already exists in " + catalogue + " (use --replace)");
  const auto t0 = Clock::now();
  Json meta = src.meta.empty() ? Json::object() : LoadMeta(src.meta);
  Json record;
  Frame a = LoadPcd(src.a);
  const Intrinsics k = ChooseIntrinsics(options.intrinsics, meta, a, &record, &out);
  a.intrinsics = k;
  SceneRecord scene;
  scene.name = src.scene;
  record["tool"] = {{"name", "mdreg-dataset"}, {"version", kVersion}, {"command", options.command_line}};
  record["config"] = FieldsToJson(options);
  record["source_a"] = Provenance(src.a);
  if (!src.meta.empty()) record["source_meta"] = Provenance(src.meta);
  record["capture"] = meta;
  if (options.synthesize_b == SynthesizeB::kKinect) {
    NoiseReport report;
    scene.b = SynthesizeKinectB(a, options.noise, &report);
    scene.b_origin = "synthesized";
    scene.gt = GroundTruth::kExact;
    scene.is_static = true;
    record["noise_model"] = options.noise.ToJson();
    record["noise_report"] = report.ToJson();
  } else {
    Frame b = LoadPcd(src.b);
    if (b.width != a.width || b.height != a.height)
      throw Error(src.b + ": size " + std::to_string(b.width) + "x" + std::to_string(b.height) + " differs from A (" +
                  src.a + ": " + std::to_string(a.width) + "x" + std::to_string(a.height) + ")");
    b.intrinsics = k;
    record["source_b"] = Provenance(src.b);
    // A real pair is only clean ground truth if nothing moved between the snapshots: measure it.
    const IcpOptions icp = IcpOptionsForDepth(a);
    const IcpResult res = PointToPlaneIcp(a, b, icp);
    if (!res.converged)
      throw Error("scene " + src.scene + ": cannot measure the residual A->B motion (" + res.reason + "); are " +
                  src.a + " and " + src.b + " the same scene?");
    const Eigen::Matrix4d& t = res.T_target_from_source;
    const double rot = RotationMagnitudeDeg(t), trans = t.topRightCorner<3, 1>().norm();
    const StaticTolerance& tol = options.static_tolerance;
    // A synthetic pair is static by construction: two noisy renders of one scene. At 4-5 m the
    // noise alone biases ICP by ~0.05 deg, which would wrongly turn its exact ground truth into an
    // estimated one; the measurement is still recorded.
    const bool static_by_construction = meta.contains("synth") && meta.value("static", false);
    scene.is_static = static_by_construction || (rot <= tol.rotation_deg && trans <= tol.translation_m);
    scene.T_b_from_a = scene.is_static ? Eigen::Matrix4d::Identity() : t;
    scene.gt = scene.is_static ? GroundTruth::kExact : GroundTruth::kEstimated;
    scene.b = std::move(b);
    scene.b_origin = "captured";
    out.measured = true;
    out.residual_rotation_deg = rot;
    out.residual_about_axis_deg = AngleFromRigidDeg(t);
    out.residual_translation_m = trans;
    out.fitness = res.fitness;
    out.rmse_m = res.rmse_m;
    out.static_by = static_by_construction ? "construction (synthetic pair)" : "measurement";
    record["residual"] = {{"T_b_from_a", MatrixJson(t)},
                          {"rotation_deg", rot},
                          {"rotation_about_optical_axis_deg", out.residual_about_axis_deg},
                          {"translation_m", trans},
                          {"fitness", res.fitness},
                          {"rmse_m", res.rmse_m},
                          {"iterations", res.iterations},
                          {"seconds", res.seconds},
                          {"max_correspondence_m", icp.max_correspondence_m},
                          {"tolerance", {{"rotation_deg", tol.rotation_deg}, {"translation_m", tol.translation_m}}},
                          {"static", scene.is_static},
                          {"static_by", out.static_by}};
    if (!scene.is_static) {
      if (options.require_static)
        throw Error("scene " + src.scene + ": A and B are not a static pair (" + std::to_string(rot) + " deg, " +
                    std::to_string(trans * 1000) + " mm > tolerance " + std::to_string(tol.rotation_deg) + " deg, " +
                    std::to_string(tol.translation_m * 1000) + " mm)");
      out.warnings.push_back("scene " + src.scene +
                             " is not static; its samples get estimated ground truth (gt: estimated)");
    }
  }
  out.width = a.width;
  out.height = a.height;
  out.valid_points = a.CountValid();
  out.b_origin = scene.b_origin;
  out.gt = scene.gt;
  out.is_static = scene.is_static;
  scene.a = std::move(a);
  scene.meta = record;
  if (editor.HasScene(src.scene)) editor.RemoveScene(src.scene);
  editor.AddScene(scene);
  // A captured B is a real observation: scored as it is, in SE(3), by its own sample.
  if (scene.b_origin == "captured" && editor.AddPairSample(src.scene))
    out.pair_sample = src.scene + "/" + kPairSampleName;
  out.seconds = Since(t0);
  return out;
}

// Each rotation names one sample: two that round to the same name, or a repeated value, would
// silently replace each other.
void CheckRotationNames(const std::vector<double>& rotations) {
  std::map<std::string, double> seen;
  for (double r : rotations) {
    if (!std::isfinite(r) || std::abs(r) > 180)
      throw Error("--rotations (rotate.rotations): " + std::to_string(r) + " is outside [-180, 180]");
    const std::string name = SampleName(r);
    const auto [it, fresh] = seen.emplace(name, r);
    if (!fresh) {
      std::ostringstream msg;
      msg.precision(17);
      msg << "--rotations: " << it->second << " and " << r << " both give sample " << name
          << (it->second == r ? " (given twice)" : " (names hold 0.01 deg)");
      throw Error(msg.str());
    }
  }
}

void CheckThreads(int threads) {
  if (threads < 1 || threads > kMaxThreads)
    throw Error("--threads must be within 1.." + std::to_string(kMaxThreads) + ", got " + std::to_string(threads));
}

void CheckLockTimeout(double s) {
  if (!(s >= 0 && s <= 1e6)) throw Error("--lock-timeout must be within [0, 1e6] s, got " + std::to_string(s));
}

}  // namespace

Json MatrixJson(const Eigen::Matrix4d& t) {
  Json rows = Json::array();
  for (int r = 0; r < 4; ++r) rows.push_back({t(r, 0), t(r, 1), t(r, 2), t(r, 3)});
  return rows;
}

void StaticTolerance::Check() const {
  if (!(std::isfinite(rotation_deg) && rotation_deg >= 0))
    throw Error("--static-tolerance-deg (ingest.static_tolerance.rotation_deg) must be >= 0");
  if (!(std::isfinite(translation_m) && translation_m >= 0))
    throw Error("--static-tolerance-m (ingest.static_tolerance.translation_m) must be >= 0");
}

void IngestOptions::Check() const {
  ParseIntrinsicsChoice(intrinsics);
  static_tolerance.Check();
  noise.Check();
  CheckLockTimeout(lock_timeout_s);
}

std::vector<IngestSource> CaptureSources(const std::string& capture_dir) {
  std::vector<IngestSource> sources;
  if (!fs::is_directory(capture_dir)) throw Error(capture_dir + ": capture directory does not exist");
  for (const auto& entry : fs::directory_iterator(capture_dir)) {
    if (!entry.is_directory()) continue;
    const std::string name = entry.path().filename().string();
    if (name.empty() || name[0] == '.') continue;  // capture's temporary scene directories
    const fs::path dir = entry.path();
    // mdreg-capture's daemon writes recordings (frame streams) beside pairs: not scenes.
    if (!fs::exists(dir / "A.pcd") && fs::exists(dir / "meta.json") &&
        LoadMeta((dir / "meta.json").string()).value("kind", "") == "record")
      continue;
    for (const char* f : {"A.pcd", "B.pcd", "meta.json"})
      if (!fs::exists(dir / f))
        throw Error((dir / f).string() + ": missing (a capture scene needs A.pcd, B.pcd, meta.json)");
    sources.push_back({name, (dir / "A.pcd").string(), (dir / "B.pcd").string(), (dir / "meta.json").string()});
  }
  std::sort(sources.begin(), sources.end(),
            [](const IngestSource& x, const IngestSource& y) { return x.scene < y.scene; });
  if (sources.empty()) throw Error(capture_dir + ": no scene directories found");
  return sources;
}

IngestResult Ingest(const std::string& catalogue, const std::vector<IngestSource>& sources,
                    const IngestOptions& options, const Progress& progress) {
  options.Check();
  if (sources.empty()) throw Error("ingest: no scene to ingest");
  const bool synth = options.synthesize_b == SynthesizeB::kKinect;
  for (const IngestSource& s : sources) {
    CheckPlainName(s.scene, "scene name");
    if (s.a.empty()) throw Error("ingest: scene " + s.scene + " has no snapshot A");
    if (s.b.empty() != synth)
      throw Error("ingest: scene " + s.scene + ": give exactly one of B and synthesize_b = kinect");
  }
  IngestResult result;
  const auto t0 = Clock::now();
  CatalogueEditor editor(catalogue, options.lock_timeout_s);
  for (const IngestSource& s : sources) {
    result.scenes.push_back(IngestOne(editor, catalogue, options, s));
    if (progress && !progress(result.scenes.size(), sources.size())) {
      result.completed = false;  // all or nothing: the editor's destructor discards the changes
      result.seconds = Since(t0);
      return result;
    }
  }
  editor.Commit();
  result.seconds = Since(t0);
  return result;
}

void RotateOptions::Check() const {
  CheckThreads(threads);
  CheckLockTimeout(lock_timeout_s);
  PlannedRotations(*this);
}

std::vector<double> RotationSweep(double max_deg, double res_deg) {
  if (!(res_deg >= kMinRotationResDeg) || !std::isfinite(res_deg))
    throw Error("--rotation-res must be >= " + std::to_string(kMinRotationResDeg) +
                " deg (rotate.rotation_res_deg; sample names hold the rotation to 0.01 deg), got " +
                std::to_string(res_deg));
  if (!std::isfinite(max_deg) || std::abs(max_deg) > 180)
    throw Error("--max-rotation must be within [-180, 180] (rotate.max_rotation_deg)");
  std::vector<double> out;
  const double sign = max_deg < 0 ? -1 : 1;
  const double steps = std::floor(std::abs(max_deg) / res_deg + 1e-9);
  if (steps + 1 > kMaxSweepSamples)
    throw Error("--max-rotation " + std::to_string(max_deg) + " by --rotation-res " + std::to_string(res_deg) +
                " would write " + std::to_string(steps + 1) + " samples per scene (at most " +
                std::to_string(kMaxSweepSamples) + ")");
  const int n = static_cast<int>(steps);
  for (int i = 0; i <= n; ++i) out.push_back(i == 0 ? 0.0 : sign * i * res_deg);
  return out;
}

std::vector<double> PlannedRotations(const RotateOptions& options) {
  const std::vector<double> rotations =
      options.rotations.empty() ? RotationSweep(options.max_rotation_deg, options.rotation_res_deg) : options.rotations;
  CheckRotationNames(rotations);
  return rotations;
}

RotateResult Rotate(const std::string& catalogue, const std::vector<std::string>& scene_names,
                    const RotateOptions& options, const Progress& progress) {
  CheckThreads(options.threads);
  CheckLockTimeout(options.lock_timeout_s);
  const std::vector<double> rotations = PlannedRotations(options);
  CatalogueEditor editor(catalogue, options.lock_timeout_s);
  const std::vector<std::string> scenes = scene_names.empty() ? editor.Scenes() : scene_names;
  if (scenes.empty()) throw Error(catalogue + ": no scenes to rotate (ingest first)");
  // Refuse before any work: a repeated scene; an existing sample is replaced only when asked.
  RefuseRepeatedScenes(scenes);
  for (const std::string& name : scenes) {
    if (!editor.HasScene(name)) throw Error("no scene '" + name + "' in " + catalogue);
    if (options.replace) continue;
    for (double r : rotations)
      if (editor.HasSample(name, SampleName(r)))
        throw Error("sample '" + name + "/" + SampleName(r) + "' already exists in " + catalogue +
                    " (use --replace to replace it); nothing was changed");
  }
  RotateResult result;
  result.planned = scenes.size() * rotations.size();
  const auto t0 = Clock::now();
  tbb::task_arena arena(options.threads);
  for (const std::string& name : scenes) {
    const SceneRecord scene = editor.LoadScene(name);
    const Intrinsics& k = scene.a.intrinsics;
    // Progress is called from this thread only.
    result.completed = ParallelInOrder(
        arena, rotations.size(), static_cast<std::size_t>(options.threads) * 2,
        [&](std::size_t i) {
          const double r = rotations[i];
          SampleRecord s;
          s.scene = name;
          s.name = SampleName(r);
          s.rotation_deg = r;
          s.kind = RotationKindFor(scene.is_static);
          s.gt = scene.gt;
          s.T_sample_from_a = RotationAboutOpticalAxis(r) * scene.T_b_from_a;
          s.H_sample_from_a = HomographyFromRigid(k, s.T_sample_from_a);
          s.reference_angle_deg = AngleFromRigidDeg(s.T_sample_from_a);
          s.frame = RotateFrame(scene.b, r, &s.image_mask);
          return s;
        },
        [&](SampleRecord&& s) {
          editor.AddSample(s, options.replace);
          result.samples.push_back(s.Id());
          return !progress || progress(result.samples.size(), result.planned);
        });
    if (!result.completed) break;
  }
  editor.Commit();  // also when stopped: the completed samples are kept
  result.seconds = Since(t0);
  return result;
}

PairSamplesResult PairSamples(const std::string& catalogue, const std::vector<std::string>& scene_names,
                              const PairSamplesOptions& options) {
  CheckLockTimeout(options.lock_timeout_s);
  const auto t0 = Clock::now();
  PairSamplesResult result;
  CatalogueEditor editor(catalogue, options.lock_timeout_s);
  const bool all = scene_names.empty();
  for (const std::string& name : all ? editor.Scenes() : scene_names) {
    if (!editor.HasScene(name)) throw Error("no scene '" + name + "' in " + catalogue);
    const SceneRecord scene = editor.LoadScene(name, /*with_frames=*/false);
    if (scene.b_origin != "captured") {
      if (!all)
        throw Error("scene " + name + " in " + catalogue +
                    ": B was synthesized from A, so it has no pair sample; nothing was changed");
      result.skipped.push_back(name + ": B synthesized from A");
      continue;
    }
    const std::string id = name + "/" + kPairSampleName;
    (editor.AddPairSample(name, options.replace) ? result.written : result.existing).push_back(id);
  }
  editor.Commit();
  result.seconds = Since(t0);
  return result;
}

namespace {

using Problem = std::function<void(const std::string&, const std::string&)>;

// The organized grid: each valid point projects near its own pixel, within max_px (rotation:
// nearest-neighbour resampling, 1.5 px, 1% may miss; view: the nearest vertex of a drawn triangle,
// max_triangle_px / sqrt(3), none may miss).
void CheckGrid(const SampleRecord& s, const Intrinsics& k, const Problem& problem, double max_px = 1.5,
               bool strict = false) {
  std::size_t valid = 0, off = 0;
  for (int v = 0; v < s.frame.height; v += 3)
    for (int u = 0; u < s.frame.width; u += 3) {
      if (!s.frame.IsValid(s.frame.Index(u, v))) continue;
      const float* p = s.frame.Point(u, v);
      const double pu = k.fx * p[0] / p[2] + k.cx, pv = k.fy * p[1] / p[2] + k.cy;
      ++valid;
      if (!(std::hypot(pu - u, pv - v) <= max_px)) ++off;
    }
  if (valid == 0)
    problem("sample " + s.Id(), "no valid point");
  else if (off > (strict ? 0 : valid / 100 + 1))
    problem("sample " + s.Id(), std::to_string(off) + " of " + std::to_string(valid) +
                                    " checked points do not project onto their pixel (wrong intrinsics or grid)");
}

// Schema 2 view samples: pose, name, T, H, overlap, angles and mask agree.
void VerifyViewSample(const SceneRecord& scene, const SampleRecord& s, const Problem& problem) {
  const std::string where = "sample " + s.Id();
  try {
    CheckViewPose(s.pose, where);
  } catch (const Error& e) {
    problem(where, e.what());
    return;
  }
  if (ViewSampleName(s.pose) != s.name) problem(where, "name does not match its pose attributes");
  if (!(std::isfinite(s.pivot_z_m) && s.pivot_z_m > 0)) problem(where, "pivot_z_m is not a positive depth");
  const Eigen::Matrix4d expected = ViewTransform(s.pose, s.pivot_z_m) * scene.T_b_from_a;
  if (!((expected - s.T_sample_from_a).cwiseAbs().maxCoeff() <= 1e-9))
    problem(where, "T_sample_from_a is not ViewTransform(pose, pivot_z_m) * T_b_from_a");
  if (!s.H_sample_from_a.array().isNaN().all()) problem(where, "H_sample_from_a of a view sample must be all NaN");
  if (!std::isnan(s.rotation_deg) || !std::isnan(s.reference_angle_deg))
    problem(where, "rotation_deg and reference_angle_deg of a view sample must be NaN");
  if (!(s.overlap >= 0 && s.overlap <= 1)) problem(where, "overlap " + std::to_string(s.overlap) + " is not in [0, 1]");
  std::size_t unmasked = 0;
  for (std::size_t i = 0; i < s.frame.Pixels(); ++i)
    if (s.frame.IsValid(i) && !s.image_mask[i]) ++unmasked;
  if (unmasked) problem(where, std::to_string(unmasked) + " valid pixel(s) outside image_mask");
  const Json& render = s.view_meta.contains("render") ? s.view_meta["render"] : Json();
  if (!render.is_object() || !render.contains("max_triangle_px") || !render["max_triangle_px"].is_number() ||
      !(render["max_triangle_px"].get<double>() >= 1.5)) {
    problem(where, "view_json has no render.max_triangle_px >= 1.5");
    return;
  }
  CheckGrid(s, scene.a.intrinsics, problem, render["max_triangle_px"].get<double>() / std::sqrt(3.0) + 1e-3, true);
}

// Pair samples: B as captured, its motion the scene's own.
void VerifyPairSample(const SceneRecord& scene, const SampleRecord& s, const Problem& problem) {
  const std::string where = "sample " + s.Id();
  if (s.name != kPairSampleName) problem(where, std::string("a pair sample must be named ") + kPairSampleName);
  if (scene.b_origin != "captured") problem(where, "pair sample on a scene whose B was synthesized");
  if (!(s.T_sample_from_a == scene.T_b_from_a)) problem(where, "T_sample_from_a is not the scene's T_b_from_a");
  if (!s.H_sample_from_a.array().isNaN().all()) problem(where, "H_sample_from_a of a pair sample must be all NaN");
  if (!std::isnan(s.rotation_deg) || !std::isnan(s.reference_angle_deg))
    problem(where, "rotation_deg and reference_angle_deg of a pair sample must be NaN");
  if (s.frame.Pixels() == scene.b.Pixels() &&
      (s.frame.rgb != scene.b.rgb ||
       std::memcmp(s.frame.xyz.data(), scene.b.xyz.data(), s.frame.xyz.size() * sizeof(float)) != 0))
    problem(where, "rgb or xyz differs from the scene's B (a pair sample is B as captured)");
}

}  // namespace

VerifyResult Verify(const std::string& path, const Progress& progress) {
  Catalogue cat = Catalogue::Open(path);
  VerifyResult result;
  auto problem = [&](const std::string& where, const std::string& what) {
    result.problems.push_back(where + ": " + what);
  };
  const std::vector<std::string> names = cat.Scenes();
  for (const std::string& name : names) {
    ++result.scenes;
    SceneRecord scene;
    try {
      scene = cat.LoadScene(name);
    } catch (const std::exception& e) {
      problem("scene " + name, e.what());
      continue;
    }
    const Intrinsics& k = scene.a.intrinsics;
    if (scene.a.width != scene.b.width || scene.a.height != scene.b.height)
      problem("scene " + name, "A and B sizes differ");
    if (scene.a.CountValid() == 0) problem("scene " + name, "A has no valid point");
    if (scene.b.CountValid() == 0) problem("scene " + name, "B has no valid point");
    const Eigen::Matrix3d rb = scene.T_b_from_a.topLeftCorner<3, 3>();
    if (!scene.T_b_from_a.allFinite())  // ground truth with inf or NaN: every sample of it would be too
      problem("scene " + name, "T_b_from_a has non-finite values (inf or NaN)");
    else if ((rb.transpose() * rb - Eigen::Matrix3d::Identity()).norm() > 1e-6)
      problem("scene " + name, "T_b_from_a is not a rigid motion");
    if (scene.gt == GroundTruth::kExact && !scene.T_b_from_a.isIdentity(1e-12))
      problem("scene " + name, "gt exact but the residual T_b_from_a is not identity");
    if (scene.b_origin != "captured" && scene.b_origin != "synthesized")
      problem("scene " + name, "b_origin '" + scene.b_origin + "' unknown");
    if (scene.meta.is_null() || !scene.meta.is_object()) problem("scene " + name, "metadata is not a JSON object");
    try {
      const std::string mismatch = cat.SummaryMismatch(name);
      if (!mismatch.empty()) problem("scene " + name, mismatch);
    } catch (const std::exception& e) {
      problem("scene " + name, e.what());
    }
    for (const SampleInfo& info : cat.Samples(name)) {
      const std::string where = "sample " + info.Id();
      ++result.samples;
      SampleRecord s;
      try {
        s = cat.LoadSample(info.scene, info.name);
      } catch (const std::exception& e) {
        problem(where, e.what());
        continue;
      }
      if (s.frame.width != scene.a.width || s.frame.height != scene.a.height)
        problem(where, "size differs from its scene");
      if (info.gt != scene.gt) problem(where, "gt flag differs from its scene");
      const Eigen::Matrix3d rs = s.T_sample_from_a.topLeftCorner<3, 3>();
      if (!s.T_sample_from_a.allFinite() || (rs.transpose() * rs - Eigen::Matrix3d::Identity()).norm() > 1e-9 ||
          rs.determinant() < 0 || (s.T_sample_from_a.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() != 0)
        problem(where, "T_sample_from_a is not a rigid motion (orthonormal R, det +1, last row 0 0 0 1)");
      if (s.kind == SampleKind::kView) {
        VerifyViewSample(scene, s, problem);
        continue;
      }
      if (s.kind == SampleKind::kPair) {
        VerifyPairSample(scene, s, problem);
        continue;
      }
      if (s.kind == SampleKind::kPairRotation && scene.is_static)
        problem(where, "kind pair_rotation on a static scene (its rotation samples are kind rotation)");
      const Eigen::Matrix4d expected = RotationAboutOpticalAxis(s.rotation_deg) * scene.T_b_from_a;
      if ((expected - s.T_sample_from_a).cwiseAbs().maxCoeff() > 1e-9)
        problem(where, "T_sample_from_a is not Rz(rotation_deg) * T_b_from_a");
      const Eigen::Matrix3d h = HomographyFromRigid(k, s.T_sample_from_a);
      // Written so that NaN fails (a comparison with NaN is false; maxCoeff may skip a NaN).
      if (!s.H_sample_from_a.allFinite() ||
          !((h / h(2, 2) - s.H_sample_from_a / s.H_sample_from_a(2, 2)).cwiseAbs().maxCoeff() <= 1e-6))
        problem(where, "H_sample_from_a is not K R K^-1 of T_sample_from_a");
      if (!(std::abs(WrapDeg(AngleFromRigidDeg(s.T_sample_from_a) - s.reference_angle_deg)) <= 1e-6))
        problem(where, "reference_angle_deg disagrees with T_sample_from_a");
      // A pure rotation about the optical axis reads back exactly from H; an estimated residual
      // with tilt mixes the principal point into H's angle, so only exact samples are held to it.
      if (s.gt == GroundTruth::kExact && std::abs(k.fx - k.fy) < 1e-9 &&
          std::abs(WrapDeg(AngleFromHomographyDeg(s.H_sample_from_a) - s.reference_angle_deg)) > 1e-6)
        problem(where, "the angle of H_sample_from_a disagrees with reference_angle_deg");
      if (SampleName(s.rotation_deg) != s.name) problem(where, "name does not match rotation_deg");
      CheckGrid(s, k, problem);
    }
    if (progress && !progress(result.scenes, names.size())) {
      result.completed = false;
      break;
    }
  }
  return result;
}

}  // namespace mdreg
