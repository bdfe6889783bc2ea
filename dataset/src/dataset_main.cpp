// mdreg-dataset: turns RGB-D snapshot pairs into a catalogue of ground-truthed samples.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <csignal>
#include <cstdio>
#include <iostream>

#include "dataset_commands.hpp"
#include "dataset_config.hpp"
#include "mdreg/error.hpp"
#include "mdreg/h5_checked.hpp"
#include "mdreg/tum.hpp"
#include "mdreg/view.hpp"
#include "mdreg/version.hpp"

namespace {
void OnSignal(int) { mdreg::g_interrupted = true; }

void ParseDepthRange(const std::string& text, mdreg::SynthOptions* o) {
  const auto colon = text.find(':');
  if (colon == std::string::npos) throw mdreg::Error("--depth-range '" + text + "' is not MIN:MAX in metres");
  try {
    o->min_depth_m = std::stod(text.substr(0, colon));
    o->max_depth_m = std::stod(text.substr(colon + 1));
  } catch (const std::exception&) {
    throw mdreg::Error("--depth-range '" + text + "' is not MIN:MAX in metres");
  }
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"mdreg-dataset: build and check catalogues of ground-truthed RGB-D registration samples"};
  app.set_version_flag("--version", std::string("mdreg-dataset ") + mdreg::kVersion);
  app.require_subcommand(1);
  std::string command_line;
  for (int i = 0; i < argc; ++i) command_line += (i ? " " : "") + std::string(argv[i]);

