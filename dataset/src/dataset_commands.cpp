#include "dataset_commands.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "mdreg/catalogue.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/metadata.hpp"
#include "mdreg/pcd_io.hpp"
#include "mdreg/version.hpp"
#include "mdreg/view.hpp"
#include "png.hpp"

namespace fs = std::filesystem;

namespace mdreg {

std::atomic<bool> g_interrupted{false};

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

bool g_line_open = false;  // a progress line waits for its newline

// A progress line on stderr: "[done/total] rate unit/s, ETA" (nothing before the first item).
Progress ProgressLine(bool quiet, const char* unit) {
  const auto t0 = Clock::now();
  return [quiet, unit, t0](std::size_t done, std::size_t total) {
    if (!quiet && done > 0) {
      g_line_open = done < total;
      const double rate = done / std::max(1e-9, Since(t0));
      std::fprintf(stderr, "\r[%3zu/%zu] %.1f %s/s, ETA %.0f s   ", done, total, rate, unit, (total - done) / rate);
      if (done == total) std::fprintf(stderr, "\n");
      std::fflush(stderr);
    }
    return !g_interrupted;
  };
}

}  // namespace

bool ProgressLineOpen() { return g_line_open; }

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

int RunView(const ViewArgs& args) {
  if (args.catalogue.empty()) throw Error("view: --catalogue is required");
  const std::vector<std::string> scenes =
      args.scene.empty() ? std::vector<std::string>{} : std::vector<std::string>{args.scene};
  const ViewResult r = View(args.catalogue, scenes, args.options, ProgressLine(args.quiet, "samples"));
  if (!r.completed && r.planned == 0) throw Error("interrupted while drawing random poses: nothing was written");
  if (!args.quiet && !r.completed) std::fprintf(stderr, "\n");
  const std::size_t poses = r.poses;
  double overlap_sum = 0;
  for (std::size_t i = 0, first = 0; i < r.scenes.size(); first += r.scenes[i++].samples) {
    const ViewedScene& s = r.scenes[i];
    std::cerr << "scene " << s.name << ": " << s.samples << " of " << poses
              << " view(s) about the pivot at z = " << s.pivot_z_m << " m, "
              << (s.b_origin == "synthesized"
                      ? (s.noise_added ? "A rendered, Kinect noise synthesised" : "A rendered without noise")
                      : "captured B rendered (its own sensor noise)");
    if (s.samples) {
      const auto begin = r.overlaps.begin() + first, end = begin + s.samples;
      std::cerr << ", overlap " << *std::min_element(begin, end) << " .. " << *std::max_element(begin, end);
    }
    std::cerr << "\n";
    // Each sample by its id, as a user names it next (mdreg-eval --sample, export).
    if (!args.quiet)
      for (std::size_t k = first; k < first + s.samples; ++k)
        std::fprintf(stderr, "  %s  overlap %.3f\n", r.samples[k].c_str(), r.overlaps[k]);
  }
  for (double o : r.overlaps) overlap_sum += o;
  const std::size_t done = r.samples.size();
  std::cerr << "catalogue " << args.catalogue << ": " << done << " view sample(s) written in " << r.seconds << " s";
  if (done)
    std::cerr << " (" << r.render_seconds / done << " s per sample to render and add noise, mean overlap "
              << overlap_sum / done << ")";
  std::cerr << "\n";
  if (!r.completed) {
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

int RunImportTum(const TumImportOptions& o, bool quiet) {
  const TumImportResult r = ImportTum(o, ProgressLine(quiet, "pairs"));
  if (!r.completed) throw Error("interrupted: nothing was written to " + o.catalogue);
  std::cerr << "import-tum " << o.root << ": " << r.rgb_frames << " colour, " << r.depth_frames << " depth frames, "
            << r.gt_poses << " ground-truth poses; intrinsics " << r.intrinsics.ToString() << " ("
            << r.intrinsics_source << "), depth factor " << o.depth_factor << ", " << r.width << "x" << r.height << "\n"
            << "  associated " << r.associated << " colour/depth pairs within " << o.max_association_dt_s << " s ("
            << r.unmatched_rgb << " colour and " << r.unmatched_depth << " depth frames unmatched)\n"
            << "  skipped " << r.skipped_outside_gt << " frames outside the ground truth's time range and "
            << r.skipped_gt_gap << " with no pose within " << o.max_gt_gap_s << " s; " << r.usable_frames << " usable\n"
            << "catalogue " << o.catalogue << ": " << r.scenes.size() << " scene(s) added (gt mocap, frames "
            << o.pairs_gap << " apart) in " << r.seconds << " s; " << r.frames_stored
            << " frame(s) stored, the others were in the catalogue already\n";
  return 0;
}

int RunInfo(const std::string& path, bool json) {
  Catalogue cat = Catalogue::Open(path);
  Json out;
  out["path"] = path;
  out["bytes"] = cat.StoredBytes();
  out["attributes"] = cat.attributes();
  if (!cat.PartsDirectory().empty()) out["parts_directory"] = cat.PartsDirectory();
  out["scenes"] = Json::array();
  std::size_t sample_count = 0;
  // Version 3: the listing from the index's scene summaries alone, so it costs the index at any
  // size (SCHEMA.md "Scene summaries"); a scene without one is read from its part, and so is every
  // scene for --json, whose meta is the scene's whole meta_json (a summary holds what is listed).
  for (const std::string& name : cat.Scenes()) {
    SceneSummary summary;
    if (json || !cat.Summary(name, &summary)) {
      summary.scene = cat.LoadScene(name, false);
      summary.samples = cat.Samples(name);
    }
    SceneRecord& s = summary.scene;
    const std::vector<SampleInfo>& samples = summary.samples;
    sample_count += samples.size();
    Json scene{{"name", name},           {"width", s.a.width},
               {"height", s.a.height},   {"intrinsics", IntrinsicsToJson(s.a.intrinsics)},
               {"b_origin", s.b_origin}, {"gt", ToString(s.gt)},
               {"static", s.is_static}};
    scene["meta"] = std::move(s.meta);  // moved, not copied: 3000 scenes' metadata
    Json list = Json::array();
    for (const auto& info : samples) {
      Json item{{"name", info.name}, {"kind", ToString(info.kind)}, {"gt", ToString(info.gt)}};
      if (info.kind == SampleKind::kRotation || info.kind == SampleKind::kPairRotation)
        item["rotation_deg"] = info.rotation_deg;
      else if (info.kind == SampleKind::kView)
        item["overlap"] = info.overlap;
      list.push_back(item);
    }
    scene["samples"] = std::move(list);
    out["scenes"].push_back(std::move(scene));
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
  std::cout << out["scenes"].size() << " scene(s), " << sample_count << " sample(s)";
  // Pair samples are B itself and scenes of a sequence share frames (hard links): counted once.
  const std::size_t frames = cat.StoredFrames();
  if (frames)
    std::cout << ", " << frames << " frames stored, about " << out["bytes"].get<double>() / 1e6 / frames << " MB each";
  std::cout << "\n";
  for (const auto& s : out["scenes"]) {
    std::cout << "  " << text(s["name"]) << ": " << s["width"] << "x" << s["height"] << ", B " << text(s["b_origin"])
              << ", gt " << text(s["gt"]) << ", " << s["samples"].size() << " samples";
    // What the listing shows of the meta, the same from a summary and from a part: the summary's
    // fields of their types (a part's meta_json is provenance of any form).
    const Json m = SummaryMetaOf(s["meta"]);
    auto has = [&](const char* key, const char* field, bool number) {
      const auto it = m.find(key);
      return it != m.end() && it->contains(field) && (!number || (*it)[field].is_number());
    };
    if (has("residual", "rotation_deg", true) && has("residual", "translation_m", true))
      std::cout << ", residual " << m["residual"]["rotation_deg"].get<double>() << " deg / "
                << m["residual"]["translation_m"].get<double>() * 1000 << " mm";
    if (has("source_a", "path", false)) std::cout << "\n      A: " << text(m["source_a"]["path"]);
    if (has("source_b", "path", false)) std::cout << "\n      B: " << text(m["source_b"]["path"]);
    if (has("noise_model", "random_seed", false))
      std::cout << "\n      B synthesized: seed " << m["noise_model"]["random_seed"];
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
    AtomicWrite(file, [&](const std::string& tmp) {
      std::string bytes;
      try {
        bytes = EncodeRgb8Png(f.rgb, f.width, f.height);
      } catch (const Error& e) {
        throw Error(file + ": " + e.what());
      }
      AtomicWriteText(tmp, bytes);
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
