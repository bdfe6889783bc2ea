#include "dataset_commands.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <chrono>
#include <cmath>
#include <functional>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <sstream>

#include "mdreg/catalogue.hpp"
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

std::atomic<bool> g_interrupted{false};

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// A progress line on stderr: "[done/total] rate unit/s, ETA".
Progress ProgressLine(bool quiet, const char* unit) {
  const auto t0 = Clock::now();
  return [quiet, unit, t0](std::size_t done, std::size_t total) {
    if (!quiet) {
      const double rate = done / std::max(1e-9, Since(t0));
      std::fprintf(stderr, "\r[%3zu/%zu] %.1f %s/s, ETA %.0f s   ", done, total, rate, unit, (total - done) / rate);
      if (done == total) std::fprintf(stderr, "\n");
      std::fflush(stderr);
    }
    return !g_interrupted;
  };
}

}  // namespace

int RunIngest(const IngestArgs& args) {
  if (args.catalogue.empty()) throw Error("ingest: --catalogue is required");
  std::vector<IngestSource> sources;
  const bool synth = args.options.synthesize_b == SynthesizeB::kKinect;
  if (!args.capture_dir.empty()) {
    sources = CaptureSources(args.capture_dir);
    if (synth)
      for (IngestSource& s : sources) s.b.clear();
  } else {
    if (args.scene.empty()) throw Error("ingest: --scene is required with --a");
    if (args.a.empty()) throw Error("ingest: --a is required (or --capture-dir)");
    if (args.b.empty() != synth) throw Error("ingest: give exactly one of --b B.pcd and --synthesize-b kinect");
    sources.push_back({args.scene, args.a, args.b, args.meta});
  }
  const IngestResult r = Ingest(args.catalogue, sources, args.options, ProgressLine(true, "scenes"));
  for (const IngestedScene& s : r.scenes) {
    if (s.measured)
      std::cerr << "scene " << s.name << ": residual A->B motion " << s.residual_rotation_deg << " deg ("
                << s.residual_about_axis_deg << " about the optical axis), " << s.residual_translation_m * 1000
                << " mm, fitness " << s.fitness << ", rmse " << s.rmse_m * 1000 << " mm\n";
    for (const std::string& w : s.warnings) std::cerr << "warning: " << w << "\n";
    std::cerr << "ingested scene " << s.name << " (" << s.width << "x" << s.height << ", " << s.valid_points
              << " valid points, B " << s.b_origin << ", gt " << ToString(s.gt) << ") in " << s.seconds << " s\n";
    if (!s.pair_sample.empty()) std::cerr << "  pair sample " << s.pair_sample << " (B as captured, scored in SE(3))\n";
  }
  if (!r.completed) throw Error("interrupted: nothing was added to " + args.catalogue);
  std::cerr << "catalogue " << args.catalogue << ": " << r.scenes.size() << " scene(s) added\n";
  return 0;
}

int RunRotate(const RotateArgs& args) {
  if (args.catalogue.empty()) throw Error("rotate: --catalogue is required");
  const std::vector<std::string> scenes =
      args.scene.empty() ? std::vector<std::string>{} : std::vector<std::string>{args.scene};
  const RotateResult r = Rotate(args.catalogue, scenes, args.options, ProgressLine(args.quiet, "samples"));
  if (!args.quiet && !r.completed) std::fprintf(stderr, "\n");
  std::cerr << "catalogue " << args.catalogue << ": " << r.samples.size() << " sample(s) written in " << r.seconds
            << " s\n";
  if (!r.completed) {
    std::cerr << "interrupted: the " << r.samples.size() << " completed sample(s) were kept, the rest not written\n";
    return 130;
  }
  return 0;
}

int RunPairSamples(const std::string& catalogue, const std::string& scene, const PairSamplesOptions& options) {
  if (catalogue.empty()) throw Error("pair-samples: --catalogue is required");
  const PairSamplesResult r =
      PairSamples(catalogue, scene.empty() ? std::vector<std::string>{} : std::vector<std::string>{scene}, options);
  for (const std::string& s : r.skipped) std::cerr << "skipped scene " << s << "\n";
  std::cerr << "catalogue " << catalogue << ": " << r.written.size() << " pair sample(s) written, " << r.existing.size()
            << " already there (--replace rewrites them), " << r.skipped.size() << " scene(s) without a captured B, in "
            << r.seconds << " s\n";
  return 0;
}

