// mdreg-eval's per-sample step: Register (register.cpp, no ground truth) then Score (score.cpp),
// with frame A's prepared model and what scoring reads of A (SceneScoring) cached per scene name;
// and a stream of them, several at once.
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include <atomic>
#include <chrono>
#include <map>
#include <mutex>

#include "mdreg/error.hpp"
#include "mdreg/eval.hpp"
#include "mdreg/register.hpp"
#include "driver/score_internal.hpp"
#include "mdreg/score.hpp"

namespace mdreg {

struct Evaluator::Impl {
  Registrar registrar;
  tbb::task_arena arena;  // EvaluateInOrder's samples; each enters the registrar's own arena
  std::mutex mutex;
  // Per scene: A's prepared model and what scoring reads of A.
  struct Scene {
    PreparedModel model;
    std::shared_ptr<const SceneScoring> scoring;
  };
  std::map<std::string, Scene> models;
  static RegisterOptions Options(const EvalConfig& config, int threads) {
    RegisterOptions o;
    o.config = config;
    o.threads = threads;
    o.check_intrinsics = false;  // a catalogue's are checked at ingest; results stay as they were
    return o;
  }
  Impl(const EvalConfig& config, int threads) : registrar(Options(config, threads)), arena(threads) {}
  Scene ModelFor(const SceneRecord& scene) {
    {
      std::lock_guard<std::mutex> lock(mutex);
      auto it = models.find(scene.name);
      if (it != models.end()) return it->second;
    }
    Scene m{registrar.PrepareModel(scene.a), SceneScoring::Of(scene.a)};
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
  const Impl::Scene model = impl_->ModelFor(scene);
  SampleResult out = Score(*model.scoring, scene, sample,
                           impl_->registrar.Register(model.model, sample.frame, PairOptionsFor(sample)));
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}
void Evaluator::EvaluateInOrder(const std::function<bool(Job*)>& next, const std::function<bool(SampleResult&&)>& done,
                                int in_flight) {
  using Clock = std::chrono::steady_clock;
  auto since = [](Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); };
  if (in_flight < 1) throw Error("EvaluateInOrder: in_flight must be >= 1, got " + std::to_string(in_flight));
  struct Token {
    Job job;
    Impl::Scene model;
    double model_seconds = 0;  // counted in the sample's seconds, as Evaluate counts it
    SampleResult result;
  };
  using TokenPtr = std::shared_ptr<Token>;
  std::atomic<bool> stop{false};  // set by the last stage, read by the first (they may run at once)
  Impl& impl = *impl_;
  // In order, one at a time: the catalogue's reads, then the scene's model (prepared once, before
  // any of its samples is registered; the cache keeps the latest scene only).
  auto read = [&](tbb::flow_control& fc) -> TokenPtr {
    auto t = std::make_shared<Token>();
    if (stop || !next(&t->job)) {
      fc.stop();
      return nullptr;
    }
    if (!t->job.scene) throw Error("EvaluateInOrder: a job without its scene");
    const auto t0 = Clock::now();
    {
      std::lock_guard<std::mutex> lock(impl.mutex);
      if (!impl.models.count(t->job.scene->name)) impl.models.clear();
    }
    t->model = impl.ModelFor(*t->job.scene);
    t->model_seconds = since(t0);
    return t;
  };
  // Up to in_flight at once: each sample's registration and score.
  auto evaluate = [&](TokenPtr t) {
    const auto t0 = Clock::now();
    const SampleRecord& s = t->job.sample;
    t->result =
        Score(*t->model.scoring, *t->job.scene, s, impl.registrar.Register(t->model.model, s.frame, PairOptionsFor(s)));
    t->result.seconds = t->model_seconds + since(t0);
    t->job = Job();  // the frames, freed before the result waits for its turn
    t->model = Impl::Scene();
    return t;
  };
  // In order, one at a time: the caller's.
  auto deliver = [&](TokenPtr t) {
    if (!done(std::move(t->result))) stop = true;
  };
  impl.arena.execute([&] {
    tbb::parallel_pipeline(static_cast<std::size_t>(in_flight),
                           tbb::make_filter<void, TokenPtr>(tbb::filter_mode::serial_in_order, read) &
                               tbb::make_filter<TokenPtr, TokenPtr>(tbb::filter_mode::parallel, evaluate) &
                               tbb::make_filter<TokenPtr, void>(tbb::filter_mode::serial_in_order, deliver));
  });
}

void Evaluator::ClearCache() {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->models.clear();
}

}  // namespace mdreg
