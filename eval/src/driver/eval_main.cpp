// mdreg-eval: runs every descriptor and derived measure over a catalogue's samples and reports how
// well each recovers the known motion.
#include <CLI/CLI.hpp>
#include <tbb/global_control.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <malloc.h>
#include <map>

#include "config_internal.hpp"
#include "mdreg/catalogue.hpp"
#include "mdreg/error.hpp"
#include "mdreg/eval.hpp"
#include "mdreg/files.hpp"
#include "mdreg/h5_checked.hpp"
#include "mdreg/measures.hpp"
#include "mdreg/version.hpp"
#include "register_cli.hpp"
#include "results_io.hpp"

namespace fs = std::filesystem;

namespace {
std::atomic<bool> g_interrupted{false};
// The samples in progress (up to --samples-at-once) finish; a plugin call in progress ends at once
// (its worker killed).
void OnSignal(int) {
  g_interrupted = true;
  mdreg::InterruptPluginCalls();
}
using Clock = std::chrono::steady_clock;
}  // namespace

int main(int argc, char** argv) {
  using namespace mdreg;
  // Fixed malloc thresholds (mallopt(3)). By default glibc raises its mmap threshold as large
  // blocks are freed, so which of a sample's large buffers stay in the heap depends on the order
  // of their frees: the same work peaked at 185 or 227 MB at 1 thread on the peers' quick set
  // between two builds that differed only in reading less. Fixed, blocks up to 64 MB come from the
  // heap, which is trimmed above 128 MB free (tools/bench/RESULTS.md, issue 14's third round).
  mallopt(M_MMAP_THRESHOLD, 64 << 20);
  mallopt(M_TRIM_THRESHOLD, 128 << 20);
  CLI::App app{"mdreg-eval: evaluate 2D/3D descriptors, their combinations and multi-descriptor voting on a catalogue"};
  app.set_version_flag("--version", std::string("mdreg-eval ") + kVersion);
  std::string catalogue_path, out_dir, config_path, scene, measures, profile;
  std::vector<double> rotations;
  std::string kind = "all";
  std::vector<std::string> sets, plugins, protocols;
  int threads = 2;
  std::string seed;  // as text: run.random_seed's own parser refuses -1 and overflow by name
  bool dump = false, quiet = false, force = false;
  app.add_option("--catalogue", catalogue_path, "catalogue (HDF5) written by mdreg-dataset");
  app.add_option("--out", out_dir, "output directory: results.csv, summary.csv, results.h5, config.toml");
  app.add_option("--config", config_path, "configuration file (TOML or JSON) mirroring --dump-config");
  app.add_option("--threads", threads, "worker threads; results do not depend on it")->capture_default_str();
  int at_once = 0;
  app.add_option("--samples-at-once", at_once,
                 "samples evaluated at once on those threads, 1..threads + 1 (default 3, or 1 at one thread); "
                 "results do not depend on it");
  app.add_option("--scene", scene, "only this scene");
  app.add_option("--rotations", rotations, "only samples with these rotations (deg), comma-separated")->delimiter(',');
  app.add_option("--kind", kind,
                 "only samples of this kind: rotation (in-plane) | view | pair (B as captured) | pair_rotation "
                 "(a moving scene's B rotated) | all; every kind but rotation is scored in SE(3)")
      ->check(CLI::IsMember({"rotation", "view", "pair", "pair_rotation", "all"}))
      ->capture_default_str();
  app.add_option("--measures", measures, "comma list of measures to report (names or ids; plugins too); default all");
  app.add_option("--seed", seed, "base random seed (run.random_seed); each sample and measure derives its own");
  app.add_option("--profile", profile, "default | report (the 2014 run's fixed parameters)");
  app.add_option("--set", sets, "KEY=VALUE for any configuration key (repeatable), e.g. ransac2d.model=similarity");
  app.add_option("--plugin", plugins, "shared library adding descriptors (repeatable; eval/PLUGINS.md)");
  app.add_option("--protocol", protocols,
                 "metrics protocol of the summary (repeatable): mdreg | auc | imc | 3dmatch (eval/METRICS.md); "
                 "default all");
  app.add_flag("--dump-config", dump, "print the effective configuration (TOML) and exit");
  app.add_flag("--quiet", quiet, "only a progress line and the final summary");
  app.add_flag("--force", force,
               "replace --out even if it holds another catalogue's results (never other files, nor the catalogue)");
  // Every configuration field is also a flag of its own (--ransac2d.threshold_px 0.1).
  std::map<std::string, std::string> field_flags;
  {
    EvalConfig defaults = EvalConfig::Defaults();
    const Json tree = defaults.ToJson();
    for (const Field& f : Fields(const_cast<EvalConfig::Impl&>(defaults.impl()))) {
      std::string* target = &field_flags[f.key];
      app.add_option("--" + f.key, *target, "config " + f.key)->group("Configuration fields (see --dump-config)");
    }
  }
  RegisterCommand register_command;
  AddRegisterCommand(app, &register_command);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  if (register_command.app->parsed()) {
    try {
      // The evaluation's own options mean nothing to `register`, which has its own.
      for (const CLI::Option* opt : app.get_options())
        if (opt->count() > 0 && opt->get_name() != "--help" && opt->get_name() != "--version")
          throw Error(opt->get_name() +
                      " is an option of the evaluation, not of `register` (put it after `register` "
                      "if register has it: mdreg-eval register --help)");
      return RunRegister(register_command);
    } catch (const std::exception& e) {
      std::cerr << "mdreg-eval register: error: " << e.what() << "\n";
      return ExitCode(1);
    }
  }
  std::string command_line;
  for (int i = 0; i < argc; ++i) command_line += (i ? " " : "") + std::string(argv[i]);
  try {
    // Plugins first: their names are measures that the configuration may select.
    for (const std::string& p : plugins) LoadDescriptorPlugin(p);
    EvalConfig config = config_path.empty() ? EvalConfig::Defaults() : EvalConfig::FromFile(config_path);
    if (!profile.empty()) config.Set("run.profile", profile);
    for (const auto& [key, value] : field_flags)
      if (!value.empty()) config.Set(key, value);
    ApplySets(&config, sets);
    if (app.count("--seed")) config.Set("run.random_seed", seed);
    if (!measures.empty()) config.Set("run.measures", measures);
    config.Check();
    protocols = SelectProtocols(protocols);  // an unknown name is refused before any work
    if (dump) {
      std::cout << config.ToToml();
      return 0;
    }
    if (catalogue_path.empty()) throw Error("--catalogue is required");
    if (out_dir.empty()) throw Error("--out is required");
    if (threads < 1 || threads > kMaxThreads)
      throw Error("--threads must be in 1.." + std::to_string(kMaxThreads) + ", got " + std::to_string(threads));
    // One more sample than the two a pair of threads runs: while one reads its frames or scores (one
    // thread each), a third keeps the other thread busy (between A's model and the last sample, the
    // quick-start sweep's two threads were busy 94 % of the time at two at once, 99 % at three).
    if (app.count("--samples-at-once") == 0) at_once = threads == 1 ? 1 : std::min(threads, 2) + 1;
    if (at_once < 1 || at_once > threads + 1)
      throw Error("--samples-at-once must be in 1.." + std::to_string(threads + 1) + " (--threads + 1), got " +
                  std::to_string(at_once));
    // Quiet means quiet: PCL's and OpenCV's per-keypoint warnings are counted in the details instead.
    SetLibraryLogs(quiet);  // quiet or not, never on stdout
    SetLibraryThreads(threads);
    // --threads caps the process: the samples' pipeline and each sample's registration run in arenas
    // of their own, whose slots would otherwise add up past it (TBB's workers are process-wide).
    const tbb::global_control cap(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
    Catalogue cat = Catalogue::Open(catalogue_path);
    std::vector<SampleInfo> samples = cat.Samples(scene);
    if (kind != "all")
      samples.erase(
          std::remove_if(samples.begin(), samples.end(), [&](const SampleInfo& s) { return ToString(s.kind) != kind; }),
          samples.end());
    if (!rotations.empty()) {
      // Each asked rotation must select samples, and be asked once.
      std::vector<SampleInfo> kept;
      for (std::size_t i = 0; i < rotations.size(); ++i) {
        const double r = rotations[i];
        if (!std::isfinite(r)) throw Error("--rotations: " + std::to_string(r) + " is not a finite angle");
        for (std::size_t j = 0; j < i; ++j)
          if (std::abs(rotations[j] - r) < 1e-6) throw Error("--rotations: " + std::to_string(r) + " is given twice");
        const std::size_t before = kept.size();
        for (const auto& s : samples)
          if (std::abs(s.rotation_deg - r) < 1e-6) kept.push_back(s);
        if (kept.size() == before)
          throw Error(catalogue_path + ": no samples with rotation " + std::to_string(r) + " deg" +
                      (scene.empty() ? "" : " in scene " + scene) + " (--rotations)");
      }
      // Catalogue order, as without --rotations.
      std::vector<SampleInfo> ordered;
      for (const auto& s : samples)
        for (const auto& k : kept)
          if (k.scene == s.scene && k.name == s.name) {
            ordered.push_back(s);
            break;
          }
      samples = ordered;
    }
    if (samples.empty())
      throw Error(catalogue_path + ": no samples to evaluate (run mdreg-dataset rotate, or check --scene/--rotations)");
    // Locked for the whole run and written as a unit at the end (config.toml with the results):
    // a failed or killed run leaves the previous results as they were.
    ResultsDir out(out_dir, catalogue_path, cat.attributes().value("catalogue_id", ""), force);
    const std::string toml = config.ToToml();
    if (!quiet) {
      std::cout << "mdreg-eval " << kVersion << ": " << samples.size() << " sample(s) of " << catalogue_path << ", "
                << threads << " thread(s)\n--- effective configuration ---\n"
                << toml << "-------------------------------\n";
    } else {
      std::cerr << "mdreg-eval: " << samples.size() << " sample(s), " << threads << " thread(s); configuration goes to "
                << out.shown() << "/config.toml with the results\n";
    }
    std::signal(SIGINT, OnSignal);
    std::signal(SIGTERM, OnSignal);
    Evaluator evaluator(config, threads);
    std::vector<SampleResult> results;
    std::shared_ptr<const SceneRecord> scene_record;  // samples come scene by scene: one in memory
    const auto t0 = Clock::now();
    bool interrupted = false;
    std::size_t taken = 0;
    const std::uint64_t cut_before = InterruptedPluginCalls();
    // Three samples at once by default (results do not depend on it): one's reading and scoring, which
    // run on one thread, and the serial steps of its 3D chain overlap the others' work.
    evaluator.EvaluateInOrder(
        [&](Evaluator::Job* job) {
          if (g_interrupted || taken == samples.size()) return false;
          const SampleInfo& info = samples[taken++];
          if (!scene_record || scene_record->name != info.scene)  // B is not evaluated against
            scene_record = std::make_shared<const SceneRecord>(cat.LoadScene(info.scene, SceneFrames::kA));
          job->scene = scene_record;
          job->sample = cat.LoadSample(info.scene, info.name);
          return true;
        },
        [&](SampleResult&& result) {
          // A plugin's rows would say "interrupted": neither this sample's nor any later one's are kept.
          if (interrupted || InterruptedPluginCalls() != cut_before) {
            interrupted = true;
            return false;
          }
          results.push_back(std::move(result));
          const std::size_t i = results.size() - 1;
          const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
          if (quiet) {
            std::fprintf(stderr, "\r[%4zu/%zu] %-28s %.2f samples/s, ETA %.0f s   ", i + 1, samples.size(),
                         samples[i].Id().c_str(), (i + 1) / elapsed, (samples.size() - i - 1) * elapsed / (i + 1));
            std::fflush(stderr);
          } else {
            std::cout << "\n[" << i + 1 << "/" << samples.size() << "] " << Figure10Table(results.back())
                      << "sample time " << results.back().seconds << " s\n";
          }
          return !g_interrupted;
        },
        at_once);
    interrupted = interrupted || results.size() < samples.size();
    if (quiet) std::fprintf(stderr, "\n");
    RunInfo run;
    run.catalogue = fs::absolute(catalogue_path).string();
    run.catalogue_id = cat.attributes().value("catalogue_id", "");
    run.config = config.ToJson();
    run.config["threads"] = threads;
    run.config["plugins"] = PluginProvenance();
    run.threads = threads;
    run.command_line = command_line;
    run.config_toml = toml;
    run.protocols = protocols;
    out.Write(run, results);
    std::cout << "\n" << SummaryTable(Summarize(results, protocols), SummarizeByScene(results, protocols));
    const std::string& shown = out.shown();
    std::cout << "\nresults: " << shown << "/results.csv, " << shown << "/summary.csv, " << shown << "/results.h5, "
              << shown << "/config.toml\n";
    if (interrupted) {
      std::cerr << "interrupted: " << results.size() << " of " << samples.size()
                << " sample(s) evaluated and written\n";
      return 130;
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "mdreg-eval: error: " << e.what() << "\n";
    return ExitCode(1);
  }
}
