// mdreg-eval's per-sample step: Register (register.cpp, no ground truth) then Score (score.cpp),
// with frame A's prepared model cached per scene name.
#include <chrono>
#include <map>
#include <mutex>

#include "mdreg/error.hpp"
#include "mdreg/eval.hpp"
#include "mdreg/register.hpp"
#include "mdreg/score.hpp"

namespace mdreg {

struct Evaluator::Impl {
  Registrar registrar;
  std::mutex mutex;
  std::map<std::string, PreparedModel> models;
  static RegisterOptions Options(const EvalConfig& config, int threads) {
    RegisterOptions o;
    o.config = config;
    o.threads = threads;
    o.check_intrinsics = false;  // a catalogue's are checked at ingest; results stay as they were
    return o;
  }
  Impl(const EvalConfig& config, int threads) : registrar(Options(config, threads)) {}
  PreparedModel ModelFor(const SceneRecord& scene) {
    {
      std::lock_guard<std::mutex> lock(mutex);
      auto it = models.find(scene.name);
      if (it != models.end()) return it->second;
    }
    PreparedModel m = registrar.PrepareModel(scene.a);
    std::lock_guard<std::mutex> lock(mutex);
    return models.emplace(scene.name, m).first->second;
  }
};

Evaluator::Evaluator(const EvalConfig& config, int threads) {
  if (threads < 1 || threads > kMaxThreads)
    throw Error("--threads must be in 1.." + std::to_string(kMaxThreads) + ", got " + std::to_string(threads));
  config.Check();
  impl_ = std::make_unique<Impl>(config, threads);
}
Evaluator::~Evaluator() = default;
SampleResult Evaluator::Evaluate(const SceneRecord& scene, const SampleRecord& sample) {
  const auto t0 = std::chrono::steady_clock::now();
  const PreparedModel model = impl_->ModelFor(scene);
  SampleResult out = Score(scene, sample, impl_->registrar.Register(model, sample.frame, PairOptionsFor(sample)));
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}
void Evaluator::ClearCache() {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->models.clear();
}

}  // namespace mdreg
