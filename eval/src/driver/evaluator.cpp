// Per-sample orchestration: the model side (scene A) once per scene, the query side per sample,
// 2D and 3D pipelines and independent descriptors as parallel tasks on an arena of --threads.
// Every task is deterministic and seeded from (base seed, sample id, measure), so results are
// bit-identical for any thread count.
#include <tbb/task_arena.h>
#include <tbb/task_group.h>

#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <mutex>

#include "config_internal.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"

namespace mdreg {

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr int k2dIds[] = {eval::kSift, eval::kSurf, eval::kOrb, eval::kBrisk};
constexpr int k3dIds[] = {eval::kFpfh, eval::kShot352, eval::kShot1344};

struct Model {
  eval::Features2D f2d[4];
  std::string f2d_error[4];
  eval::Derived3D derived;
  eval::MdvPlusOptions mdv_plus;  // with the refinement's ICP scaled to the scene's depth
  std::shared_ptr<const eval::Prepared3D> p3;
  std::string p3_error;
  // When a sample falls back to uniform keypoints (no texture), the model side is prepared the
  // same way on first need, so that both sides' keypoints come from one detector.
  std::mutex uniform_mutex;
  std::shared_ptr<const eval::Prepared3D> p3_uniform;
  double seconds = 0;
};

eval::Estimate Failed(int id, const std::string& reason) {
  eval::Estimate e;
  e.measure_id = id;
  e.ok = false;
  e.reason = reason;
  return e;
}

// Runs f, turning any exception into a failed estimate: a measure never takes the sample down.
template <class F>
eval::Estimate Guarded(int id, F&& f) {
  try {
    eval::Estimate e = f();
    e.measure_id = id;
    return e;
  } catch (const std::exception& ex) {
    return Failed(id, ex.what());
  }
}

}  // namespace

struct Evaluator::Impl {
  EvalConfig config;
  const EvalConfig::Impl& c;
  tbb::task_arena arena;
  std::mutex mutex;
  std::map<std::string, std::shared_ptr<Model>> models;
  Impl(const EvalConfig& cfg, int threads) : config(cfg), c(config.impl()), arena(threads) {}

  std::shared_ptr<Model> ModelFor(const SceneRecord& scene);
  SampleResult Evaluate(const SceneRecord& scene, const SampleRecord& sample);
};

std::shared_ptr<Model> Evaluator::Impl::ModelFor(const SceneRecord& scene) {
  {
    std::lock_guard<std::mutex> lock(mutex);
    auto it = models.find(scene.name);
    if (it != models.end()) return it->second;
  }
  auto m = std::make_shared<Model>();
  const auto t0 = Clock::now();
  m->mdv_plus = c.mdv_plus;
  m->mdv_plus.icp = IcpOptionsForDepth(scene.a, c.mdv_plus.icp);
  const cv::Mat rgb = eval::RgbMat(scene.a);
  tbb::task_group g;
  for (int i = 0; i < 4; ++i)
    g.run([&, i] {
      try {
        m->f2d[i] = eval::ComputeFeatures2D(k2dIds[i], rgb, cv::Mat(), c.features2d);
      } catch (const std::exception& e) {
        m->f2d_error[i] = e.what();
      }
    });
  g.run([&] {
    try {
      m->derived = eval::DeriveParameters3D(scene.a, c.features3d, c.ransac3d);
      if (m->derived.median_depth_m > c.run.refine_max_depth_m) m->mdv_plus.refine = false;
      m->p3 = eval::Prepare3D(scene.a, c.features3d, m->derived, {eval::kFpfh, eval::kShot352, eval::kShot1344});
    } catch (const std::exception& e) {
      m->p3_error = e.what();
    }
  });
  g.wait();
  m->seconds = Since(t0);
  std::lock_guard<std::mutex> lock(mutex);
  models[scene.name] = m;
  return m;
}

