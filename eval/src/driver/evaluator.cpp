// Per-sample orchestration as loops over the registered measures: the model side (scene A) once
// per scene, then per sample each descriptor's features, matches and fit (2D and 3D as parallel
// tasks on an arena of --threads), the combinations, and the votes. Every task is deterministic
// and seeded from (base seed, sample id, measure id), so results are bit-identical for any
// thread count.
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>
#include <tbb/task_group.h>

#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <mutex>
#include <set>

#include "config_internal.hpp"
#include "measures/builtin.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"
#include "features3d/ground_truth.hpp"
#include "metrics/metrics.hpp"

namespace mdreg {

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// The combinations' inputs, as the report defines them: the built-in descriptors of a modality.
constexpr int kBuiltin2D[] = {eval::kSift, eval::kSurf, eval::kOrb, eval::kBrisk};
constexpr int kBuiltin3D[] = {eval::kFpfh, eval::kShot352, eval::kShot1344};

struct Slot2D {
  int id = -1;
  std::shared_ptr<const Descriptor2D> descriptor;
};

// What a descriptor gave on one side: features or why not.
struct Side2D {
  eval::Features2D features;
  std::string error;
};

struct Model {
  std::map<int, Side2D> f2d;            // by measure id, every wanted 2D descriptor
  std::vector<Eigen::Vector3d> points;  // A's valid points, for the true RMSE (metrics)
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

bool Contains(const std::set<int>& s, int id) { return s.count(id) > 0; }

// Ground-truth inlier ratios of a measure's correspondences (eval/METRICS.md "ir_gt"):
// 2D: A's keypoint lifted with A's depth, moved by T_gt and projected into the sample; its
// distance (px) to the matched sample keypoint. A keypoint without depth has no checkable error
// and counts as wrong (infinite error). 3D: |T_gt a - b| (m) of the matched keypoints.
constexpr double kIrThreshold2DPx = 3.0;
constexpr double kIrThreshold3DM = 0.1;
constexpr double kMmaThresholdsPx[] = {1, 3, 5, 10};
std::vector<double> GtErrors2D(const std::vector<cv::Point2f>& pa, const std::vector<cv::Point2f>& pb, const Frame& a,
                               const Intrinsics& kb, const Eigen::Matrix4d& T_gt) {
  std::vector<double> err;
  err.reserve(pa.size());
  for (std::size_t i = 0; i < pa.size(); ++i) {
    const Eigen::Vector3d x = eval::LiftPixel(a, pa[i]);
    const Eigen::Vector3d q = T_gt.topLeftCorner<3, 3>() * x + T_gt.topRightCorner<3, 1>();
    if (!q.allFinite() || !(q.z() > 0)) {
      err.push_back(std::numeric_limits<double>::infinity());
      continue;
    }
    err.push_back(std::hypot(kb.fx * q.x() / q.z() + kb.cx - pb[i].x, kb.fy * q.y() / q.z() + kb.cy - pb[i].y));
  }
  return err;
}
// ir_gt at 3 px and the MMA fractions at 1, 3, 5, 10 px, into the estimate's details.
void ScoreMatches2D(eval::Estimate* e, const std::vector<cv::Point2f>& pa, const std::vector<cv::Point2f>& pb,
                    const Frame& a, const Frame& b, const Eigen::Matrix4d& T_gt) {
  if (!T_gt.allFinite() || pa.empty()) return;
  const std::vector<double> err = GtErrors2D(pa, pb, a, b.intrinsics, T_gt);
  Json mma = Json::object();
  for (double t : kMmaThresholdsPx) mma[std::to_string(static_cast<int>(t))] = eval::FractionWithin(err, t);
  e->details["gt_match_fraction_px"] = mma;
  e->details["ir_gt"] = eval::FractionWithin(err, kIrThreshold2DPx);
}
void ScoreMatches3D(eval::Estimate* e, const std::vector<Eigen::Vector3f>& ka, const std::vector<Eigen::Vector3f>& kb,
                    const std::vector<eval::Correspondence>& input, const Eigen::Matrix4d& T_gt) {
  if (!T_gt.allFinite() || input.empty()) return;
  std::vector<double> err;
  for (const eval::Correspondence& c : input) {
    if (c.a < 0 || c.b < 0 || c.a >= static_cast<int>(ka.size()) || c.b >= static_cast<int>(kb.size())) continue;
    const Eigen::Vector3d p = T_gt.topLeftCorner<3, 3>() * ka[c.a].cast<double>() + T_gt.topRightCorner<3, 1>();
    err.push_back((p - kb[c.b].cast<double>()).norm());
  }
  e->details["ir_gt"] = eval::FractionWithin(err, kIrThreshold3DM);
}
// The matches as geometry for MDv+'s feature refinement (estimate.hpp FeatureEvidence): 2D: A's
// keypoint lifted with A's depth (pairs without depth left out) and the sample pixel; 3D: both
// keypoints' positions.
std::shared_ptr<const eval::FeatureEvidence> Evidence2D(const Frame& a, const Frame& b,
                                                        const std::vector<cv::Point2f>& pa,
                                                        const std::vector<cv::Point2f>& pb) {
  auto e = std::make_shared<eval::FeatureEvidence>();
  for (std::size_t i = 0; i < pa.size() && i < pb.size(); ++i) {
    const Eigen::Vector3d x = eval::LiftPixel(a, pa[i]);
    if (!x.allFinite()) continue;
    e->a_m.push_back(x);
    e->b_px.emplace_back(pb[i].x, pb[i].y);
    e->b_m.push_back(eval::LiftPixel(b, pb[i]));
  }
  return e;
}
std::shared_ptr<const eval::FeatureEvidence> Evidence3D(const std::vector<Eigen::Vector3f>& ka,
                                                        const std::vector<Eigen::Vector3f>& kb,
                                                        const std::vector<eval::Correspondence>& m) {
  auto e = std::make_shared<eval::FeatureEvidence>();
  for (const eval::Correspondence& c : m) {
    if (c.a < 0 || c.b < 0 || c.a >= static_cast<int>(ka.size()) || c.b >= static_cast<int>(kb.size())) continue;
    e->a_m.push_back(ka[c.a].cast<double>());
    e->b_m.push_back(kb[c.b].cast<double>());
  }
  return e;
}
void MatchedPixels(const eval::Features2D& a, const eval::Features2D& b, const std::vector<eval::Correspondence>& m,
                   std::vector<cv::Point2f>* pa, std::vector<cv::Point2f>* pb) {
  for (const eval::Correspondence& c : m) {
    pa->push_back(a.keypoints[c.a].pt);
    pb->push_back(b.keypoints[c.b].pt);
  }
}

}  // namespace

struct Evaluator::Impl {
  EvalConfig config;
  const EvalConfig::Impl& c;
  tbb::task_arena arena;
  std::vector<MeasureInfo> measures;       // the registry when this evaluator was made
  std::vector<Slot2D> d2;                  // wanted 2D descriptors, id order
  std::vector<eval::Descriptor3DSlot> d3;  // wanted 3D descriptors, id order
  std::vector<int> selected;               // reported, id order
  std::set<int> wanted;                    // computed: selected plus what they need
  std::set<int> excluded;                  // from the votes (run.fusion_exclude)
  std::mutex mutex;
  std::map<std::string, std::shared_ptr<Model>> models;

