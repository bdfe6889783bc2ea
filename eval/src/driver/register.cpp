// Registering two frames (mdreg/register.hpp) as loops over the registered measures: the model
// side (frame A) once, then per pair each descriptor's features, matches and fit (2D and 3D as
// parallel tasks on an arena of `threads`), the combinations, and the votes. Every task is
// deterministic and seeded from (base seed, seed key, measure id), so results are bit-identical
// for any thread count. No ground truth comes in: scoring is score.cpp.
#include <tbb/task_arena.h>
#include <tbb/task_group.h>

#include <chrono>
#include <cmath>
#include <limits>
#include <algorithm>
#include <atomic>
#include <map>
#include <mutex>
#include <set>

#include "config_internal.hpp"
#include "measures/builtin.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/register.hpp"
#include "measures/combination.hpp"
#include "measures/vote.hpp"

namespace mdreg {

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Slot2D {
  int id = -1;
  std::shared_ptr<const Descriptor2D> descriptor;
};

// What a descriptor gave on one side: features or why not.
struct Side2D {
  eval::Features2D features;
  std::string error;
};

// What Score reads back: each measure's matches as geometry (MeasureEstimate's match_* fields).
struct Geometry {
  std::vector<Eigen::Vector2f> px_a, px_b;
  std::vector<Eigen::Vector3f> m_a, m_b;
  bool has_mutual = false;
  std::vector<Eigen::Vector3f> mutual_a, mutual_b;
  bool has_mutual_2d = false;
  std::vector<Eigen::Vector2f> mutual_px_a, mutual_px_b;
};
void SetPixels(Geometry* g, const std::vector<cv::Point2f>& pa, const std::vector<cv::Point2f>& pb) {
  for (std::size_t i = 0; i < pa.size(); ++i) {
    g->px_a.emplace_back(pa[i].x, pa[i].y);
    g->px_b.emplace_back(pb[i].x, pb[i].y);
  }
}
// The pairs of keypoint positions, correspondences out of range left out.
void SetPoints(const std::vector<Eigen::Vector3f>& ka, const std::vector<Eigen::Vector3f>& kb,
               const std::vector<eval::Correspondence>& input, std::vector<Eigen::Vector3f>* out_a,
               std::vector<Eigen::Vector3f>* out_b) {
  for (const eval::Correspondence& c : input) {
    if (c.a < 0 || c.b < 0 || c.a >= static_cast<int>(ka.size()) || c.b >= static_cast<int>(kb.size())) continue;
    out_a->push_back(ka[c.a]);
    out_b->push_back(kb[c.b]);
  }
}

// A frame whose points are the exact back-projection of other intrinsics than its own would be
// registered with the wrong camera (2D pose fits project with them): refused, naming both.
void CheckIntrinsics(const Frame& f, const char* which) {
  constexpr double kExactFitPx = 0.05, kMaxOffPx = 0.25;
  Intrinsics fit;
  double rms = 0;
  if (!FitIntrinsics(f, &fit, &rms) || !(rms < kExactFitPx)) return;  // not an exact back-projection
  const Intrinsics& k = f.intrinsics;
  const double off =
      std::max({std::abs(fit.fx - k.fx), std::abs(fit.fy - k.fy), std::abs(fit.cx - k.cx), std::abs(fit.cy - k.cy)});
  if (off > kMaxOffPx)
    throw Error(std::string("frame ") + which + ": its points are the exact back-projection of intrinsics " +
                fit.ToString() + " (fit residual " + std::to_string(rms) +
                " px), not of the intrinsics it came with, " + k.ToString() + "; give its camera's intrinsics");
}

}  // namespace

struct PreparedModel::Impl {
  std::uint64_t owner = 0;    // the serial of the Registrar that made it
  Frame frame;                // A
  std::map<int, Side2D> f2d;  // by measure id, every wanted 2D descriptor
  eval::Derived3D derived;
  std::map<int, eval::VoteState> vote_state;  // by measure id, what the votes' prepare_model made
  std::shared_ptr<const eval::Prepared3D> p3;
  std::string p3_error;
  // When a sample falls back to uniform keypoints (no texture), the model side is prepared the
  // same way on first need, so that both sides' keypoints come from one detector.
  mutable std::mutex uniform_mutex;
  mutable std::shared_ptr<const eval::Prepared3D> p3_uniform;
  double seconds = 0;
};