void ViewConfig::Apply(ViewArgs* args) const {
  const std::pair<const std::string*, std::vector<double>*> lists[] = {
      {&yaw, &args->poses.yaw_deg}, {&pitch, &args->poses.pitch_deg}, {&roll, &args->poses.roll_deg},
      {&tx, &args->poses.tx_m},     {&ty, &args->poses.ty_m},         {&tz, &args->poses.tz_m}};
  const char* flags[] = {"--yaw (view.yaw)", "--pitch (view.pitch)", "--roll (view.roll)",
                         "--tx (view.tx)",   "--ty (view.ty)",       "--tz (view.tz)"};
  for (int i = 0; i < 6; ++i)
    if (!lists[i].first->empty()) *lists[i].second = ParseValueList(*lists[i].first, flags[i]);
  args->poses.poses.clear();
  for (const std::string& p : poses) args->poses.poses.push_back(ParseViewPose(p));
  args->poses.random_count = random;
  args->poses.max_angle_deg = max_angle_deg;
  args->poses.max_translation_m = max_translation_m;
  args->poses.random_seed = random_seed;
  args->sample.add_noise = noise == ViewNoise::kKinect;
  args->sample.noise.random_seed = noise_seed;
  args->sample.render = render;
}

void ViewConfig::Check() const {
  ViewArgs args;
  Apply(&args);
  args.poses.Check();
  args.sample.Check();
}

int RunView(const ViewArgs& args) {
  if (args.threads < 1) throw Error("--threads must be >= 1");
  args.sample.Check();
  ViewPosesOptions plan = args.poses;
  plan.interrupted = &g_interrupted;  // drawing many random poses can take a while
  const std::vector<PlannedPose> poses = PlanViewPoses(plan);
  CatalogueEditor editor(args.catalogue);
  const std::vector<std::string> scenes = args.scene.empty() ? editor.Scenes() : std::vector<std::string>{args.scene};
  if (scenes.empty()) throw Error(args.catalogue + ": no scenes to view (ingest first)");
  // Refuse before rendering anything: a missing scene, or a sample that exists without --replace.
  for (const std::string& name : scenes) {
    if (!editor.HasScene(name)) throw Error("no scene '" + name + "' in " + args.catalogue);
    if (args.replace) continue;
    for (const PlannedPose& p : poses)
      if (editor.HasSample(name, ViewSampleName(p.pose)))
        throw Error(args.catalogue + ": sample " + name + "/" + ViewSampleName(p.pose) +
                    " already exists (use --replace to overwrite it)");
  }
  const std::size_t total = scenes.size() * poses.size();
  std::size_t done = 0;
  double overlap_sum = 0, render_seconds = 0;
  const auto t0 = Clock::now();
  tbb::task_arena arena(args.threads);
  bool stopped = false;
  for (const std::string& name : scenes) {
    const SceneRecord scene = editor.LoadScene(name);
    if (scene.a.CountValid() == 0) throw Error("scene " + name + ": A has no valid point to view");
    const double pivot = MedianDepth(scene.a);
    std::cerr << "scene " << name << ": " << poses.size() << " view(s) about the pivot at z = " << pivot << " m, "
              << (scene.b_origin == "synthesized"
                      ? (args.sample.add_noise ? "A rendered, Kinect noise synthesised" : "A rendered without noise")
                      : "captured B rendered (its own sensor noise)")
              << "\n";
    // Render a batch in parallel (each sample is deterministic), write it serially.
    const std::size_t batch = static_cast<std::size_t>(args.threads) * 2;
    for (std::size_t first = 0; first < poses.size() && !stopped; first += batch) {
      const std::size_t count = std::min(batch, poses.size() - first);
      std::vector<SampleRecord> samples(count);
      std::vector<double> seconds(count);
      arena.execute([&] {
        tbb::parallel_for(std::size_t(0), count, [&](std::size_t j) {
          const auto ts = Clock::now();
          samples[j] = MakeViewSample(scene, poses[first + j], pivot, args.sample);
          seconds[j] = Since(ts);
        });
      });
      for (std::size_t j = 0; j < count; ++j) {
        editor.AddSample(samples[j], args.replace);
        ++done;
        overlap_sum += samples[j].overlap;
        render_seconds += seconds[j];
        if (!args.quiet) {
          const double rate = done / std::max(1e-9, Since(t0));
          std::fprintf(stderr, "\r[%3zu/%zu] %s/%s  overlap %.3f  %.1f samples/s, ETA %.0f s   ", done, total,
                       name.c_str(), samples[j].name.c_str(), samples[j].overlap, rate, (total - done) / rate);
          std::fflush(stderr);
        }
      }
      if (g_interrupted) stopped = true;
    }
    if (stopped) break;
  }
  if (!args.quiet) std::fprintf(stderr, "\n");
  editor.Commit();
  std::cerr << "catalogue " << args.catalogue << ": " << done << " view sample(s) written in " << Since(t0) << " s";
  if (done)
    std::cerr << " (" << render_seconds / done << " s per sample to render and add noise, mean overlap "
              << overlap_sum / done << ")";
  std::cerr << "\n";
  if (stopped) {
    std::cerr << "interrupted: the " << done << " completed sample(s) were kept, the rest not written\n";
    return 130;
  }
  return 0;
}