  Impl(const EvalConfig& cfg, int threads);
  std::shared_ptr<Model> ModelFor(const SceneRecord& scene);
  SampleResult Evaluate(const SceneRecord& scene, const SampleRecord& sample);
  const MeasureInfo& Info(int id) const {
    for (const MeasureInfo& m : measures)
      if (m.id == id) return m;
    throw Error("measure id " + std::to_string(id) + " is not registered");
  }
};

Evaluator::Impl::Impl(const EvalConfig& cfg, int threads)
    : config(cfg), c(config.impl()), arena(threads), measures(RegisteredMeasures()) {
  selected = SelectedMeasures(c.run);
  for (int id : ParseMeasureList(c.run.fusion_exclude, "run.fusion_exclude", /*allow_empty=*/true)) excluded.insert(id);
  for (int id : excluded)
    if (Info(id).kind != MeasureKind::kDescriptor && Info(id).kind != MeasureKind::kCombination)
      throw Error("run.fusion_exclude: " + Info(id).name + " does not vote (only descriptors and combinations do)");
  // Only what the selected measures need: fused measures need every voting estimate (every
  // built-in, as the report; a plugin when it is selected, so that registering one elsewhere in
  // the process changes no vote), MD2dR the built-in 2D descriptors, MD3dR and MD3dUR the 3D ones.
  wanted.insert(selected.begin(), selected.end());
  if (Contains(wanted, eval::kMdv) || Contains(wanted, eval::kMdvPlus))
    for (const MeasureInfo& m : measures)
      if (m.builtin && m.kind != MeasureKind::kFusion && !Contains(excluded, m.id)) wanted.insert(m.id);
  if (Contains(wanted, eval::kMd2dR)) wanted.insert(std::begin(kBuiltin2D), std::end(kBuiltin2D));
  if (Contains(wanted, eval::kMd3dR) || Contains(wanted, eval::kMd3dUR))
    wanted.insert(std::begin(kBuiltin3D), std::end(kBuiltin3D));
  bool need3d = false;
  for (int id : wanted) need3d |= Info(id).modality == Modality::k3D;
  // The three built-in 3D descriptors are computed together whenever any 3D measure is (the
  // uniqueness filter looks across them); a plugin only when it is wanted.
  if (need3d) wanted.insert(std::begin(kBuiltin3D), std::end(kBuiltin3D));
  for (const MeasureInfo& m : measures) {
    if (m.kind != MeasureKind::kDescriptor || !Contains(wanted, m.id)) continue;
    if (m.modality == Modality::k2D)
      d2.push_back({m.id, m.make2d(config)});
    else
      d3.push_back(eval::Slot3D(m, config));
  }
}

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
  for (std::size_t i = 0; i < scene.a.Pixels(); ++i)
    if (scene.a.IsValid(i)) m->points.emplace_back(scene.a.xyz[3 * i], scene.a.xyz[3 * i + 1], scene.a.xyz[3 * i + 2]);
  const cv::Mat rgb = eval::RgbMat(scene.a);
  for (const Slot2D& s : d2) m->f2d[s.id];  // every entry exists before the tasks write them
  tbb::task_group g;
  for (const Slot2D& s : d2)
    g.run([&, s] {
      Side2D& side = m->f2d.at(s.id);
      try {
        side.features = eval::ComputeFeatures2D(*s.descriptor, rgb, cv::Mat(), c.features2d);
      } catch (const std::exception& e) {
        side.error = e.what();
      }
    });
  g.run([&] {
    try {
      m->derived = eval::DeriveParameters3D(scene.a, c.features3d, c.ransac3d);
      if (m->derived.median_depth_m > c.run.refine_max_depth_m) m->mdv_plus.refine = false;
      if (!d3.empty()) m->p3 = eval::Prepare3D(scene.a, c.features3d, m->derived, d3);
    } catch (const std::exception& e) {
      m->p3_error = e.what();
    }
  });
  g.wait();
  if (m->mdv_plus.feature_inlier_m == 0) m->mdv_plus.feature_inlier_m = m->derived.ransac_threshold_m;
  m->seconds = Since(t0);
  std::lock_guard<std::mutex> lock(mutex);
  models[scene.name] = m;
  return m;
}