SampleResult Evaluator::Impl::Evaluate(const SceneRecord& scene, const SampleRecord& sample) {
  const auto t0 = Clock::now();
  const std::vector<int> selected = SelectedMeasures(c.run);
  SampleResult out;
  out.scene = sample.scene;
  out.sample = sample.name;
  out.gt = sample.gt;
  out.rotation_deg = sample.rotation_deg;
  out.reference_angle_deg = sample.reference_angle_deg;
  const std::string id = sample.Id();
  // Only what the selected measures need: fused measures need every single estimate, MD2dR every
  // 2D descriptor, and every 3D measure the prepared cloud.
  bool want[eval::kMeasureCount] = {};
  for (int mid : selected) want[mid] = true;
  const bool fused = want[eval::kMdv] || want[eval::kMdvPlus];
  if (fused) std::fill(want, want + eval::kMdv, true);
  if (want[eval::kMd2dR]) std::fill(want, want + 4, true);
  const bool need3d = want[eval::kFpfh] || want[eval::kShot352] || want[eval::kShot1344] || want[eval::kMd3dR] ||
                      want[eval::kMd3dUR];
  if (want[eval::kMd3dR] || want[eval::kMd3dUR]) want[eval::kFpfh] = want[eval::kShot352] = want[eval::kShot1344] = true;
  std::vector<eval::Estimate> est(eval::kMeasureCount);
  for (int i = 0; i < eval::kMeasureCount; ++i) est[i] = Failed(i, "not run");

  arena.execute([&] {
    std::shared_ptr<Model> model = ModelFor(scene);
    eval::Features2D f2d[4];
    std::string f2d_error[4];
    // Each descriptor is matched once; the 2D measures, MD2dR and MDv+'s votes fit these matches.
    std::vector<eval::Correspondence> m2[4];
    std::shared_ptr<const eval::Prepared3D> p3;
    std::string p3_error;
    cv::Mat mask;
    if (!sample.image_mask.empty()) {
      cv::Mat(sample.frame.height, sample.frame.width, CV_8UC1, const_cast<std::uint8_t*>(sample.image_mask.data()))
          .convertTo(mask, CV_8UC1, 255.0);
    }
    const cv::Mat rgb = eval::RgbMat(sample.frame);
    auto ransac2d = [&](int measure) {
      eval::Ransac2DOptions o = c.ransac2d;
      o.random_seed = DeriveSeed(c.run.random_seed, id, measure);
      return o;
    };
    auto ransac3d = [&](int measure) {
      eval::Ransac3DOptions o = c.ransac3d;
      o.random_seed = DeriveSeed(c.run.random_seed, id, measure);
      return o;
    };
    tbb::task_group g;
    // 2D: features, matches and fit per descriptor; MD2dR once all four exist.
    for (int i = 0; i < 4; ++i)
      g.run([&, i] {
        const int mid = k2dIds[i];
        if (!want[mid]) return;
        try {
          f2d[i] = eval::ComputeFeatures2D(mid, rgb, mask, c.features2d);
          if (model->f2d_error[i].empty()) {
            const auto tm = Clock::now();
            m2[i] = eval::MatchFeatures2D(model->f2d[i], f2d[i], c.match2d);
            est[mid].details["match_seconds"] = Since(tm);
          }
        } catch (const std::exception& e) {
          f2d_error[i] = e.what();
        }
        if (!model->f2d_error[i].empty()) est[mid] = Failed(mid, "model features: " + model->f2d_error[i]);
        else if (!f2d_error[i].empty()) est[mid] = Failed(mid, "sample features or matching: " + f2d_error[i]);
        else {
          const double match_seconds = est[mid].details["match_seconds"].get<double>();
          est[mid] = Guarded(mid, [&] { return eval::FitDescriptor2D(mid, model->f2d[i], f2d[i], m2[i], ransac2d(mid)); });
          est[mid].details["match_seconds"] = match_seconds;
          est[mid].seconds += f2d[i].seconds + match_seconds;
        }
      });
    // 3D: one prepared cloud (shared keypoints, three descriptors), then the five rigid fits.
    if (need3d) g.run([&] {
      try {
        if (!model->p3) throw Error("model side: " + model->p3_error);
        p3 = eval::Prepare3D(sample.frame, c.features3d, model->derived, {eval::kFpfh, eval::kShot352, eval::kShot1344});
      } catch (const std::exception& e) {
        p3_error = e.what();
      }
    });
    g.wait();

    std::vector<eval::Correspondence> m3[3];
    std::string match_error[3];  // declared here: the fit tasks outlive the block below
    const eval::Prepared3DInfo info = p3 ? eval::Info(*p3) : eval::Prepared3DInfo{};  // outlives the tasks
    std::shared_ptr<const eval::Prepared3D> model3 = model->p3;
    if (p3 && model3 && !info.keypoint_detector.empty() &&
        info.keypoint_detector != eval::Info(*model3).keypoint_detector) {
      std::lock_guard<std::mutex> lock(model->uniform_mutex);
      if (!model->p3_uniform) {
        eval::Features3DOptions o = c.features3d;
        o.keypoints = info.keypoint_detector;
        model->p3_uniform = eval::Prepare3D(scene.a, o, model->derived, {eval::kFpfh, eval::kShot352, eval::kShot1344});
      }
      model3 = model->p3_uniform;
    }
    if (p3) {
      // Matching first (the uniqueness filter looks across the three sets), then the fits.
      for (int i = 0; i < 3; ++i)
        g.run([&, i] {
          try {
            m3[i] = eval::MatchFeatures3D(*model3, *p3, k3dIds[i], c.match3d);
          } catch (const std::exception& e) {
            match_error[i] = e.what();
          }
        });
      g.wait();
      if (c.match3d.uniqueness) {
        std::vector<std::vector<eval::Correspondence>> sets(m3, m3 + 3);
        eval::UniquenessFilter3D(&sets);
        for (int i = 0; i < 3; ++i) m3[i] = std::move(sets[i]);
      }
      for (int i = 0; i < 3; ++i)
        g.run([&, i] {
          const int mid = k3dIds[i];
          est[mid] = Guarded(mid, [&] {
            if (!match_error[i].empty()) throw Error(match_error[i]);
            const auto tm = Clock::now();
            eval::Estimate e = eval::EstimateRigid3D(*model3, *p3, m3[i], ransac3d(mid), model->derived);
            e.seconds = Since(tm);  // the fit (matching ran above, for all three at once)
            return e;
          });
          const std::string name = eval::MeasureName(mid);
          if (info.seconds.contains(name) && info.seconds[name].is_number())
            est[mid].seconds += info.seconds[name].get<double>();
        });
    } else {
      for (int mid : k3dIds) est[mid] = Failed(mid, "sample 3D features: " + p3_error);
    }
    // The descriptors whose features and matches exist, for MD2dR (here and in MDv+'s votes).
    std::vector<const eval::Features2D*> md2dr_a, md2dr_b;
    std::vector<std::vector<eval::Correspondence>> md2dr_matches;
    for (int i = 0; i < 4; ++i)
      if (want[k2dIds[i]] && model->f2d_error[i].empty() && f2d_error[i].empty()) {
        md2dr_a.push_back(&model->f2d[i]);
        md2dr_b.push_back(&f2d[i]);
        md2dr_matches.push_back(m2[i]);
      }
    if (want[eval::kMd2dR]) g.run([&] {
      est[eval::kMd2dR] =
          md2dr_a.empty() ? Failed(eval::kMd2dR, "no 2D descriptor has features")
                          : Guarded(eval::kMd2dR, [&] {
                              return eval::FitMd2dR(md2dr_a, md2dr_b, md2dr_matches, ransac2d(eval::kMd2dR));
                            });
    });
    g.wait();
    if (p3) {
      g.run([&] {
        est[eval::kMd3dR] = Guarded(eval::kMd3dR, [&] {
          const auto tm = Clock::now();
          const auto input = eval::Interleave3D({m3[0], m3[1], m3[2]});
          eval::Estimate e = eval::EstimateRigid3D(*model3, *p3, input, ransac3d(eval::kMd3dR), model->derived);
          e.seconds = Since(tm);
          return e;
        });
      });
      g.run([&] {
        est[eval::kMd3dUR] = Guarded(eval::kMd3dUR, [&] {
          const auto tm = Clock::now();
          auto input = eval::Intersect3D(m3[0], m3[1]);
          if (c.run.md3dur_with_shot1344) input = eval::Intersect3D(input, m3[2]);
          eval::Estimate e = eval::EstimateRigid3D(*model3, *p3, input, ransac3d(eval::kMd3dUR), model->derived);
          e.seconds = Since(tm);
          return e;
        });
      });
      g.wait();
    } else {
      est[eval::kMd3dR] = Failed(eval::kMd3dR, "sample 3D features: " + p3_error);
      est[eval::kMd3dUR] = Failed(eval::kMd3dUR, "sample 3D features: " + p3_error);
    }
    const std::vector<eval::Estimate> votes(est.begin(), est.begin() + eval::kMdv);
    // MDv+'s 2D votes: the same matches fitted with its own 2D model (see run.mdv_plus_model2d).
    std::vector<eval::Estimate> votes_plus = votes;
    const std::string model2d_plus = c.run.mdv_plus_model2d == "same" ? c.ransac2d.model : c.run.mdv_plus_model2d;
    if (want[eval::kMdvPlus] && model2d_plus != c.ransac2d.model) {
      auto plus_options = [&](int measure) {
        eval::Ransac2DOptions o = ransac2d(measure);
        o.model = model2d_plus;
        if (o.model == "similarity" && o.method != "lmeds") o.method = "ransac";  // no USAC variant for it
        return o;
      };
      for (int i = 0; i < 4; ++i) {
        const int mid = k2dIds[i];
        if (!model->f2d_error[i].empty() || !f2d_error[i].empty()) continue;
        g.run([&, i, mid] {
          votes_plus[mid] =
              Guarded(mid, [&] { return eval::FitDescriptor2D(mid, model->f2d[i], f2d[i], m2[i], plus_options(mid)); });
        });
      }
      if (!md2dr_a.empty())
        votes_plus[eval::kMd2dR] = Guarded(
            eval::kMd2dR, [&] { return eval::FitMd2dR(md2dr_a, md2dr_b, md2dr_matches, plus_options(eval::kMd2dR)); });
      g.wait();
    }
    if (want[eval::kMdv]) g.run([&] {
      const auto tm = Clock::now();
      try {
        est[eval::kMdv] = eval::MultiDescriptorVote(votes, c.vote).estimate;
      } catch (const std::exception& e) {
        est[eval::kMdv] = Failed(eval::kMdv, e.what());
      }
      est[eval::kMdv].measure_id = eval::kMdv;
      est[eval::kMdv].seconds = Since(tm);
    });
    if (want[eval::kMdvPlus]) g.run([&] {
      const auto tm = Clock::now();
      try {
        est[eval::kMdvPlus] = eval::MdvPlus(votes_plus, scene.a, sample.frame, model->mdv_plus).estimate;
        est[eval::kMdvPlus].details["model2d_votes"] = model2d_plus;
        if (!model->mdv_plus.refine && c.mdv_plus.refine)
          est[eval::kMdvPlus].details["refinement"]["reason"] =
              "skipped: median depth " + std::to_string(model->derived.median_depth_m) + " m > run.refine_max_depth_m";
      } catch (const std::exception& e) {
        est[eval::kMdvPlus] = Failed(eval::kMdvPlus, e.what());
      }
      est[eval::kMdvPlus].measure_id = eval::kMdvPlus;
      est[eval::kMdvPlus].seconds = Since(tm);
    });
    g.wait();
    if (p3) {
      est[eval::kFpfh].details["prepare3d"] = info.seconds;
      est[eval::kFpfh].details["keypoint_detector"] = info.keypoint_detector;
    }
    est[eval::kFpfh].details["derived3d"] = model->derived.ToJson();
  });

  for (int mid : selected) {
    const eval::Estimate& e = est[mid];
    MeasureResult r;
    r.measure_id = mid;
    r.measure = eval::MeasureName(mid);
    r.ok = e.ok && std::isfinite(e.rotation_deg);
    r.reason = r.ok ? "" : (e.reason.empty() ? "no rotation" : e.reason);
    r.computed_rotation_deg = r.ok ? e.rotation_deg : kNaN;
    r.error_deg = r.ok ? WrapDeg(e.rotation_deg - sample.reference_angle_deg) : kNaN;
    r.abs_error_deg = std::abs(r.error_deg);
    r.correspondences = e.correspondences;
    r.inliers = e.inliers;
    r.inlier_rate = e.inlier_rate;
    r.iterations = e.iterations;
    r.seconds = e.seconds;
    const eval::Modality modality = eval::MeasureModality(mid);
    r.T_sample_from_a = modality == eval::Modality::k2D ? Eigen::Matrix4d::Constant(kNaN) : e.T_sample_from_a;
    r.H_sample_from_a = modality == eval::Modality::k2D ? e.H_sample_from_a : Eigen::Matrix3d::Constant(kNaN);
    if (!r.ok) {
      r.T_sample_from_a.setConstant(kNaN);
      r.H_sample_from_a.setConstant(kNaN);
    }
    r.details = e.details;
    r.details["keypoints_a"] = e.keypoints_a;
    r.details["keypoints_b"] = e.keypoints_b;
    r.details["residual_rms"] = std::isfinite(e.residual_rms) ? Json(e.residual_rms) : Json(nullptr);
    r.details["inlier_spread"] = std::isfinite(e.inlier_spread) ? Json(e.inlier_spread) : Json(nullptr);
    r.details["random_seed"] = DeriveSeed(c.run.random_seed, id, mid);
    out.measures.push_back(std::move(r));
  }
  out.seconds = Since(t0);
  return out;
}

Evaluator::Evaluator(const EvalConfig& config, int threads) {
  if (threads < 1) throw Error("--threads must be >= 1, got " + std::to_string(threads));
  config.Check();
  impl_ = std::make_unique<Impl>(config, threads);
}
Evaluator::~Evaluator() = default;
SampleResult Evaluator::Evaluate(const SceneRecord& scene, const SampleRecord& sample) { return impl_->Evaluate(scene, sample); }
void Evaluator::ClearCache() {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->models.clear();
}

}  // namespace mdreg