int RunSynth(const SynthArgs& args) {
  args.synth.Check();
  if (args.out.empty()) throw Error("synth: --out is required");
  fs::create_directories(args.out);
  const auto t0 = Clock::now();
  SynthPair pair = SynthesizeScene(args.synth, args.noise);
  SavePcd(pair.a, (fs::path(args.out) / "A.pcd").string());
  SavePcd(pair.b, (fs::path(args.out) / "B.pcd").string());
  SaveMeta(pair.meta, (fs::path(args.out) / "meta.json").string());  // last: its presence marks completion
  std::cerr << "synthetic pair written to " << args.out << " (A.pcd, B.pcd, meta.json; " << pair.a.CountValid()
            << " valid points, depth " << args.synth.min_depth_m << ".." << args.synth.max_depth_m << " m) in "
            << Since(t0) << " s\n";
  return 0;
}

int RunInfo(const std::string& path, bool json) {
  Catalogue cat = Catalogue::Open(path);
  Json out;
  out["path"] = path;
  out["bytes"] = fs::file_size(path);
  out["attributes"] = cat.attributes();
  out["scenes"] = Json::array();
  const auto samples = cat.Samples();
  for (const std::string& name : cat.Scenes()) {
    SceneRecord s = cat.LoadScene(name, false);
    Json scene{{"name", name},           {"width", s.a.width},
               {"height", s.a.height},   {"intrinsics", IntrinsicsToJson(s.a.intrinsics)},
               {"b_origin", s.b_origin}, {"gt", ToString(s.gt)},
               {"static", s.is_static},  {"meta", s.meta}};
    Json list = Json::array();
    for (const auto& info : samples)
      if (info.scene == name) {
        Json item{{"name", info.name}, {"kind", ToString(info.kind)}, {"gt", ToString(info.gt)}};
        if (info.kind == SampleKind::kRotation || info.kind == SampleKind::kPairRotation)
          item["rotation_deg"] = info.rotation_deg;
        else if (info.kind == SampleKind::kView)
          item["overlap"] = info.overlap;
        list.push_back(item);
      }
    scene["samples"] = list;
    out["scenes"].push_back(scene);
  }
  if (json) {  // JSON escapes control characters itself; bytes that are not UTF-8 become U+FFFD
    std::cout << out.dump(2, ' ', false, Json::error_handler_t::replace) << "\n";
    return 0;
  }
  // Everything a file says is printed as errors print it (Printable): no terminal escape gets through.
  auto text = [](const Json& v) { return Printable(v.get<std::string>()); };
  std::cout << "catalogue " << path << " (" << out["bytes"].get<std::uintmax_t>() / 1e6 << " MB, schema "
            << kCatalogueSchema << " v" << out["attributes"]["schema_version"] << ", written by mdreg "
            << Printable(out["attributes"].value("tool_version", "?")) << ")\n";
  std::cout << out["scenes"].size() << " scene(s), " << samples.size() << " sample(s)";
  // Pair samples are B itself and scenes of a sequence share frames (hard links): counted once.
  const std::size_t frames = cat.StoredFrames();
  if (frames)
    std::cout << ", " << frames << " frames stored, about " << out["bytes"].get<double>() / 1e6 / frames << " MB each";
  std::cout << "\n";
  for (const auto& s : out["scenes"]) {
    std::cout << "  " << text(s["name"]) << ": " << s["width"] << "x" << s["height"] << ", B " << text(s["b_origin"])
              << ", gt " << text(s["gt"]) << ", " << s["samples"].size() << " samples";
    const Json& m = s["meta"];
    if (m.contains("residual"))
      std::cout << ", residual " << m["residual"]["rotation_deg"].get<double>() << " deg / "
                << m["residual"]["translation_m"].get<double>() * 1000 << " mm";
    if (m.contains("source_a")) std::cout << "\n      A: " << text(m["source_a"]["path"]);
    if (m.contains("source_b")) std::cout << "\n      B: " << text(m["source_b"]["path"]);
    if (m.contains("noise_model")) std::cout << "\n      B synthesized: seed " << m["noise_model"]["random_seed"];
    std::vector<double> rotations, overlaps;
    std::size_t pairs = 0;
    for (const auto& item : s["samples"]) {
      if (item.contains("rotation_deg"))
        rotations.push_back(item["rotation_deg"].get<double>());
      else if (item.contains("overlap"))
        overlaps.push_back(item["overlap"].get<double>());
      else
        ++pairs;
    }
    if (!rotations.empty())
      std::cout << "\n      " << rotations.size() << (s["static"].get<bool>() ? " rotation" : " pair_rotation")
                << " samples, " << rotations.front() << " .. " << rotations.back() << " deg";
    if (pairs) std::cout << "\n      pair sample (B as captured)";
    if (!overlaps.empty())
      std::cout << "\n      " << overlaps.size() << " view samples, overlap "
                << *std::min_element(overlaps.begin(), overlaps.end()) << " .. "
                << *std::max_element(overlaps.begin(), overlaps.end());
    std::cout << "\n";
  }
  return 0;
}