SampleResult Evaluator::Impl::Evaluate(const SceneRecord& scene, const SampleRecord& sample) {
  const auto t0 = Clock::now();
  SampleResult out;
  out.scene = sample.scene;
  out.sample = sample.name;
  out.gt = sample.gt;
  out.rotation_deg = sample.rotation_deg;
  out.reference_angle_deg = sample.reference_angle_deg;
  out.kind = sample.kind;
  out.overlap = sample.overlap;
  const Eigen::Matrix4d& T_gt = sample.T_sample_from_a;
  out.view_angle_deg = T_gt.allFinite() ? RotationMagnitudeDeg(T_gt) : kNaN;
  out.gt_translation_m = T_gt.allFinite() ? T_gt.topRightCorner<3, 1>().norm() : kNaN;
  // A 6-DoF change of viewpoint: every measure's estimate is its pose, and the votes run on SE(3).
  // In-plane samples keep the report's homography headline and its 1-D votes.
  const bool six_dof = !IsInPlane(sample.kind);
  // The matches as geometry, only for MDv+'s feature refinement (mdv_plus.refine_features).
  const bool evidence = six_dof && c.mdv_plus.refine_features && Contains(wanted, eval::kMdvPlus);
  const std::string id = sample.Id();
  // One estimate per registered measure, "not run" until its task writes it.
  std::map<int, eval::Estimate> est;
  for (const MeasureInfo& m : measures) est[m.id] = Failed(m.id, "not run");

  arena.execute([&] {
    std::shared_ptr<Model> model = ModelFor(scene);
    // Each descriptor is matched once; its measure, MD2dR and MDv+'s votes fit these matches.
    std::map<int, Side2D> f2d;
    std::map<int, std::vector<eval::Correspondence>> m2;
    for (const Slot2D& s : d2) {
      f2d[s.id];
      m2[s.id];
    }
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
    auto pose2d = [&](int measure) {
      eval::Pose2DOptions o = c.pose2d;
      o.random_seed = DeriveSeed(c.run.random_seed, id, measure) ^ 0x9e3779b97f4a7c15ULL;  // not the 2D fit's draws
      return o;
    };
    // The pose of a 2D measure's matches; on view samples it is the estimate, on rotation samples
    // it rides along the homography (T_sample_from_a, has_pose, details.pose).
    auto with_pose = [&](int mid, eval::Estimate e, const std::vector<cv::Point2f>& pa,
                         const std::vector<cv::Point2f>& pb) {
      eval::Estimate p =
          eval::EstimatePose2D(pa, pb, scene.a, sample.frame, pose2d(mid), model->derived.ransac_threshold_m);
      Json pose = {{"ok", p.ok},
                   {"reason", p.reason},
                   {"correspondences", p.correspondences},
                   {"inliers", p.inliers},
                   {"residual_rms", p.residual_rms},
                   {"seconds", p.seconds},
                   {"details", p.details}};
      if (six_dof) {
        if (evidence) p.evidence = Evidence2D(scene.a, sample.frame, pa, pb);
        p.measure_id = mid;
        p.keypoints_a = e.keypoints_a;
        p.keypoints_b = e.keypoints_b;
        for (const char* k : {"matches", "features_seconds_b", "pairs_per_descriptor"})
          if (e.details.contains(k)) p.details[k] = e.details[k];
        p.seconds += e.seconds;
        if (!p.ok && e.keypoints_a == 0) p.reason = "no keypoints in the model image; " + p.reason;
        if (!p.ok && e.keypoints_b == 0) p.reason = "no keypoints in the sample image; " + p.reason;
        return p;
      }
      e.has_pose = p.has_pose;
      e.T_sample_from_a = p.T_sample_from_a;
      e.translation_sigma_m = p.translation_sigma_m;
      e.details["pose"] = pose;
      e.seconds += p.seconds;
      return e;
    };
    auto ransac3d = [&](int measure) {
      eval::Ransac3DOptions o = c.ransac3d;
      o.random_seed = DeriveSeed(c.run.random_seed, id, measure);
      return o;
    };
    // A 2D descriptor whose features exist on both sides.
    auto usable2d = [&](int mid) { return model->f2d.at(mid).error.empty() && f2d.at(mid).error.empty(); };
    tbb::task_group g;
    // 2D: features, matches and fit per descriptor.
    for (const Slot2D& s : d2)
      g.run([&, s] {
        const int mid = s.id;
        const Side2D& a = model->f2d.at(mid);
        Side2D& b = f2d.at(mid);
        double match_seconds = 0;
        try {
          b.features = eval::ComputeFeatures2D(*s.descriptor, rgb, mask, c.features2d);
          if (a.error.empty()) {
            const auto tm = Clock::now();
            m2.at(mid) = eval::MatchFeatures2D(a.features, b.features, c.match2d);
            match_seconds = Since(tm);
          }
        } catch (const std::exception& e) {
          b.error = e.what();
        }
        eval::Estimate& e = est.at(mid);
        if (!a.error.empty())
          e = Failed(mid, "model features: " + a.error);
        else if (!b.error.empty())
          e = Failed(mid, "sample features or matching: " + b.error);
        else {
          std::vector<cv::Point2f> pa, pb;
          MatchedPixels(a.features, b.features, m2.at(mid), &pa, &pb);
          e = Guarded(mid, [&] {
            eval::Estimate fit = six_dof
                                     ? eval::Estimate{}
                                     : eval::FitDescriptor2D(mid, a.features, b.features, m2.at(mid), ransac2d(mid));
            if (six_dof) {
              fit.keypoints_a = a.features.keypoints.size();
              fit.keypoints_b = b.features.keypoints.size();
              fit.details["matches"] = m2.at(mid).size();
            }
            return with_pose(mid, fit, pa, pb);
          });
          ScoreMatches2D(&e, pa, pb, scene.a, sample.frame, T_gt);
          e.details["match_seconds"] = match_seconds;
          e.seconds += b.features.seconds + match_seconds;
        }
      });
    // MDv+'s ICP target (the sample frame) depends on nothing the measures compute: prepared here,
    // beside the features, rather than after the votes. Should it fail, MDv+ prepares it itself
    // and reports why.
    // Its time counts in MDv+'s seconds.
    std::shared_ptr<const IcpTarget> icp_target;
    double icp_target_seconds = 0;
    if (Contains(wanted, eval::kMdvPlus) && model->mdv_plus.refine)
      g.run([&] {
        const auto tp = Clock::now();
        try {
          icp_target = PrepareIcpTarget(sample.frame, model->mdv_plus.icp);
        } catch (const std::exception&) {
          icp_target.reset();
        }
        icp_target_seconds = Since(tp);
      });
    // 3D: one prepared cloud (shared keypoints, every wanted descriptor), then the rigid fits.
    if (!d3.empty())
      g.run([&] {
        try {
          if (!model->p3) throw Error("model side: " + model->p3_error);
          p3 = eval::Prepare3D(sample.frame, c.features3d, model->derived, d3);
        } catch (const std::exception& e) {
          p3_error = e.what();
        }
      });
    g.wait();

    std::map<int, std::vector<eval::Correspondence>> m3;
    std::map<int, std::string> match_error;  // declared here: the fit tasks outlive the block below
    for (const auto& s : d3) {
      m3[s.measure_id];
      match_error[s.measure_id];
    }
    const eval::Prepared3DInfo info = p3 ? eval::Info(*p3) : eval::Prepared3DInfo{};  // outlives the tasks
    std::vector<Eigen::Vector3f> keypoints_a, keypoints_b;                            // for ir_gt
    std::shared_ptr<const eval::Prepared3D> model3 = model->p3;
    if (p3 && model3 && !info.keypoint_detector.empty() &&
        info.keypoint_detector != eval::Info(*model3).keypoint_detector) {
      std::lock_guard<std::mutex> lock(model->uniform_mutex);
      if (!model->p3_uniform) {
        eval::Features3DOptions o = c.features3d;
        o.keypoints = eval::ParseEnum<eval::Keypoints3D>(info.keypoint_detector, "keypoint detector");
        model->p3_uniform = eval::Prepare3D(scene.a, o, model->derived, d3);
      }
      model3 = model->p3_uniform;
    }
    if (p3) {
      keypoints_a = eval::KeypointPositions(*model3);
      keypoints_b = eval::KeypointPositions(*p3);
      // Matching first (the uniqueness filter looks across the built-in sets), then the fits.
      for (const auto& s : d3)
        g.run([&, mid = s.measure_id] {
          try {
            m3.at(mid) = eval::MatchFeatures3D(*model3, *p3, mid, c.match3d);
          } catch (const std::exception& e) {
            match_error.at(mid) = e.what();
          }
        });
      g.wait();
      if (c.match3d.uniqueness) {
        std::vector<std::vector<eval::Correspondence>> sets;
        for (int mid : kBuiltin3D) sets.push_back(m3.at(mid));
        eval::UniquenessFilter3D(&sets);
        for (std::size_t i = 0; i < sets.size(); ++i) m3.at(kBuiltin3D[i]) = std::move(sets[i]);
      }
      for (const auto& s : d3)
        g.run([&, mid = s.measure_id, name = s.name] {
          eval::Estimate& e = est.at(mid);
          e = Guarded(mid, [&] {
            if (!match_error.at(mid).empty()) throw Error(match_error.at(mid));
            const auto tm = Clock::now();
            eval::Estimate r = eval::EstimateRigid3D(*model3, *p3, m3.at(mid), ransac3d(mid), model->derived);
            r.seconds = Since(tm);  // the fit (matching ran above, for all of them at once)
            if (evidence) r.evidence = Evidence3D(keypoints_a, keypoints_b, m3.at(mid));
            ScoreMatches3D(&r, keypoints_a, keypoints_b, m3.at(mid), T_gt);
            // The 3dmatch protocol's IR: over every mutual match of the keypoints, before any cut.
            if (T_gt.allFinite()) {
              eval::Match3DOptions all = c.match3d;
              all.lowe_ratio = 0;
              all.best_k = 0;
              all.reciprocal = true;
              std::vector<double> d;
              for (const eval::Correspondence& m : eval::MatchFeatures3D(*model3, *p3, mid, all))
                d.push_back((T_gt.topLeftCorner<3, 3>() * keypoints_a.at(m.a).cast<double>() +
                             T_gt.topRightCorner<3, 1>() - keypoints_b.at(m.b).cast<double>())
                                .norm());
              r.details["ir_mutual"] = {{"matches", d.size()}, {"ir", d.empty() ? 0.0 : metrics::InlierRatio(d)}};
            }
            return r;
          });
          if (info.seconds.contains(name) && info.seconds[name].is_number())
            e.seconds += info.seconds[name].get<double>();
        });
    } else {
      for (const auto& s : d3) est.at(s.measure_id) = Failed(s.measure_id, "sample 3D features: " + p3_error);
    }
    // MD2dR over the built-in 2D descriptors whose features and matches exist.
    std::vector<const eval::Features2D*> md2dr_a, md2dr_b;
    std::vector<std::vector<eval::Correspondence>> md2dr_matches;
    for (int mid : kBuiltin2D)
      if (Contains(wanted, mid) && usable2d(mid)) {
        md2dr_a.push_back(&model->f2d.at(mid).features);
        md2dr_b.push_back(&f2d.at(mid).features);
        md2dr_matches.push_back(m2.at(mid));
      }
    if (Contains(wanted, eval::kMd2dR))
      g.run([&] {
        if (md2dr_a.empty()) {
          est.at(eval::kMd2dR) = Failed(eval::kMd2dR, "no 2D descriptor has features");
          return;
        }
        std::vector<cv::Point2f> pa, pb;
        for (const eval::PointPair2D& p : eval::Md2dRInput(md2dr_a, md2dr_b, md2dr_matches)) {
          pa.push_back(p.a);
          pb.push_back(p.b);
        }
        eval::Estimate& e = est.at(eval::kMd2dR);
        e = Guarded(eval::kMd2dR, [&] {
          eval::Estimate fit =
              six_dof ? eval::Estimate{} : eval::FitMd2dR(md2dr_a, md2dr_b, md2dr_matches, ransac2d(eval::kMd2dR));
          if (six_dof)
            for (std::size_t d = 0; d < md2dr_a.size(); ++d) {
              fit.keypoints_a += md2dr_a[d]->keypoints.size();
              fit.keypoints_b += md2dr_b[d]->keypoints.size();
            }
          return with_pose(eval::kMd2dR, fit, pa, pb);
        });
        ScoreMatches2D(&e, pa, pb, scene.a, sample.frame, T_gt);
      });
    g.wait();
    if (p3) {
      auto combine = [&](int mid, std::vector<eval::Correspondence> input) {
        return Guarded(mid, [&] {
          const auto tm = Clock::now();
          eval::Estimate e = eval::EstimateRigid3D(*model3, *p3, input, ransac3d(mid), model->derived);
          e.seconds = Since(tm);
          if (evidence) e.evidence = Evidence3D(keypoints_a, keypoints_b, input);
          ScoreMatches3D(&e, keypoints_a, keypoints_b, input, T_gt);
          return e;
        });
      };
      if (Contains(wanted, eval::kMd3dR))
        g.run([&] {
          est.at(eval::kMd3dR) = combine(
              eval::kMd3dR, eval::Interleave3D({m3.at(eval::kFpfh), m3.at(eval::kShot352), m3.at(eval::kShot1344)}));
        });
      if (Contains(wanted, eval::kMd3dUR))
        g.run([&] {
          auto input = eval::Intersect3D(m3.at(eval::kFpfh), m3.at(eval::kShot352));
          if (c.run.md3dur_with_shot1344) input = eval::Intersect3D(input, m3.at(eval::kShot1344));
          est.at(eval::kMd3dUR) = combine(eval::kMd3dUR, std::move(input));
        });
      g.wait();
    } else {
      for (int mid : {eval::kMd3dR, eval::kMd3dUR})
        if (Contains(wanted, mid)) est.at(mid) = Failed(mid, "sample 3D features: " + p3_error);
    }
    // The votes: every computed descriptor and combination in id order, less the excluded ones.
    std::vector<eval::Estimate> votes;
    for (const MeasureInfo& m : measures)
      if (m.kind != MeasureKind::kFusion && Contains(wanted, m.id) && !Contains(excluded, m.id))
        votes.push_back(est.at(m.id));
    // MDv+'s 2D votes: the same matches fitted with its own 2D model (see run.mdv_plus_model2d).
    std::vector<eval::Estimate> votes_plus = votes;
    const eval::Model2D model2d_plus = PlusModel(c.run, c.ransac2d.model);
    if (Contains(wanted, eval::kMdvPlus) && model2d_plus != c.ransac2d.model && !six_dof) {
      auto plus_options = [&](int measure) {
        eval::Ransac2DOptions o = ransac2d(measure);
        o.model = model2d_plus;
        o.method = eval::MethodFor(o.model, o.method);
        return o;
      };
      for (eval::Estimate& v : votes_plus) {
        const int mid = v.measure_id;
        if (mid == eval::kMd2dR) {
          if (!md2dr_a.empty())
            v = Guarded(mid, [&] { return eval::FitMd2dR(md2dr_a, md2dr_b, md2dr_matches, plus_options(mid)); });
        } else if (Info(mid).modality == Modality::k2D && f2d.count(mid) && usable2d(mid)) {
          g.run([&, mid] {
            v = Guarded(mid, [&] {
              return eval::FitDescriptor2D(mid, model->f2d.at(mid).features, f2d.at(mid).features, m2.at(mid),
                                           plus_options(mid));
            });
          });
        }
      }
      g.wait();
    }
    if (Contains(wanted, eval::kMdv))
      g.run([&] {
        const auto tm = Clock::now();
        eval::Estimate& e = est.at(eval::kMdv);
        try {
          e = six_dof ? eval::MultiDescriptorVote6D(votes, c.vote).estimate
                      : eval::MultiDescriptorVote(votes, c.vote).estimate;
        } catch (const std::exception& ex) {
          e = Failed(eval::kMdv, ex.what());
        }
        e.measure_id = eval::kMdv;
        e.seconds = Since(tm);
      });
    if (Contains(wanted, eval::kMdvPlus))
      g.run([&] {
        const auto tm = Clock::now();
        eval::Estimate& e = est.at(eval::kMdvPlus);
        try {
          e = six_dof ? eval::MdvPlus6D(votes_plus, scene.a, sample.frame, model->mdv_plus, icp_target.get()).estimate
                      : eval::MdvPlus(votes_plus, scene.a, sample.frame, model->mdv_plus, icp_target.get()).estimate;
          e.details["model2d_votes"] =
              six_dof ? std::string("pose2d ") + eval::ToString(c.pose2d.method) : eval::ToString(model2d_plus);
          if (!model->mdv_plus.refine && c.mdv_plus.refine)
            e.details["refinement"]["reason"] = "skipped: median depth " +
                                                std::to_string(model->derived.median_depth_m) +
                                                " m > run.refine_max_depth_m";
        } catch (const std::exception& ex) {
          e = Failed(eval::kMdvPlus, ex.what());
        }
        e.measure_id = eval::kMdvPlus;
        e.seconds = Since(tm) + icp_target_seconds;
      });
    g.wait();
    for (int mid : {eval::kMdv, eval::kMdvPlus})
      if (Contains(wanted, mid) && !excluded.empty()) {
        Json names = Json::array();
        for (int x : excluded) names.push_back(Info(x).name);
        est.at(mid).details["excluded_from_votes"] = names;
      }
    // Keypoints a descriptor could not describe (SHOT: no valid local reference frame), counted
    // here rather than printed per keypoint by PCL (quiet runs silence it).
    for (std::size_t k = 0; k < d3.size() && k < info.valid_descriptors.size(); ++k)
      est.at(d3[k].measure_id).details["keypoints_without_descriptor"] = info.keypoints - info.valid_descriptors[k];
    eval::Estimate& fpfh = est.at(eval::kFpfh);
    if (p3) {
      fpfh.details["prepare3d"] = info.seconds;
      fpfh.details["keypoint_detector"] = info.keypoint_detector;
    }
    fpfh.details["derived3d"] = model->derived.ToJson();
  });

  const std::shared_ptr<Model> model_hold = ModelFor(scene);  // cached by now
  const std::vector<Eigen::Vector3d>& model_points = model_hold->points;
  // A 3D or fused estimate is its pose; a 2D one has a pose when its pose fit succeeded.
  auto has_pose_of = [&](int mid) {
    const eval::Estimate& e = est.at(mid);
    return e.ok && e.T_sample_from_a.allFinite() && (Info(mid).modality != Modality::k2D || e.has_pose);
  };
  // The true RMSE over all of A's points, one measure per task (each is its own sum).
  std::vector<double> rmse(selected.size(), kNaN);
  if (T_gt.allFinite())
    arena.execute([&] {
      tbb::parallel_for(std::size_t(0), selected.size(), [&](std::size_t k) {
        if (has_pose_of(selected[k]))
          rmse[k] = eval::PointRmseM(model_points, est.at(selected[k]).T_sample_from_a, T_gt);
      });
    });
  // The 3dmatch protocol's information matrix: the toolbox's ground-truth correspondences, sampled
  // with a seed of their own (recorded in each row's details).
  const std::uint64_t gt_seed = DeriveSeed(c.run.random_seed, id, -1);
  const std::vector<Eigen::Vector3d> gt_corr = GroundTruthCorrespondences(scene.a, sample.frame, T_gt, gt_seed);
  const metrics::Matrix6d info = metrics::InformationMatrix(gt_corr);
  for (std::size_t k = 0; k < selected.size(); ++k) {
    const int mid = selected[k];
    const eval::Estimate& e = est.at(mid);
    const MeasureInfo& m = Info(mid);
    MeasureResult r;
    r.measure_id = mid;
    r.measure = m.name;
    const bool has_pose = has_pose_of(mid);
    r.ok = six_dof ? has_pose : e.ok && std::isfinite(e.rotation_deg);
    r.reason = r.ok ? "" : (e.reason.empty() ? (six_dof ? "no pose" : "no rotation") : e.reason);
    r.computed_rotation_deg = r.ok ? e.rotation_deg : kNaN;
    r.error_deg = r.ok ? WrapDeg(e.rotation_deg - sample.reference_angle_deg) : kNaN;
    r.abs_error_deg = std::abs(r.error_deg);
    r.correspondences = e.correspondences;
    r.inliers = e.inliers;
    r.inlier_rate = e.inlier_rate;
    r.iterations = e.iterations;
    r.seconds = e.seconds;
    r.T_sample_from_a = has_pose ? e.T_sample_from_a : Eigen::Matrix4d::Constant(kNaN);
    r.H_sample_from_a =
        m.modality == Modality::k2D && !six_dof && r.ok ? e.H_sample_from_a : Eigen::Matrix3d::Constant(kNaN);
    if (has_pose && T_gt.allFinite()) {
      r.rre_deg = eval::RotationErrorDeg(r.T_sample_from_a.topLeftCorner<3, 3>(), T_gt.topLeftCorner<3, 3>());
      r.rte_m = eval::TranslationErrorM(r.T_sample_from_a.topRightCorner<3, 1>(), T_gt.topRightCorner<3, 1>());
      r.rmse_m = rmse[k];
      r.superglue_error_deg = metrics::SuperGluePoseErrorDeg(r.T_sample_from_a, T_gt);
      r.imc_error_deg = metrics::ImcPoseErrorDeg(r.T_sample_from_a, T_gt);
      r.info_error_m2 = metrics::InformationErrorM2(r.T_sample_from_a, T_gt, info);
    }
    if (e.details.contains("ir_gt") && e.details["ir_gt"].is_number()) r.ir_gt = e.details["ir_gt"].get<double>();
    if (e.details.contains("ir_mutual") && e.details["ir_mutual"]["ir"].is_number())
      r.ir_mutual = e.details["ir_mutual"]["ir"].get<double>();
    r.details = e.details;
    r.details["keypoints_a"] = e.keypoints_a;
    r.details["keypoints_b"] = e.keypoints_b;
    r.details["residual_rms"] = std::isfinite(e.residual_rms) ? Json(e.residual_rms) : Json(nullptr);
    r.details["inlier_spread"] = std::isfinite(e.inlier_spread) ? Json(e.inlier_spread) : Json(nullptr);
    r.details["random_seed"] = DeriveSeed(c.run.random_seed, id, mid);
    r.details["gt_correspondences"] = {{"count", gt_corr.size()}, {"random_seed", gt_seed}};
    out.measures.push_back(std::move(r));
  }
  out.seconds = Since(t0);
  return out;
}

Evaluator::Evaluator(const EvalConfig& config, int threads) {
  if (threads < 1 || threads > kMaxThreads)
    throw Error("--threads must be in 1.." + std::to_string(kMaxThreads) + ", got " + std::to_string(threads));
  config.Check();
  impl_ = std::make_unique<Impl>(config, threads);
}
Evaluator::~Evaluator() = default;
SampleResult Evaluator::Evaluate(const SceneRecord& scene, const SampleRecord& sample) {
  return impl_->Evaluate(scene, sample);
}
void Evaluator::ClearCache() {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->models.clear();
}

}  // namespace mdreg
