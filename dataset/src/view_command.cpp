// mdreg-dataset view as a library function (mdreg/commands.hpp): plan the poses, refuse before any
// work, render each scene's samples in parallel batches and write them in order.
#include <tbb/task_arena.h>

#include <chrono>

#include "in_order.hpp"
#include "mdreg/catalogue.hpp"
#include "mdreg/commands.hpp"
#include "mdreg/error.hpp"
#include "mdreg/view.hpp"

namespace mdreg {

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

}  // namespace

void ViewConfig::Apply(ViewOptions* options) const {
  ViewPosesOptions& out = options->poses;
  const std::pair<const std::string*, std::vector<double>*> lists[] = {{&yaw, &out.yaw_deg},   {&pitch, &out.pitch_deg},
                                                                       {&roll, &out.roll_deg}, {&tx, &out.tx_m},
                                                                       {&ty, &out.ty_m},       {&tz, &out.tz_m}};
  const char* flags[] = {"--yaw (view.yaw)", "--pitch (view.pitch)", "--roll (view.roll)",
                         "--tx (view.tx)",   "--ty (view.ty)",       "--tz (view.tz)"};
  for (int i = 0; i < 6; ++i)
    if (!lists[i].first->empty()) *lists[i].second = ParseValueList(*lists[i].first, flags[i]);
  out.poses.clear();
  for (const std::string& p : poses) out.poses.push_back(ParseViewPose(p));
  out.random_count = random;
  out.max_angle_deg = max_angle_deg;
  out.max_translation_m = max_translation_m;
  out.random_seed = random_seed;
  options->sample.add_noise = noise == ViewNoise::kKinect;
  options->sample.noise.random_seed = noise_seed;
  options->sample.render = render;
}

void ViewConfig::Check() const {
  ViewOptions options;
  Apply(&options);
  options.poses.Check();
  options.sample.Check();
}

void ViewOptions::Check() const {
  if (threads < 1 || threads > kMaxThreads)
    throw Error("--threads must be >= 1 and <= " + std::to_string(kMaxThreads) + ", got " + std::to_string(threads));
  if (!(lock_timeout_s >= 0 && lock_timeout_s <= 1e6))
    throw Error("--lock-timeout must be within [0, 1e6] s, got " + std::to_string(lock_timeout_s));
  sample.Check();
}

ViewResult View(const std::string& catalogue, const std::vector<std::string>& scene_names, const ViewOptions& options,
                const Progress& progress) {
  options.Check();
  ViewResult result;
  const auto t0 = Clock::now();
  ViewPosesOptions plan = options.poses;
  if (progress) plan.keep_going = [&] { return progress(0, plan.Count()); };
  const std::vector<PlannedPose> poses = PlanViewPoses(plan);
  if (poses.empty()) {  // stopped while drawing: nothing opened, nothing written
    result.completed = false;
    result.seconds = Since(t0);
    return result;
  }
  CatalogueEditor editor(catalogue, options.lock_timeout_s);
  const std::vector<std::string> scenes = scene_names.empty() ? editor.Scenes() : scene_names;
  if (scenes.empty()) throw Error(catalogue + ": no scenes to view (ingest first)");
  // Refuse before rendering anything: a missing or repeated scene, or a sample that exists
  // without replace.
  RefuseRepeatedScenes(scenes);
  for (const std::string& name : scenes) {
    if (!editor.HasScene(name)) throw Error("no scene '" + name + "' in " + catalogue);
    if (options.replace) continue;
    for (const PlannedPose& p : poses)
      if (editor.HasSample(name, ViewSampleName(p.pose)))
        throw Error(catalogue + ": sample " + name + "/" + ViewSampleName(p.pose) +
                    " already exists (use --replace to overwrite it)");
  }
  result.planned = scenes.size() * poses.size();
  result.poses = poses.size();
  tbb::task_arena arena(options.threads);
  for (const std::string& name : scenes) {
    const SceneRecord scene = editor.LoadScene(name);
    if (scene.a.CountValid() == 0) throw Error("scene " + name + ": A has no valid point to view");
    ViewedScene& viewed = result.scenes.emplace_back();
    viewed.name = name;
    viewed.b_origin = scene.b_origin;
    viewed.noise_added = scene.b_origin == "synthesized" && options.sample.add_noise;
    viewed.pivot_z_m = MedianDepth(scene.a);
    // Each sample is deterministic; progress is called from this thread only.
    struct Rendered {
      SampleRecord sample;
      double seconds = 0;
    };
    result.completed = ParallelInOrder(
        arena, poses.size(), static_cast<std::size_t>(options.threads) * 2,
        [&](std::size_t i) {
          const auto ts = Clock::now();
          Rendered r{MakeViewSample(scene, poses[i], viewed.pivot_z_m, options.sample)};
          r.seconds = Since(ts);
          return r;
        },
        [&](Rendered&& r) {
          editor.AddSample(r.sample, options.replace);
          result.samples.push_back(r.sample.Id());
          result.overlaps.push_back(r.sample.overlap);
          result.render_seconds += r.seconds;
          ++viewed.samples;
          return !progress || progress(result.samples.size(), result.planned);
        });
    if (!result.completed) break;
  }
  editor.Commit();  // also when stopped: the completed samples are kept
  result.seconds = Since(t0);
  return result;
}

}  // namespace mdreg