namespace {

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

struct Registrar::Impl {
  EvalConfig config;
  const EvalConfig::Impl& c;
  tbb::task_arena arena;
  std::vector<MeasureInfo> measures;       // the registry when this registrar was made
  std::vector<Slot2D> d2;                  // wanted 2D descriptors, id order
  std::vector<eval::Descriptor3DSlot> d3;  // wanted 3D descriptors, id order
  std::vector<int> selected;               // reported, id order
  std::set<int> wanted;                    // computed: selected plus what they need
  std::set<int> excluded;                  // from the votes (run.fusion_exclude)
  std::vector<int> builtin3d;              // the built-in 3D descriptors, id order (uniqueness filter)
  Json plugins = Json::array();            // the snapshot's run-time measures, as PluginProvenance()
  int pose_from = -1;                      // the registration's pose: this measure's
  // Unique in the process (an address could be reused by a later Registrar): a model is checked
  // against it before use.
  const std::uint64_t serial = NextSerial();
  static std::uint64_t NextSerial() {
    static std::atomic<std::uint64_t> next{1};
    return next++;
  }
  PairOptions pair;  // the default
  bool check_intrinsics = true;

  Impl(const RegisterOptions& options);
  std::shared_ptr<const PreparedModel::Impl> Prepare(const Frame& a);
  Registration Register(const PreparedModel::Impl& model, const Frame& b, const PairOptions& pair);
  const MeasureInfo& Info(int id) const {
    for (const MeasureInfo& m : measures)
      if (m.id == id) return m;
    throw Error("measure id " + std::to_string(id) + " is not registered");
  }
};

Registrar::Impl::Impl(const RegisterOptions& options)
    : config(options.config),
      c(config.impl()),
      arena(options.threads),
      measures(RegisteredMeasures()),
      pair(options.pair),
      check_intrinsics(options.check_intrinsics) {
  selected = SelectedMeasures(c.run);
  for (const MeasureInfo& m : measures)
    if (!m.builtin)
      plugins.push_back(
          {{"id", m.id}, {"name", m.name}, {"modality", ToString(m.modality)}, {"provenance", m.provenance}});
  if (options.pose_from.empty()) {
    // A selected vote that declares itself the default (MDv+), else the last selected measure
    // (SelectedMeasures never returns an empty list).
    pose_from = selected.back();
    for (int id : selected)
      if (Info(id).vote && Info(id).vote->hooks.default_pose) pose_from = id;
  } else {
    const MeasureInfo* m = FindMeasure(options.pose_from);
    if (!m) throw Error("pose_from: no measure '" + options.pose_from + "'");
    if (std::find(selected.begin(), selected.end(), m->id) == selected.end())
      throw Error("pose_from: " + m->name + " is not among the selected measures (run.measures = '" + c.run.measures +
                  "')");
    pose_from = m->id;
  }
  for (int id : ParseMeasureList(c.run.fusion_exclude, "run.fusion_exclude", /*allow_empty=*/true)) excluded.insert(id);
  for (int id : excluded)
    if (Info(id).kind != MeasureKind::kDescriptor && Info(id).kind != MeasureKind::kCombination)
      throw Error("run.fusion_exclude: " + Info(id).name + " does not vote (only descriptors and combinations do)");
  // Only what the selected measures need: fused measures need every voting estimate (every
  // built-in, as the report; a plugin when it is selected, so that registering one elsewhere in
  // the process changes no vote), a combination the descriptors it declares.
  wanted.insert(selected.begin(), selected.end());
  bool any_vote = false;
  for (int id : selected) any_vote |= Info(id).kind == MeasureKind::kFusion;
  if (any_vote)
    for (const MeasureInfo& m : measures)
      if (m.builtin && m.kind != MeasureKind::kFusion && !Contains(excluded, m.id)) wanted.insert(m.id);
  for (const MeasureInfo& m : measures)
    if (m.combination && Contains(wanted, m.id))
      wanted.insert(m.combination->inputs.begin(), m.combination->inputs.end());
  bool need3d = false;
  for (int id : wanted) need3d |= Info(id).modality == Modality::k3D;
  // The three built-in 3D descriptors are computed together whenever any 3D measure is (the
  // uniqueness filter looks across them); a plugin only when it is wanted.
  for (const MeasureInfo& m : measures)
    if (m.builtin && m.kind == MeasureKind::kDescriptor && m.modality == Modality::k3D) builtin3d.push_back(m.id);
  if (need3d) wanted.insert(builtin3d.begin(), builtin3d.end());
  for (const MeasureInfo& m : measures) {
    if (m.kind != MeasureKind::kDescriptor || !Contains(wanted, m.id)) continue;
    if (m.modality == Modality::k2D)
      d2.push_back({m.id, m.make2d(config)});
    else
      d3.push_back(eval::Slot3D(m, config));
  }
}

std::shared_ptr<const PreparedModel::Impl> Registrar::Impl::Prepare(const Frame& a) {
  a.Check("frame A");
  if (check_intrinsics) CheckIntrinsics(a, "A");
  auto m = std::make_shared<PreparedModel::Impl>();
  const auto t0 = Clock::now();
  m->owner = serial;
  m->frame = a;
  const cv::Mat rgb = eval::RgbMat(a);
  for (const Slot2D& s : d2) m->f2d[s.id];  // every entry exists before the tasks write them
  arena.execute([&] {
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
        m->derived = eval::DeriveParameters3D(a, c.features3d, c.ransac3d);
        if (!d3.empty()) m->p3 = eval::Prepare3D(a, c.features3d, m->derived, d3);
      } catch (const std::exception& e) {
        m->p3_error = e.what();
      }
    });
    g.wait();
  });
  // What the wanted votes keep of A (after its 3D parameters, which they may read).
  for (const MeasureInfo& v : measures)
    if (v.vote && v.vote->hooks.prepare_model && Contains(wanted, v.id))
      m->vote_state[v.id] = v.vote->hooks.prepare_model(eval::VoteModelInput{a, m->derived, config});
  m->seconds = Since(t0);
  return m;
}

