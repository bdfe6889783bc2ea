// mdreg-eval-threads-bench: the speed-up from a second thread, measured in pairs.
//
// On a shared VM the same run varies by 10-20 % from one minute to the next, more than the
// difference between 1 and 2 threads' speed-up figures that matter (1.7x against 1.8x). Here
// every sample is evaluated by two evaluators in one process, one with --threads-a and one with
// --threads-b, back to back and in alternating order, so that drift hits both alike; the figure
// is the median of the per-sample ratios. Each pair's estimates must be identical (results do not
// depend on the thread count), or the bench exits 1.
//   mdreg-eval-threads-bench --catalogue C [--threads-a 1] [--threads-b 2] [--config F] [--scene S]
#include <CLI/CLI.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <iostream>

#include "features2d/features2d.hpp"
#include "features3d/features3d.hpp"
#include "mdreg/catalogue.hpp"
#include "mdreg/error.hpp"
#include "mdreg/eval.hpp"

namespace {

std::atomic<bool> g_interrupted{false};
void OnSignal(int) { g_interrupted = true; }

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// The estimates, to the bit (timings and details aside).
std::string Difference(const mdreg::SampleResult& a, const mdreg::SampleResult& b) {
  if (a.measures.size() != b.measures.size()) return "measure count";
  for (std::size_t k = 0; k < a.measures.size(); ++k) {
    const mdreg::MeasureResult &x = a.measures[k], &y = b.measures[k];
    const bool same = x.measure_id == y.measure_id && x.ok == y.ok && x.reason == y.reason &&
                      SameBits(x.computed_rotation_deg, y.computed_rotation_deg) &&
                      SameBits(x.error_deg, y.error_deg) && x.correspondences == y.correspondences &&
                      x.inliers == y.inliers && x.iterations == y.iterations &&
                      std::memcmp(x.T_sample_from_a.data(), y.T_sample_from_a.data(), sizeof(double) * 16) == 0 &&
                      std::memcmp(x.H_sample_from_a.data(), y.H_sample_from_a.data(), sizeof(double) * 9) == 0 &&
                      SameBits(x.rre_deg, y.rre_deg) && SameBits(x.rte_m, y.rte_m) && SameBits(x.rmse_m, y.rmse_m) &&
                      SameBits(x.ir_gt, y.ir_gt);
    if (!same) return x.measure;
  }
  return "";
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(pos)), hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

}  // namespace

int main(int argc, char** argv) {
  using namespace mdreg;
  CLI::App app{"mdreg-eval-threads-bench: per-sample times at two thread counts, evaluated in alternating pairs"};
  std::string catalogue_path, config_path, scene;
  int threads_a = 1, threads_b = 2;
  app.add_option("--catalogue", catalogue_path, "catalogue (.h5)")->required();
  app.add_option("--threads-a", threads_a, "first thread count")->capture_default_str();
  app.add_option("--threads-b", threads_b, "second thread count")->capture_default_str();
  app.add_option("--config", config_path, "configuration file (TOML or JSON), as mdreg-eval --config");
  app.add_option("--scene", scene, "only this scene");
  CLI11_PARSE(app, argc, argv);
  try {
    const EvalConfig config = config_path.empty() ? EvalConfig::Defaults() : EvalConfig::FromFile(config_path);
    eval::SetPclConsoleQuiet(true);
    eval::SetOpenCvLogQuiet(true);
    const Catalogue cat = Catalogue::Open(catalogue_path);
    const std::vector<SampleInfo> samples = cat.Samples(scene);
    if (samples.empty()) throw Error(catalogue_path + ": no samples to evaluate");
    Evaluator ea(config, threads_a), eb(config, threads_b);  // checks the thread counts
    std::printf("%zu sample(s) of %s; threads %d and %d, alternating; configuration %s\n", samples.size(),
                catalogue_path.c_str(), threads_a, threads_b, config_path.empty() ? "defaults" : config_path.c_str());
    std::signal(SIGINT, OnSignal);
    std::vector<double> ta, tb, ratio;
    SceneRecord scene_record;
    int status = 0;
    std::printf("%-32s %10s %10s %8s %8s\n", "sample", "a (s)", "b (s)", "a / b", "ETA (s)");
    const auto start = std::chrono::steady_clock::now();
    for (std::size_t i = 0; i < samples.size() && !g_interrupted; ++i) {
      const SampleInfo& info = samples[i];
      if (i == 0 || info.scene != samples[i - 1].scene) {
        ea.ClearCache();
        eb.ClearCache();
        scene_record = cat.LoadScene(info.scene, SceneFrames::kA);
      }
      const SampleRecord sample = cat.LoadSample(info.scene, info.name);
      SampleResult ra, rb;
      // OpenCV's parallelism is process-wide: set for each evaluation, as mdreg-eval sets it.
      auto run_a = [&] {
        eval::SetOpenCvThreads(threads_a);
        ra = ea.Evaluate(scene_record, sample);
      };
      auto run_b = [&] {
        eval::SetOpenCvThreads(threads_b);
        rb = eb.Evaluate(scene_record, sample);
      };
      if (i % 2 == 0) {
        run_a();
        run_b();
      } else {
        run_b();
        run_a();
      }
      const std::string diff = Difference(ra, rb);
      if (!diff.empty()) {
        std::fprintf(stderr, "%s: %s differs between %d and %d threads\n", info.Id().c_str(), diff.c_str(), threads_a,
                     threads_b);
        status = 1;
      }
      ta.push_back(ra.seconds);
      tb.push_back(rb.seconds);
      ratio.push_back(ra.seconds / rb.seconds);
      const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      std::printf("%-32s %10.3f %10.3f %8.2f %8.0f\n", info.Id().c_str(), ra.seconds, rb.seconds, ratio.back(),
                  elapsed / static_cast<double>(i + 1) * static_cast<double>(samples.size() - i - 1));
      std::fflush(stdout);
    }
    double sa = 0, sb = 0;
    for (std::size_t k = 0; k < ta.size(); ++k) {
      sa += ta[k];
      sb += tb[k];
    }
    std::printf("\n%zu pairs%s\n", ta.size(), g_interrupted ? " (interrupted)" : "");
    std::printf("threads %d: median %.3f s, p90 %.3f s, sum %.2f s\n", threads_a, Quantile(ta, 0.5), Quantile(ta, 0.9),
                sa);
    std::printf("threads %d: median %.3f s, p90 %.3f s, sum %.2f s\n", threads_b, Quantile(tb, 0.5), Quantile(tb, 0.9),
                sb);
    std::printf(
        "speed-up: median of per-sample ratios %.3fx (quartiles %.3f-%.3f); ratio of medians %.3fx; of sums "
        "%.3fx\n",
        Quantile(ratio, 0.5), Quantile(ratio, 0.25), Quantile(ratio, 0.75), Quantile(ta, 0.5) / Quantile(tb, 0.5),
        sa / sb);
    std::printf("estimates %s\n", status == 0 ? "identical in every pair" : "DIFFER (see above)");
    return g_interrupted ? 130 : status;
  } catch (const std::exception& e) {
    std::cerr << "mdreg-eval-threads-bench: error: " << e.what() << "\n";
    return 2;
  }
}