  mdreg::IngestArgs ingest;
  ingest.options.command_line = command_line;
  auto* in = app.add_subcommand("ingest", "add scenes (A/B snapshot pairs) to a catalogue");
  mdreg::SubcommandConfig<mdreg::IngestOptions> in_config(in, "ingest", &ingest.options);
  in->add_option("--catalogue", ingest.catalogue, "catalogue file (HDF5), created if missing");
  in->add_option("--scene", ingest.scene, "scene name (letters, digits, - _ .)");
  in->add_option("--a", ingest.a, "snapshot A, organized PCD");
  in->add_option("--b", ingest.b, "snapshot B of the same static scene, organized PCD");
  in->add_option("--meta", ingest.meta, "metadata sidecar (meta.json, see capture/META.md)");
  in_config.Flag("--synthesize-b", "ingest.synthesize_b", "make B from A with a noise model: kinect (none: load --b)");
  in_config.Flag("--seed", "ingest.noise.random_seed", "seed of the synthesized noise");
  in->add_option("--capture-dir", ingest.capture_dir, "ingest every scene directory written by mdreg-capture");
  in_config.Flag("--intrinsics", "ingest.intrinsics",
                 "fx,fy,cx,cy in px, or 'fit' (from the cloud); a sidecar's intrinsics take precedence; "
                 "default: Kinect 525,525,319.5,239.5");
  in_config.Switch("--require-static", "ingest.require_static", "fail if A and B are not a static pair");
  in_config.Flag("--static-tolerance-deg", "ingest.static_tolerance.rotation_deg",
                 "static if the residual rotation is below (deg)");
  in_config.Flag("--static-tolerance-m", "ingest.static_tolerance.translation_m",
                 "static if the residual translation is below (m)");
  in_config.AddFieldFlags();
  in->add_flag("--replace", ingest.options.replace, "replace a scene of the same name");
  in->add_option("--lock-timeout", ingest.options.lock_timeout_s,
                 "wait this long for another writer of the catalogue (s)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1e6));

  mdreg::RotateArgs rotate;
  auto* ro = app.add_subcommand("rotate", "add samples: B rotated about the optical axis, with exact ground truth");
  mdreg::SubcommandConfig<mdreg::RotateOptions> ro_config(ro, "rotate", &rotate.options);
  ro->add_option("--catalogue", rotate.catalogue, "catalogue file");
  ro->add_option("--scene", rotate.scene, "only this scene (default: all)");
  ro_config.Flag("--max-rotation", "rotate.max_rotation_deg", "sweep 0..max inclusive (deg; negative allowed)");
  ro_config.Flag("--rotation-res", "rotate.rotation_res_deg", "sweep step (deg)");
  ro_config.Flag("--rotations", "rotate.rotations",
                 "explicit list of rotations (deg, comma-separated), instead of the sweep");
  ro->add_option("--threads", rotate.options.threads, "worker threads")->capture_default_str();
  ro->add_flag("--quiet", rotate.quiet, "no progress line");
  ro->add_flag("--replace", rotate.options.replace,
               "replace samples that already exist (else an existing one is an error)");
  ro->add_option("--lock-timeout", rotate.options.lock_timeout_s,
                 "wait this long for another writer of the catalogue (s)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1e6));

  std::string pairs_catalogue, pairs_scene;
  mdreg::PairSamplesOptions pairs;
  auto* ps = app.add_subcommand("pair-samples",
                                "add each captured scene's pair sample (B as captured, its real motion as ground "
                                "truth; ingest and import-tum write them), for catalogues made before");
  ps->add_option("--catalogue", pairs_catalogue, "catalogue file")->required();
  ps->add_option("--scene", pairs_scene, "only this scene (default: every scene with a captured B)");
  ps->add_flag("--replace", pairs.replace, "rewrite pair samples that exist");
  ps->add_option("--lock-timeout", pairs.lock_timeout_s, "wait this long for another writer of the catalogue (s)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1e6));

  mdreg::ViewArgs view;
  mdreg::ViewConfig view_config;
  std::string noise;
  auto* vw =
      app.add_subcommand("view",
                         "add samples seen from new virtual camera poses (6-DoF, occlusion, exact ground truth); "
                         "conventions in dataset/SCHEMA.md");
  mdreg::SubcommandConfig<mdreg::ViewConfig> vw_config(vw, "view", &view_config);
  vw->add_option("--catalogue", view.catalogue, "catalogue file");
  vw->add_option("--scene", view.scene, "only this scene (default: all)");
  const char* list_help = " list: a,b,c and/or MIN:MAX:STEP ranges; the grid is the product of the lists";
  vw_config.Flag("--yaw", "view.yaw", std::string("rotation about camera y, +z towards +x (deg);") + list_help);
  vw_config.Flag("--pitch", "view.pitch", std::string("rotation about camera x, +y towards +z (deg);") + list_help);
  vw_config.Flag("--roll", "view.roll",
                 std::string("rotation about camera z, +x towards +y as rotate (deg);") + list_help);
  vw_config.Flag("--tx", "view.tx", std::string("scene translation along camera x (m);") + list_help);
  vw_config.Flag("--ty", "view.ty", std::string("scene translation along camera y (m);") + list_help);
  vw_config.Flag("--tz", "view.tz", std::string("scene translation along camera z, + is farther (m);") + list_help);
  vw_config.Flag("--pose", "view.poses",
                 "an explicit pose yaw,pitch,roll,tx,ty,tz (deg, deg, deg, m, m, m); repeatable",
                 /*delimiter=*/0);
  vw_config.Flag("--random", "view.random", "also N seeded random poses");
  vw_config.Flag("--max-angle", "view.max_angle_deg", "random: rotation magnitude at most (deg)");
  vw_config.Flag("--max-translation", "view.max_translation_m", "random: |t| at most (m)");
  vw_config.Flag("--seed", "view.random_seed", "random: seed of the pose draws");
  // Not a config Flag: its message is the one users know ("neither kinect nor none").
  vw->add_option("--noise", noise,
                 "synthesized scenes: kinect (one Kinect observation in the virtual view) or none; "
                 "captured scenes keep B's own noise")
      ->default_str("kinect");
  vw_config.Flag("--noise-seed", "view.noise_seed",
                 "base seed of the synthesised noise (per sample: "
                 "derived from it and the sample id)");
  vw_config.Flag("--max-edge-jump", "view.render.max_edge_jump",
                 "neighbours are one surface when their depths differ by at most this x z");
  vw_config.Flag(
      "--max-triangle-px", "view.render.max_triangle_px",
      "longer mesh triangles in the view are not drawn (px); a pixel's point projects within this / sqrt(3)");
  vw_config.AddFieldFlags();
  vw->add_flag("--replace", view.options.replace, "overwrite samples of the same name (refused otherwise)");
  vw->add_option("--threads", view.options.threads, "worker threads")->capture_default_str();
  vw->add_flag("--quiet", view.quiet, "no progress line");
  vw->add_option("--lock-timeout", view.options.lock_timeout_s,
                 "wait this long for another writer of the catalogue (s)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1e6));

  mdreg::SynthArgs synth;
  std::string depth_range;
  auto* sy = app.add_subcommand("synth", "write a synthetic pair (A.pcd, B.pcd, meta.json) of a textured scene");
  mdreg::SubcommandConfig<mdreg::SynthOptions> sy_config(sy, "synth", &synth.synth);
  sy->add_option("--out", synth.out, "output directory");
  sy_config.Flag("--seed", "synth.random_seed", "scene and noise seed");
  sy->add_option("--depth-range", depth_range, "MIN:MAX scene depth (m)")->default_str("0.8:3");
  sy_config.Flag("--width", "synth.width", "image width (px)");
  sy_config.Flag("--height", "synth.height", "image height (px)");
  sy_config.Flag("--boxes", "synth.boxes", "boxes on the floor");
  sy_config.AddFieldFlags();

  mdreg::TumImportOptions tum;
  tum.command_line = command_line;
  bool tum_quiet = false;
  auto* it = app.add_subcommand("import-tum",
                                "add a TUM RGB-D or ETH3D SLAM sequence: frame pairs (i, i+N) "
                                "as scenes with motion-capture ground truth (gt mocap)");
  // Checked as a configuration: the paths are the command line's and are checked when it runs.
  mdreg::SubcommandConfig<mdreg::TumImportOptions> it_config(it, "import-tum", &tum,
                                                             [](const mdreg::TumImportOptions& o) {
                                                               mdreg::TumImportOptions c = o;
                                                               c.catalogue = c.catalogue.empty() ? "-" : c.catalogue;
                                                               c.root = c.root.empty() ? "-" : c.root;
                                                               c.Check();
                                                             });
  it->add_option("--catalogue", tum.catalogue, "catalogue file (HDF5), created if missing");
  it->add_option("--root", tum.root, "sequence directory (rgb.txt, depth.txt, groundtruth.txt)");
  it->add_option("--scene-prefix", tum.scene_prefix,
                 "scene names PREFIX_<depth i>_<depth j> (default: the directory's name)");
  it_config.Flag("--pairs-gap", "import-tum.pairs_gap", "pair usable frames i and i+N");
  it_config.Flag("--max-pairs", "import-tum.max_pairs", "at most this many pairs, from the start (0: all)");
  it_config.Flag("--intrinsics", "import-tum.intrinsics",
                 "fr1 | fr2 | fr3 (TUM's calibrations) | ros (525,525,319.5,239.5) | fx,fy,cx,cy in px; "
                 "default: calibration.txt (ETH3D) if present, else ros");
  it_config.Flag("--depth-factor", "import-tum.depth_factor", "depth PNG units per metre");
  it_config.AddFieldFlags();
  it->add_flag("--replace", tum.replace, "replace scenes of the same names");
  it->add_flag("--allow-outside-root", tum.allow_outside_root,
               "read listed PNGs outside --root (absolute names, '..', links that lead out)");
  it->add_flag("--quiet", tum_quiet, "no progress line");
  it->add_option("--lock-timeout", tum.lock_timeout_s, "wait this long for another writer of the catalogue (s)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1e6));

  std::string catalogue, sample, out;
  bool json = false, quiet = false;
  auto* info = app.add_subcommand("info", "scenes, samples, sources, metadata and sizes of a catalogue");
  info->add_option("--catalogue", catalogue, "catalogue file")->required();
  info->add_flag("--json", json, "machine-readable output");
  auto* verify = app.add_subcommand("verify", "check shapes, units, ground-truth consistency and metadata");
  verify->add_option("--catalogue", catalogue, "catalogue file")->required();
  verify->add_flag("--quiet", quiet, "print only problems");
  // A writer of a whole catalogue: --catalogue and --lock-timeout.
  auto catalogue_writer = [&](const char* name, const char* help, double* lock_timeout) {
    auto* sub = app.add_subcommand(name, help);
    sub->add_option("--catalogue", catalogue, "catalogue file")->required();
    sub->add_option("--lock-timeout", *lock_timeout, "seconds to wait for another writer")
        ->capture_default_str()
        ->check(CLI::Range(0.0, 1e6));
    return sub;
  };
  double upgrade_lock_timeout = mdreg::kDefaultLockTimeoutS, remove_lock_timeout = mdreg::kDefaultLockTimeoutS;
  auto* up = catalogue_writer("upgrade",
                              "rewrite a catalogue of schema version 1 or 2 (one file) as version 3 (an index and "
                              "part files in <catalogue_id>.parts, edited in O(edit)), or add the scene summaries "
                              "a version-3 index lacks; dataset/SCHEMA.md",
                              &upgrade_lock_timeout);
  auto* rm = catalogue_writer("remove",
                              "remove a catalogue: the file and (version 3) its parts that no copy of it beside "
                              "it names, with the parts directory when it is left empty; dataset/SCHEMA.md",
                              &remove_lock_timeout);
  auto* exp = app.add_subcommand("export", "write a sample (and its scene's A) as PCD + PNG + ground-truth JSON");
  exp->add_option("--catalogue", catalogue, "catalogue file")->required();
  exp->add_option("--sample", sample, "sample id SCENE/SAMPLE, e.g. milk/rot_+030.00")->required();
  exp->add_option("--out", out, "output directory")->required();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  try {
    if (*in) return in_config.Resolve() ? 0 : mdreg::ExitCode(mdreg::RunIngest(ingest));
    if (*ro) return ro_config.Resolve() ? 0 : mdreg::ExitCode(mdreg::RunRotate(rotate));
    if (*ps) return mdreg::ExitCode(mdreg::RunPairSamples(pairs_catalogue, pairs_scene, pairs));
    if (*vw) {
      if (vw_config.Resolve([&](mdreg::ViewConfig& c) {
            if (noise.empty()) return;
            if (noise != "kinect" && noise != "none")
              throw mdreg::Error("--noise '" + noise + "' is neither kinect nor none");
            c.noise = noise == "kinect" ? mdreg::ViewNoise::kKinect : mdreg::ViewNoise::kNone;
          }))
        return 0;
      if (view.catalogue.empty()) throw mdreg::Error("view: --catalogue is required");
      view_config.Apply(&view.options);
      return mdreg::ExitCode(mdreg::RunView(view));
    }
    if (*sy) {
      if (sy_config.Resolve([&](mdreg::SynthOptions& o) {
            if (!depth_range.empty()) ParseDepthRange(depth_range, &o);
          }))
        return 0;
      if (synth.out.empty()) throw mdreg::Error("synth: --out is required");
      synth.noise.random_seed = synth.synth.random_seed;
      return mdreg::RunSynth(synth);
    }
    if (*it) {
      return it_config.Resolve() ? 0 : mdreg::RunImportTum(tum, tum_quiet);
    }
    if (*info) return mdreg::RunInfo(catalogue, json);
    if (*verify) return mdreg::RunVerify(catalogue, quiet);
    if (*exp) return mdreg::RunExport(catalogue, sample, out);
    if (*rm) {
      std::string report;
      mdreg::RemoveCatalogue(catalogue, remove_lock_timeout, &report);
      std::cout << report << "\n";
      return 0;
    }
    if (*up) {
      std::string report;
      mdreg::UpgradeCatalogue(catalogue, upgrade_lock_timeout, &report);
      std::cout << report << "\n";
      return 0;
    }
  } catch (const std::exception& e) {
    if (mdreg::ProgressLineOpen()) std::cerr << "\n";
    std::cerr << "mdreg-dataset: error: " << e.what() << "\n";
    return mdreg::ExitCode(1);
  }
  return 0;
}
