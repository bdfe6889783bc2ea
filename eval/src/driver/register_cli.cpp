// `mdreg-eval register`: registers two organized PCD files (no catalogue, no ground truth) and
// prints the pose, or with --json the whole registration (mdreg/register.hpp ToJson).
#include "register_cli.hpp"

#include <cstdio>
#include <iostream>

#include "config_internal.hpp"
#include "mdreg/error.hpp"
#include "mdreg/pcd_io.hpp"
#include "mdreg/register.hpp"
#include "mdreg/version.hpp"

namespace mdreg {

void AddRegisterCommand(CLI::App& app, RegisterCommand* cmd) {
  CLI::App* sub = app.add_subcommand(
      "register",
      "register frame B against frame A (organized PCD files) and print T_b_from_a; exit 0 when registered, "
      "3 when it could not be (the reason is printed), 1 on bad input");
  cmd->app = sub;
  sub->add_option("--a", cmd->a, "frame A (organized PCD)")->required();
  sub->add_option("--b", cmd->b, "frame B (organized PCD)")->required();
  sub->add_option("--intrinsics", cmd->intrinsics,
                  "fx,fy,cx,cy (px) of both frames; default the Kinect v1 525,525,319.5,239.5")
      ->delimiter(',')
      ->expected(4);
  sub->add_flag("--fit-intrinsics", cmd->fit_intrinsics,
                "fit each frame's intrinsics from its cloud (organized clouds that are exact back-projections)");
  sub->add_option("--measures", cmd->measures, "comma list of measures (names or ids; plugins too); default all");
  sub->add_option("--pose-from", cmd->pose_from, "the measure whose estimate is the pose; default MDv+");
  sub->add_option("--config", cmd->config_path, "configuration file (TOML or JSON) mirroring --dump-config");
  sub->add_option("--set", cmd->sets, "KEY=VALUE for any configuration key (repeatable)");
  sub->add_option("--seed", cmd->seed, "base random seed (run.random_seed)");
  sub->add_option("--seed-key", cmd->seed_key,
                  "the key every seed derives from; a catalogue sample's id repeats mdreg-eval's estimate")
      ->capture_default_str();
  sub->add_option("--threads", cmd->threads, "worker threads; the result does not depend on it")->capture_default_str();
  sub->add_option("--plugin", cmd->plugins, "shared library adding descriptors (repeatable; eval/PLUGINS.md)");
  sub->add_flag("--json", cmd->json, "print the whole registration as JSON (every measure, provenance)");
  sub->add_flag("--quiet", cmd->quiet, "no configuration on stderr");
}

namespace {

Frame Load(const std::string& path, const RegisterCommand& cmd, const char* which) {
  Intrinsics k;
  if (!cmd.intrinsics.empty()) {
    k = Intrinsics{cmd.intrinsics[0], cmd.intrinsics[1], cmd.intrinsics[2], cmd.intrinsics[3]};
    k.Check();
  }
  Frame f = LoadPcd(path, k);
  if (cmd.fit_intrinsics) {
    double rms = 0;
    if (!FitIntrinsics(f, &f.intrinsics, &rms))
      throw Error(path + ": --fit-intrinsics: too few valid points to fit frame " + which + "'s intrinsics");
    // An organized cloud that is the back-projection of its depth fits to a small fraction of a
    // pixel; beyond a pixel its points are no pinhole image and the fit says nothing.
    constexpr double kMaxFitRmsPx = 1.0;
    if (!(rms <= kMaxFitRmsPx))
      throw Error(path + ": --fit-intrinsics: frame " + which +
                  "'s points are no pinhole back-projection (fit residual " + std::to_string(rms) + " px > " +
                  std::to_string(kMaxFitRmsPx) + " px); give --intrinsics");
    if (!cmd.quiet)
      std::cerr << "frame " << which << ": fitted intrinsics " << f.intrinsics.ToString() << " (residual " << rms
                << " px)\n";
  }
  return f;
}

}  // namespace

int RunRegister(const RegisterCommand& cmd) {
  if (cmd.threads < 1 || cmd.threads > kMaxThreads)
    throw Error("--threads must be in 1.." + std::to_string(kMaxThreads) + ", got " + std::to_string(cmd.threads));
  if (cmd.fit_intrinsics && !cmd.intrinsics.empty()) throw Error("give --intrinsics or --fit-intrinsics, not both");
  for (const std::string& p : cmd.plugins) LoadDescriptorPlugin(p);
  RegisterOptions options;
  options.config = cmd.config_path.empty() ? EvalConfig::Defaults() : EvalConfig::FromFile(cmd.config_path);
  ApplySets(&options.config, cmd.sets);
  if (cmd.app->count("--seed")) options.config.Set("run.random_seed", cmd.seed);
  if (!cmd.measures.empty()) options.config.Set("run.measures", cmd.measures);
  options.config.Check();
  options.threads = cmd.threads;
  options.pose_from = cmd.pose_from;
  options.pair.seed_key = cmd.seed_key;
  SetLibraryLogs(true);  // stdout holds the pose (or the JSON) only
  SetLibraryThreads(cmd.threads);
  const Frame a = Load(cmd.a, cmd, "A");
  const Frame b = Load(cmd.b, cmd, "B");
  if (!cmd.quiet)
    std::cerr << "mdreg-eval " << kVersion << " register: " << cmd.a << " -> " << cmd.b << ", " << cmd.threads
              << " thread(s)\n--- effective configuration ---\n"
              << options.config.ToToml() << "-------------------------------\n";
  const Registration r = Register(a, b, options);
  if (cmd.json) {
    std::cout << ToJson(r).dump(2) << "\n";
  } else {
    std::cout << "measure     status   inliers/matches  iterations  seconds\n";
    for (const MeasureEstimate& m : r.measures) {
      char line[256];
      std::snprintf(line, sizeof(line), "%-10s  %-7s  %7zu/%-7zu  %10d  %7.3f  %s\n", m.measure.c_str(),
                    m.ok ? "ok" : "failed", m.inliers, m.correspondences, m.iterations, m.seconds,
                    m.ok ? "" : m.reason.c_str());
      std::cout << line;
    }
    if (r.ok) {
      std::cout << "T_b_from_a (" << r.pose_from << "):\n";
      for (int i = 0; i < 4; ++i) {
        char row[160];
        std::snprintf(row, sizeof(row), "  %.17g %.17g %.17g %.17g\n", r.T_b_from_a(i, 0), r.T_b_from_a(i, 1),
                      r.T_b_from_a(i, 2), r.T_b_from_a(i, 3));
        std::cout << row;
      }
    } else {
      std::cout << "not registered (" << r.pose_from << "): " << r.reason << "\n";
    }
  }
  return r.ok ? 0 : 3;
}

}  // namespace mdreg