int RunVerify(const std::string& path, bool quiet) {
  const VerifyResult r = Verify(path, [](std::size_t, std::size_t) { return !g_interrupted; });
  for (const std::string& p : r.problems) std::cerr << path << ": " << p << "\n";
  if (!r.completed) throw Error("interrupted: " + path + " was verified only in part");
  if (!r.problems.empty()) {
    std::cerr << path << ": verify FAILED: " << r.problems.size() << " problem(s)\n";
    return 1;
  }
  if (!quiet) std::cout << path << ": OK (" << r.scenes << " scenes, " << r.samples << " samples verified)\n";
  return 0;
}

int RunExport(const std::string& path, const std::string& id, const std::string& out) {
  Catalogue cat = Catalogue::Open(path);
  SampleRecord s = cat.LoadSample(id);
  SceneRecord scene = cat.LoadScene(s.scene);
  fs::create_directories(out);
  auto png = [&](const Frame& f, const std::string& file) {
    cv::Mat rgb(f.height, f.width, CV_8UC3, const_cast<std::uint8_t*>(f.rgb.data())), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    AtomicWrite(file, [&](const std::string& tmp) {
      std::vector<uchar> buf;
      if (!cv::imencode(".png", bgr, buf)) throw Error(file + ": PNG encoding failed");
      AtomicWriteText(tmp, std::string(buf.begin(), buf.end()));
    });
  };
  const fs::path dir(out);
  SavePcd(scene.a, (dir / "A.pcd").string());
  png(scene.a, (dir / "A.png").string());
  SavePcd(s.frame, (dir / (s.name + ".pcd")).string());
  png(s.frame, (dir / (s.name + ".png")).string());
  Json gt{{"catalogue", path},
          {"scene", s.scene},
          {"sample", s.name},
          {"rotation_deg", s.rotation_deg},
          {"reference_angle_deg", s.reference_angle_deg},
          {"gt", ToString(s.gt)},
          {"kind", ToString(s.kind)},
          {"intrinsics", IntrinsicsToJson(scene.a.intrinsics)},
          {"T_sample_from_a", MatrixJson(s.T_sample_from_a)},
          {"H_sample_from_a",
           {{s.H_sample_from_a(0, 0), s.H_sample_from_a(0, 1), s.H_sample_from_a(0, 2)},
            {s.H_sample_from_a(1, 0), s.H_sample_from_a(1, 1), s.H_sample_from_a(1, 2)},
            {s.H_sample_from_a(2, 0), s.H_sample_from_a(2, 1), s.H_sample_from_a(2, 2)}}}};
  if (s.kind == SampleKind::kView) {
    gt["overlap"] = s.overlap;
    gt["pose"] = {{"yaw_deg", s.pose.yaw_deg}, {"pitch_deg", s.pose.pitch_deg}, {"roll_deg", s.pose.roll_deg},
                  {"tx_m", s.pose.tx_m},       {"ty_m", s.pose.ty_m},           {"tz_m", s.pose.tz_m},
                  {"pivot_z_m", s.pivot_z_m}};
    gt["view"] = s.view_meta;
  }
  AtomicWriteText((dir / (s.name + ".json")).string(), gt.dump(2) + "\n");
  std::cout << "exported " << s.Id() << " to " << out << ": A.pcd, A.png, " << s.name << ".pcd, " << s.name << ".png, "
            << s.name << ".json\n";
  return 0;
}

}  // namespace mdreg