Registration Registrar::Impl::Register(const PreparedModel::Impl& prepared, const Frame& b, const PairOptions& pair) {
  const auto t0 = Clock::now();
  if (prepared.owner != serial) throw Error("Register: the prepared model was made by another Registrar");
  b.Check("frame B");
  if (check_intrinsics) CheckIntrinsics(b, "B");
  if (!pair.image_mask.empty() && pair.image_mask.size() != b.Pixels())
    throw Error("Register: image_mask has " + std::to_string(pair.image_mask.size()) + " values, frame B " +
                std::to_string(b.Pixels()) + " pixels");
  const PreparedModel::Impl* model = &prepared;
  const Frame& a = prepared.frame;
  // A 6-DoF motion: every measure's estimate is its pose, and the votes run on SE(3). In-plane
  // motions keep the report's homography headline and its 1-D votes.
  const bool six_dof = pair.motion == MotionModel::kSixDof;
  // The matches as geometry, only for a vote that wants them (MDv+'s mdv_plus.refine_features).
  bool evidence = false;
  for (const MeasureInfo& v : measures)
    if (six_dof && v.vote && v.vote->hooks.wants_evidence && Contains(wanted, v.id))
      evidence |= v.vote->hooks.wants_evidence(config);
  const std::string& id = pair.seed_key;
  // One estimate per registered measure, "not run" until its task writes it; what Score reads
  // back beside it.
  std::map<int, eval::Estimate> est;
  std::map<int, Geometry> geometry;
  for (const MeasureInfo& m : measures) {
    est[m.id] = Failed(m.id, "not run");
    geometry[m.id];
  }

  arena.execute([&] {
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
    if (!pair.image_mask.empty()) {
      cv::Mat(b.height, b.width, CV_8UC1, const_cast<std::uint8_t*>(pair.image_mask.data()))
          .convertTo(mask, CV_8UC1, 255.0);
    }
    const cv::Mat rgb = eval::RgbMat(b);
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
      eval::Estimate p = eval::EstimatePose2D(pa, pb, a, b, pose2d(mid), model->derived.ransac_threshold_m);
      Json pose = {{"ok", p.ok},
                   {"reason", p.reason},
                   {"correspondences", p.correspondences},
                   {"inliers", p.inliers},
                   {"residual_rms", p.residual_rms},
                   {"seconds", p.seconds},
                   {"details", p.details}};
      if (six_dof) {
        if (evidence) p.evidence = Evidence2D(a, b, pa, pb);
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
        const Side2D& fa = model->f2d.at(mid);
        Side2D& fb = f2d.at(mid);
        double match_seconds = 0;
        std::vector<eval::Correspondence> mutual;
        // A descriptor that fails has no mutual match: its hpatches curve is zero, as D2-Net counts
        // a pair without matches.
        geometry.at(mid).has_mutual_2d = pair.mutual_matches_2d;
        try {
          fb.features = eval::ComputeFeatures2D(*s.descriptor, rgb, mask, c.features2d);
          if (fa.error.empty()) {
            const auto tm = Clock::now();
            m2.at(mid) =
                eval::MatchFeatures2D(fa.features, fb.features, c.match2d, pair.mutual_matches_2d ? &mutual : nullptr);
            match_seconds = Since(tm);
          }
        } catch (const std::exception& e) {
          fb.error = e.what();
        }
        eval::Estimate& e = est.at(mid);
        if (!fa.error.empty())
          e = Failed(mid, "model features: " + fa.error);
        else if (!fb.error.empty())
          e = Failed(mid, "sample features or matching: " + fb.error);
        else {
          std::vector<cv::Point2f> pa, pb;
          MatchedPixels(fa.features, fb.features, m2.at(mid), &pa, &pb);
          e = Guarded(mid, [&] {
            eval::Estimate fit = six_dof
                                     ? eval::Estimate{}
                                     : eval::FitDescriptor2D(mid, fa.features, fb.features, m2.at(mid), ransac2d(mid));
            if (six_dof) {
              fit.keypoints_a = fa.features.keypoints.size();
              fit.keypoints_b = fb.features.keypoints.size();
              fit.details["matches"] = m2.at(mid).size();
            }
            return with_pose(mid, fit, pa, pb);
          });
          SetPixels(&geometry.at(mid), pa, pb);
          if (pair.mutual_matches_2d) {
            Geometry& geo = geometry.at(mid);
            for (const eval::Correspondence& m : mutual) {
              geo.mutual_px_a.emplace_back(fa.features.keypoints[m.a].pt.x, fa.features.keypoints[m.a].pt.y);
              geo.mutual_px_b.emplace_back(fb.features.keypoints[m.b].pt.x, fb.features.keypoints[m.b].pt.y);
            }
          }
          e.details["match_seconds"] = match_seconds;
          e.seconds += fb.features.seconds + match_seconds;
        }
      });
    // What the votes prepare from frame B alone (MDv+'s ICP target) runs here, beside the
    // features, rather than after the votes; its time counts in the vote's seconds. Should it
    // fail, the vote gets no state (MDv+ then prepares its target itself and reports why).
    std::map<int, eval::VoteState> pair_state;
    std::map<int, double> pair_state_seconds;
    for (const MeasureInfo& v : measures)
      if (v.vote && v.vote->hooks.prepare_pair && Contains(wanted, v.id)) {
        pair_state[v.id];
        pair_state_seconds[v.id] = 0;
      }
    for (const MeasureInfo& v : measures)
      if (pair_state.count(v.id))
        g.run([&, mid = v.id, hook = v.vote->hooks.prepare_pair] {
          const auto tp = Clock::now();
          const auto it = model->vote_state.find(mid);
          try {
            pair_state.at(mid) =
                hook(eval::VotePairInput{b, it == model->vote_state.end() ? nullptr : it->second.get(), config});
          } catch (const std::exception&) {
            pair_state.at(mid).reset();
          }
          pair_state_seconds.at(mid) = Since(tp);
        });
    // 3D: one prepared cloud (shared keypoints, every wanted descriptor), then the rigid fits.
    if (!d3.empty())
      g.run([&] {
        try {
          if (!model->p3) throw Error("model side: " + model->p3_error);
          p3 = eval::Prepare3D(b, c.features3d, model->derived, d3);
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
    std::vector<Eigen::Vector3f> keypoints_a, keypoints_b;                            // for Score
    std::shared_ptr<const eval::Prepared3D> model3 = model->p3;
    if (p3 && model3 && !info.keypoint_detector.empty() &&
        info.keypoint_detector != eval::Info(*model3).keypoint_detector) {
      std::lock_guard<std::mutex> lock(model->uniform_mutex);
      if (!model->p3_uniform) {
        eval::Features3DOptions o = c.features3d;
        o.keypoints = eval::ParseEnum<eval::Keypoints3D>(info.keypoint_detector, "keypoint detector");
        // Isolated: while it waits inside TBB loops under the lock, this thread must not pick up
        // another sample's task that could come here and lock the mutex again (samples at once).
        model->p3_uniform = tbb::this_task_arena::isolate([&] { return eval::Prepare3D(a, o, model->derived, d3); });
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
        for (int mid : builtin3d) sets.push_back(m3.at(mid));
        eval::UniquenessFilter3D(&sets);
        for (std::size_t i = 0; i < sets.size(); ++i) m3.at(builtin3d[i]) = std::move(sets[i]);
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
            Geometry geo;
            SetPoints(keypoints_a, keypoints_b, m3.at(mid), &geo.m_a, &geo.m_b);
            // The 3dmatch protocol's IR is over every mutual match of the keypoints, before any cut.
            if (pair.mutual_matches_3d) {
              eval::Match3DOptions all = c.match3d;
              all.lowe_ratio = 0;
              all.best_k = 0;
              all.reciprocal = true;
              geo.has_mutual = true;
              for (const eval::Correspondence& m : eval::MatchFeatures3D(*model3, *p3, mid, all)) {
                geo.mutual_a.push_back(keypoints_a.at(m.a));
                geo.mutual_b.push_back(keypoints_b.at(m.b));
              }
            }
            geometry.at(mid) = std::move(geo);
            return r;
          });
          if (info.seconds.contains(name) && info.seconds[name].is_number())
            e.seconds += info.seconds[name].get<double>();
        });
    } else {
      for (const auto& s : d3) est.at(s.measure_id) = Failed(s.measure_id, "sample 3D features: " + p3_error);
    }
    // Every 2D combination that is a registry entry (measures/combination.hpp), over its declared
    // descriptors whose features and matches exist.
    struct Inputs2D {
      std::vector<const eval::Features2D*> a, b;
      std::vector<std::vector<eval::Correspondence>> matches;
    };
    std::map<int, Inputs2D> inputs2d;
    for (const MeasureInfo& m : measures)
      if (m.combination && m.combination->fit2d && Contains(wanted, m.id)) {
        Inputs2D& in = inputs2d[m.id];
        for (int mid : m.combination->inputs)
          if (Contains(wanted, mid) && usable2d(mid)) {
            in.a.push_back(&model->f2d.at(mid).features);
            in.b.push_back(&f2d.at(mid).features);
            in.matches.push_back(m2.at(mid));
          }
      }
    auto input2d = [&](int mid) {
      const Inputs2D& in = inputs2d.at(mid);
      return eval::Combination2DInput{in.a, in.b, in.matches, config};
    };
    for (const MeasureInfo& m : measures)
      if (inputs2d.count(m.id))
        g.run([&, mid = m.id, combination = m.combination] {
          const Inputs2D& in = inputs2d.at(mid);
          if (in.a.empty()) {
            est.at(mid) = Failed(mid, "no 2D descriptor has features");
            return;
          }
          std::vector<cv::Point2f> pa, pb;
          eval::Estimate& e = est.at(mid);
          e = Guarded(mid, [&] {
            for (const eval::PointPair2D& p : combination->pairs2d(input2d(mid))) {
              pa.push_back(p.a);
              pb.push_back(p.b);
            }
            eval::Estimate fit = six_dof ? eval::Estimate{} : combination->fit2d(input2d(mid), ransac2d(mid));
            if (six_dof)
              for (std::size_t d = 0; d < in.a.size(); ++d) {
                fit.keypoints_a += in.a[d]->keypoints.size();
                fit.keypoints_b += in.b[d]->keypoints.size();
              }
            return with_pose(mid, fit, pa, pb);
          });
          SetPixels(&geometry.at(mid), pa, pb);
        });
    g.wait();
    if (p3) {
      auto combine = [&](int mid, const eval::Combine3DFn& select) {
        return Guarded(mid, [&] {
          const std::vector<eval::Correspondence> input = select(eval::Combination3DInput{m3, config});
          const auto tm = Clock::now();
          eval::Estimate e = eval::EstimateRigid3D(*model3, *p3, input, ransac3d(mid), model->derived);
          e.seconds = Since(tm);
          if (evidence) e.evidence = Evidence3D(keypoints_a, keypoints_b, input);
          SetPoints(keypoints_a, keypoints_b, input, &geometry.at(mid).m_a, &geometry.at(mid).m_b);
          return e;
        });
      };
      // Every 3D combination that is a registry entry (measures/combination.hpp).
      for (const MeasureInfo& m : measures)
        if (m.combination && m.combination->combine3d && Contains(wanted, m.id))
          g.run([&, mid = m.id, select = m.combination->combine3d] { est.at(mid) = combine(mid, select); });
      g.wait();
    } else {
      for (const MeasureInfo& m : measures)
        if (m.combination && m.combination->combine3d && Contains(wanted, m.id))
          est.at(m.id) = Failed(m.id, "sample 3D features: " + p3_error);
    }
    // The votes: every computed descriptor and combination in id order, less the excluded ones.
    std::vector<eval::Estimate> votes;
    for (const MeasureInfo& m : measures)
      if (m.kind != MeasureKind::kFusion && Contains(wanted, m.id) && !Contains(excluded, m.id))
        votes.push_back(est.at(m.id));
    // A vote's 2D votes refitted with its own 2D model on in-plane motions (MDv+:
    // mdv_plus.model2d), on the same matches; one set per model.
    std::map<eval::Model2D, std::vector<eval::Estimate>> refitted;
    std::map<int, const std::vector<eval::Estimate>*> votes_of;
    for (const MeasureInfo& m : measures) {
      if (!m.vote || !Contains(wanted, m.id)) continue;
      votes_of[m.id] = &votes;
      if (six_dof || !m.vote->hooks.refit_model2d) continue;
      const eval::Model2D model2d = m.vote->hooks.refit_model2d(config);
      if (model2d == c.ransac2d.model) continue;
      if (!refitted.count(model2d)) {
        std::vector<eval::Estimate>& out = refitted[model2d] = votes;
        auto refit_options = [&](int measure) {
          eval::Ransac2DOptions o = ransac2d(measure);
          o.model = model2d;
          o.method = eval::MethodFor(o.model, o.method);
          return o;
        };
        for (eval::Estimate& v : out) {
          const int vid = v.measure_id;
          if (inputs2d.count(vid)) {
            if (!inputs2d.at(vid).a.empty())
              v = Guarded(vid, [&] { return Info(vid).combination->fit2d(input2d(vid), refit_options(vid)); });
          } else if (Info(vid).modality == Modality::k2D && f2d.count(vid) && usable2d(vid)) {
            g.run([&, vid] {
              v = Guarded(vid, [&] {
                return eval::FitDescriptor2D(vid, model->f2d.at(vid).features, f2d.at(vid).features, m2.at(vid),
                                             refit_options(vid));
              });
            });
          }
        }
        g.wait();
      }
      votes_of[m.id] = &refitted.at(model2d);
    }
    // Every vote that is a registry entry (measures/vote.hpp), with what its hooks prepared.
    for (const MeasureInfo& m : measures)
      if (m.vote && Contains(wanted, m.id))
        g.run([&, mid = m.id, vote = m.vote] {
          const auto tm = Clock::now();
          const auto ms = model->vote_state.find(mid);
          const auto ps = pair_state.find(mid);
          eval::Estimate& e = est.at(mid);
          e = Guarded(mid, [&] {
            return vote->fn(eval::VoteInput{*votes_of.at(mid), a, b, six_dof, config,
                                            DeriveSeed(c.run.random_seed, id, mid),
                                            ms == model->vote_state.end() ? nullptr : ms->second.get(),
                                            ps == pair_state.end() ? nullptr : ps->second.get()});
          });
          e.seconds = Since(tm) + (ps == pair_state.end() ? 0.0 : pair_state_seconds.at(mid));
        });
    g.wait();
    for (const MeasureInfo& m : measures)
      if (m.kind == MeasureKind::kFusion && Contains(wanted, m.id) && !excluded.empty()) {
        const int mid = m.id;
        Json names = Json::array();
        for (int x : excluded) names.push_back(Info(x).name);
        est.at(mid).details["excluded_from_votes"] = names;
      }
    // Keypoints a descriptor could not describe (SHOT: no valid local reference frame), counted
    // here rather than printed per keypoint by PCL (quiet runs silence it).
    for (std::size_t k = 0; k < d3.size() && k < info.valid_descriptors.size(); ++k)
      est.at(d3[k].measure_id).details["keypoints_without_descriptor"] = info.keypoints - info.valid_descriptors[k];
    // The shared 3D preparation rides on the first 3D descriptor's row.
    if (!d3.empty()) {
      eval::Estimate& first = est.at(d3.front().measure_id);
      if (p3) {
        first.details["prepare3d"] = info.seconds;
        first.details["keypoint_detector"] = info.keypoint_detector;
      }
      first.details["derived3d"] = model->derived.ToJson();
    }
  });

  Registration out;
  out.seed_key = id;
  out.random_seed = c.run.random_seed;
  out.motion = pair.motion;
  out.pose_from = Info(pose_from).name;
  for (int mid : selected) {
    const eval::Estimate& e = est.at(mid);
    const MeasureInfo& m = Info(mid);
    Geometry& geo = geometry.at(mid);
    MeasureEstimate r;
    r.measure_id = mid;
    r.measure = m.name;
    r.modality = m.modality;
    // A 3D or fused estimate is its pose; a 2D one has a pose when its pose fit succeeded.
    r.has_pose = e.ok && e.T_sample_from_a.allFinite() && (m.modality != Modality::k2D || e.has_pose);
    r.ok = six_dof ? r.has_pose : e.ok && std::isfinite(e.rotation_deg);
    r.reason = r.ok ? "" : (e.reason.empty() ? (six_dof ? "no pose" : "no rotation") : e.reason);
    r.rotation_deg = r.ok ? e.rotation_deg : kNaN;
    if (r.has_pose) r.T_b_from_a = e.T_sample_from_a;
    if (m.modality == Modality::k2D && !six_dof && r.ok) r.H_b_from_a = e.H_sample_from_a;
    r.keypoints_a = e.keypoints_a;
    r.keypoints_b = e.keypoints_b;
    r.correspondences = e.correspondences;
    r.inliers = e.inliers;
    r.inlier_rate = e.inlier_rate;
    r.iterations = e.iterations;
    r.seconds = e.seconds;
    r.residual_rms = e.residual_rms;
    r.inlier_spread = e.inlier_spread;
    r.random_seed = DeriveSeed(c.run.random_seed, id, mid);
    r.match_px_a = std::move(geo.px_a);
    r.match_px_b = std::move(geo.px_b);
    r.match_m_a = std::move(geo.m_a);
    r.match_m_b = std::move(geo.m_b);
    r.has_mutual_matches = geo.has_mutual;
    r.mutual_m_a = std::move(geo.mutual_a);
    r.mutual_m_b = std::move(geo.mutual_b);
    r.has_mutual_matches_2d = geo.has_mutual_2d;
    r.mutual_px_a = std::move(geo.mutual_px_a);
    r.mutual_px_b = std::move(geo.mutual_px_b);
    r.details = e.details;
    if (mid == pose_from) {
      out.ok = r.ok && r.has_pose;
      out.reason = out.ok ? "" : (r.ok ? "no pose" : r.reason);
      if (out.ok) out.T_b_from_a = r.T_b_from_a;
    }
    out.measures.push_back(std::move(r));
  }
  out.provenance = {{"config", config.ToJson()},
                    {"plugins", plugins},
                    {"seed_key", id},
                    {"random_seed", c.run.random_seed},
                    {"motion", ToString(pair.motion)},
                    {"pose_from", out.pose_from}};
  out.seconds = Since(t0);
  return out;
}

const Frame& PreparedModel::frame() const {
  if (!impl) throw Error("PreparedModel: empty (made by Registrar::PrepareModel)");
  return impl->frame;
}
double PreparedModel::seconds() const { return impl ? impl->seconds : 0.0; }

Registrar::Registrar(const RegisterOptions& options) {
  if (options.threads < 1 || options.threads > kMaxThreads)
    throw Error("threads must be in 1.." + std::to_string(kMaxThreads) + ", got " + std::to_string(options.threads));
  options.config.Check();
  impl_ = std::make_unique<Impl>(options);
}
Registrar::~Registrar() = default;
PreparedModel Registrar::PrepareModel(const Frame& a) const {
  PreparedModel m;
  m.impl = impl_->Prepare(a);
  return m;
}
Registration Registrar::Register(const PreparedModel& model, const Frame& b) const {
  return Register(model, b, impl_->pair);
}
Registration Registrar::Register(const PreparedModel& model, const Frame& b, const PairOptions& pair) const {
  if (!model.impl) throw Error("Register: the prepared model is empty (made by Registrar::PrepareModel)");
  return impl_->Register(*model.impl, b, pair);
}
std::vector<std::string> Registrar::Measures() const {
  std::vector<std::string> names;
  for (int id : impl_->selected) names.push_back(impl_->Info(id).name);
  return names;
}

Registration Register(const Frame& a, const Frame& b, const RegisterOptions& options) {
  const auto t0 = Clock::now();
  Registrar registrar(options);
  Registration r = registrar.Register(registrar.PrepareModel(a), b);
  r.seconds = Since(t0);
  return r;
}

const MeasureEstimate* Registration::Find(const std::string& name) const {
  for (const MeasureEstimate& m : measures)
    if (m.measure == name) return &m;
  return nullptr;
}

namespace {
Json Number(double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); }
template <class M>
Json MatrixJson(const M& m) {
  Json rows = Json::array();
  for (int i = 0; i < m.rows(); ++i) {
    Json row = Json::array();
    for (int j = 0; j < m.cols(); ++j) row.push_back(Number(m(i, j)));
    rows.push_back(row);
  }
  return rows;
}
}  // namespace

Json ToJson(const Registration& r) {
  Json measures = Json::array();
  for (const MeasureEstimate& m : r.measures)
    measures.push_back({{"measure_id", m.measure_id},
                        {"measure", m.measure},
                        {"modality", ToString(m.modality)},
                        {"ok", m.ok},
                        {"reason", m.reason},
                        {"has_pose", m.has_pose},
                        {"T_b_from_a", MatrixJson(m.T_b_from_a)},
                        {"H_b_from_a", MatrixJson(m.H_b_from_a)},
                        {"rotation_deg", Number(m.rotation_deg)},
                        {"keypoints_a", m.keypoints_a},
                        {"keypoints_b", m.keypoints_b},
                        {"correspondences", m.correspondences},
                        {"inliers", m.inliers},
                        {"inlier_rate", Number(m.inlier_rate)},
                        {"iterations", m.iterations},
                        {"seconds", m.seconds},
                        {"residual_rms", Number(m.residual_rms)},
                        {"inlier_spread", Number(m.inlier_spread)},
                        {"random_seed", m.random_seed},
                        {"matches_2d", m.match_px_a.size()},
                        {"matches_3d", m.match_m_a.size()},
                        {"details", m.details}});
  return {{"ok", r.ok},
          {"reason", r.reason},
          {"pose_from", r.pose_from},
          {"T_b_from_a", MatrixJson(r.T_b_from_a)},
          {"seconds", r.seconds},
          {"measures", measures},
          {"provenance", r.provenance}};
}

const char* ToString(MotionModel motion) { return motion == MotionModel::kSixDof ? "6dof" : "in-plane"; }

}  // namespace mdreg
