// The evaluator end to end on a real frame: every measure recovers the rotation, results do not
// depend on the thread count, and a sample with no depth or no texture gives failed rows, not a crash.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>

#include "mdreg/error.hpp"
#include "mdreg/eval.hpp"
#include "mdreg/files.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/pcd_io.hpp"
#include "mdreg/register.hpp"
#include "mdreg/results.hpp"
#include "mdreg/score.hpp"
#include "measures/vote.hpp"
#include "mdreg/synth.hpp"
#include "mdreg/view.hpp"
#include "test_data.hpp"

namespace mdreg {
namespace test {
eval::Estimate Median2D(const eval::VoteInput& in);  // median_vote.cpp
}  // namespace test
namespace {

struct Fixture {
  SceneRecord scene;
  SampleRecord sample;
};

Fixture Make(double rotation_deg) {
  Fixture f;
  f.scene.name = "milk";
  f.scene.a = LoadPcd(test::MilkPcd());
  KinectNoiseOptions noise;
  noise.random_seed = 1;
  f.scene.b = SynthesizeKinectB(f.scene.a, noise);
  f.scene.b_origin = "synthesized";
  f.sample.scene = "milk";
  f.sample.name = SampleName(rotation_deg);
  f.sample.rotation_deg = f.sample.reference_angle_deg = rotation_deg;
  f.sample.T_sample_from_a = RotationAboutOpticalAxis(rotation_deg);
  f.sample.H_sample_from_a = HomographyFromRotation(f.scene.a.intrinsics, rotation_deg);
  f.sample.frame = RotateFrame(f.scene.b, rotation_deg, &f.sample.image_mask);
  return f;
}

// A view sample of the milk frame (6-DoF, occlusion, Kinect noise synthesised in the view).
Fixture MakeView(double yaw_deg, double pitch_deg, double tz_m) {
  Fixture f = Make(0.0);
  PlannedPose pose;
  pose.pose.yaw_deg = yaw_deg;
  pose.pose.pitch_deg = pitch_deg;
  pose.pose.tz_m = tz_m;
  pose.source = "pose";
  f.sample = MakeViewSample(f.scene, pose, MedianDepth(f.scene.a), ViewSampleOptions{});
  return f;
}

double Geodesic(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  const Eigen::Matrix3d d = a.topLeftCorner<3, 3>().transpose() * b.topLeftCorner<3, 3>();
  return std::acos(std::clamp((d.trace() - 1) / 2, -1.0, 1.0)) * 180 / M_PI;
}

const MeasureResult& Find(const SampleResult& r, const std::string& name) {
  for (const auto& m : r.measures)
    if (m.measure == name) return m;
  throw Error("no measure " + name);
}

TEST(Evaluator, EveryMeasureRecoversARealRotation) {
  const Fixture f = Make(20.0);
  Evaluator ev(EvalConfig::Defaults(), 2);
  const SampleResult r = ev.Evaluate(f.scene, f.sample);
  ASSERT_EQ(r.measures.size(), 12u);
  // Tolerances from the proxy measurements on these frames (measurements/mdv-proxy): unrefined 2D
  // estimates stay within ~0.3 deg, unrefined 3D within ~0.6 deg; MDv+ (refined) within 0.03.
  for (const auto& m : r.measures) {
    ASSERT_TRUE(m.ok) << m.measure << ": " << m.reason;
    EXPECT_NEAR(m.error_deg, WrapDeg(m.computed_rotation_deg - 20.0), 1e-9);
    EXPECT_EQ(m.abs_error_deg, std::abs(m.error_deg));
    const double tolerance = m.measure == "MDv+" ? 0.03 : (m.measure_id >= 4 && m.measure_id != 7 ? 0.6 : 0.3);
    EXPECT_LT(m.abs_error_deg, tolerance) << m.measure;
    if (m.measure_id < 10) {
      EXPECT_GT(m.correspondences, 0u) << m.measure;
      EXPECT_LE(m.inliers, m.correspondences) << m.measure;
      EXPECT_NEAR(m.inlier_rate, double(m.inliers) / m.correspondences, 1e-9) << m.measure;
    }
  }
  EXPECT_TRUE(Find(r, "MDv").details.contains("clusters"));
  EXPECT_TRUE(Find(r, "MDv+").details.contains("refinement"));
}

TEST(Evaluator, EveryMeasureGivesAPoseOnAViewSample) {
  const Fixture f = MakeView(15, -10, 0.1);
  ASSERT_EQ(f.sample.kind, SampleKind::kView);
  Evaluator ev(EvalConfig::Defaults(), 2);
  const SampleResult r = ev.Evaluate(f.scene, f.sample);
  ASSERT_EQ(r.measures.size(), 12u);
  EXPECT_EQ(r.kind, SampleKind::kView);
  EXPECT_NEAR(r.view_angle_deg, Geodesic(Eigen::Matrix4d::Identity(), f.sample.T_sample_from_a), 1e-9);
  EXPECT_GT(r.overlap, 0.5);
  for (const auto& m : r.measures) {
    ASSERT_TRUE(m.ok) << m.measure << ": " << m.reason;
    EXPECT_TRUE(m.T_sample_from_a.allFinite()) << m.measure;
    EXPECT_FALSE(m.H_sample_from_a.allFinite()) << m.measure << ": no homography for a 6-DoF motion";
    EXPECT_TRUE(std::isnan(m.error_deg)) << m.measure << ": no in-plane reference";
    // The metrics are those of METRICS.md, computed from the row's own pose.
    EXPECT_NEAR(m.rre_deg, Geodesic(m.T_sample_from_a, f.sample.T_sample_from_a), 1e-6) << m.measure;
    EXPECT_NEAR(m.rte_m,
                (m.T_sample_from_a.topRightCorner<3, 1>() - f.sample.T_sample_from_a.topRightCorner<3, 1>()).norm(),
                1e-12)
        << m.measure;
    EXPECT_GE(m.rmse_m, 0) << m.measure;
    // Unrefined single measures within ~1.5 deg and 3 cm at this pose; MDv+ refined.
    const bool plus = m.measure == "MDv+";
    EXPECT_LT(m.rre_deg, plus ? 0.1 : 1.5) << m.measure;
    EXPECT_LT(m.rte_m, plus ? 0.005 : 0.03) << m.measure;
    if (m.measure_id < 10) {
      EXPECT_GT(m.ir_gt, 0.05) << m.measure;
      EXPECT_LE(m.ir_gt, 1.0) << m.measure;
    } else {
      EXPECT_TRUE(std::isnan(m.ir_gt)) << m.measure << ": a vote has no correspondences";
    }
  }
  EXPECT_EQ(Find(r, "MDv+").details["space"], "SE(3)");
  EXPECT_EQ(Find(r, "MDv+").details["refinement"]["status"], "accepted");
}

TEST(Evaluator, InPlaneRowsCarryTheHomographyAndAPose) {
  const Fixture f = Make(25.0);
  Evaluator ev(EvalConfig::Defaults(), 2);
  const SampleResult r = ev.Evaluate(f.scene, f.sample);
  for (const auto& m : r.measures) {
    ASSERT_TRUE(m.ok) << m.measure << ": " << m.reason;
    EXPECT_TRUE(std::isfinite(m.error_deg)) << m.measure;
    EXPECT_EQ(m.H_sample_from_a.allFinite(), m.measure_id < 10 && (m.measure_id < 4 || m.measure_id == 7)) << m.measure;
    EXPECT_TRUE(m.T_sample_from_a.allFinite()) << m.measure;
    EXPECT_LT(m.rre_deg, 1.0) << m.measure;
  }
}

TEST(Evaluator, ResultsDoNotDependOnTheThreadCountOnAViewSample) {
  const Fixture f = MakeView(-20, 10, -0.1);
  Evaluator one(EvalConfig::Defaults(), 1), two(EvalConfig::Defaults(), 2);
  const SampleResult a = one.Evaluate(f.scene, f.sample), b = two.Evaluate(f.scene, f.sample);
  ASSERT_EQ(a.measures.size(), b.measures.size());
  for (std::size_t i = 0; i < a.measures.size(); ++i) {
    const MeasureResult &x = a.measures[i], &y = b.measures[i];
    EXPECT_EQ(x.ok, y.ok) << x.measure;
    EXPECT_EQ(std::memcmp(x.T_sample_from_a.data(), y.T_sample_from_a.data(), 16 * sizeof(double)), 0) << x.measure;
    EXPECT_EQ(std::memcmp(&x.ir_gt, &y.ir_gt, sizeof(double)), 0) << x.measure;
  }
}

TEST(Evaluator, ResultsDoNotDependOnTheThreadCount) {
  const Fixture f = Make(35.0);
  Evaluator one(EvalConfig::Defaults(), 1), two(EvalConfig::Defaults(), 2);
  const SampleResult a = one.Evaluate(f.scene, f.sample), b = two.Evaluate(f.scene, f.sample);
  ASSERT_EQ(a.measures.size(), b.measures.size());
  for (std::size_t i = 0; i < a.measures.size(); ++i) {
    const MeasureResult &x = a.measures[i], &y = b.measures[i];
    EXPECT_EQ(x.ok, y.ok) << x.measure;
    EXPECT_EQ(std::memcmp(&x.computed_rotation_deg, &y.computed_rotation_deg, sizeof(double)), 0)
        << x.measure << ": " << x.computed_rotation_deg << " vs " << y.computed_rotation_deg;
    EXPECT_EQ(x.inliers, y.inliers) << x.measure;
    EXPECT_EQ(x.correspondences, y.correspondences) << x.measure;
  }
}

TEST(Evaluator, NoDepthGivesFailed3DRowsAndAValidMdv) {
  Fixture f = Make(10.0);
  std::fill(f.sample.frame.xyz.begin(), f.sample.frame.xyz.end(), kInvalidDepth);
  Evaluator ev(EvalConfig::Defaults(), 2);
  const SampleResult r = ev.Evaluate(f.scene, f.sample);
  for (const char* name : {"FPFH", "SHOT352", "SHOT1344", "MD3dR", "MD3dUR"}) {
    EXPECT_FALSE(Find(r, name).ok) << name;
    EXPECT_FALSE(Find(r, name).reason.empty()) << name;
  }
  for (const char* name : {"SIFT", "MD2dR"}) EXPECT_TRUE(Find(r, name).ok) << name << ": " << Find(r, name).reason;
  const MeasureResult& mdv = Find(r, "MDv");
  ASSERT_TRUE(mdv.ok) << mdv.reason;
  EXPECT_LT(mdv.abs_error_deg, 0.3);
}

TEST(Evaluator, NoTextureGivesFailed2DRowsAndAValidMdv) {
  Fixture f = Make(10.0);
  std::fill(f.sample.frame.rgb.begin(), f.sample.frame.rgb.end(), 128);
  Evaluator ev(EvalConfig::Defaults(), 2);
  const SampleResult r = ev.Evaluate(f.scene, f.sample);
  for (const char* name : {"SIFT", "SURF", "ORB", "BRISK", "MD2dR"}) {
    EXPECT_FALSE(Find(r, name).ok) << name;
    EXPECT_FALSE(Find(r, name).reason.empty()) << name;
  }
  const MeasureResult& mdv = Find(r, "MDv");
  ASSERT_TRUE(mdv.ok) << mdv.reason << " " << mdv.details.dump();
  EXPECT_LT(mdv.abs_error_deg, 0.6);
}

TEST(EvalConfig, FileRoundTripAndClearErrors) {
  const std::string dir = test::TempDir("cfg");
  EvalConfig c = EvalConfig::Defaults();
  c.Set("ransac2d.threshold_px", "1.5");
  c.Set("ransac2d.model", "similarity");
  c.Set("match3d.best_k", "99");
  // Keys of the measures' own sections, nested ones included ([mdv_plus] before [mdv_plus.icp]).
  c.Set("features3d.fpfh.radius_factor", "0.25");
  c.Set("md3dur.with_shot1344", "true");
  c.Set("mdv_plus.model2d", "affine");
  c.Set("mdv_plus.refine_max_depth_m", "1.75");
  c.Set("mdv_plus.icp.max_iterations", "7");
  c.Set("vote.vote_threshold_deg", "0.3");
  EXPECT_NE(c.ToJson(), EvalConfig::Defaults().ToJson());
  AtomicWriteText(dir + "/c.toml", c.ToToml());
  EXPECT_EQ(EvalConfig::FromFile(dir + "/c.toml").ToJson(), c.ToJson());
  AtomicWriteText(dir + "/c.json", c.ToJson().dump());
  EXPECT_EQ(EvalConfig::FromFile(dir + "/c.json").ToJson(), c.ToJson());
  // The defaults come from the components' structs.
  EXPECT_EQ(EvalConfig::Defaults().ToJson()["match2d"]["best_k"], 100);
  EXPECT_EQ(EvalConfig::Defaults().ToJson()["vote"]["vote_threshold_deg"], 0.2);
  auto expect_error = [&](const std::string& text, const std::string& fragment) {
    AtomicWriteText(dir + "/bad.toml", text);
    try {
      EvalConfig::FromFile(dir + "/bad.toml");
      ADD_FAILURE() << "accepted: " << text;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(dir + "/bad.toml"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  expect_error("[ransac2d]\nthreshold_pix = 1\n", "ransac2d.threshold_pix");
  expect_error("[ransac2d]\nthreshold_px = \"big\"\n", "ransac2d.threshold_px");
  expect_error("[ransac2d]\nmodel = \"projective\"\n", "model");
  expect_error("[match2d\nbest_k = 1\n", "TOML error");
  expect_error("[run]\nmeasures = \"SIFT,NOPE\"\n", "NOPE");
  EXPECT_THROW(c.Set("nope.field", "1"), Error);
  // A key that moved into its descriptor's section is refused, naming where it went.
  expect_error("[features2d]\norb_levels = 4\n", "features2d.orb.levels");
  expect_error("[features2d.orb]\nlevels = 0\n", "features2d.orb.levels = 0: must be >= 1");
  // The report profile sets the 2014 run's values; an explicit value after it wins.
  EvalConfig r = EvalConfig::Defaults();
  r.Set("run.profile", "report");
  EXPECT_EQ(r.ToJson()["ransac2d"]["threshold_px"], 0.1);
  EXPECT_EQ(r.ToJson()["features3d"]["profile"], "report");
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mdreg

namespace mdreg {
namespace {

// A 3-5 m room (Kinect sigma 2-4 cm): the depth-adaptive 3D parameters keep the cost bounded and
// MDv+ still recovers the rotation; the derived parameters are recorded with the results.
TEST(Evaluator, FarRoomSceneStaysBoundedAndAccurate) {
  SynthOptions o;
  o.min_depth_m = 3.0;
  o.max_depth_m = 5.0;
  o.random_seed = 2;
  const SynthPair pair = SynthesizeScene(o);
  Fixture f;
  f.scene.name = "room";
  f.scene.a = pair.a;
  f.scene.b = pair.b;
  f.sample.scene = "room";
  f.sample.name = SampleName(20);
  f.sample.rotation_deg = f.sample.reference_angle_deg = 20;
  f.sample.frame = RotateFrame(f.scene.b, 20, &f.sample.image_mask);
  Evaluator ev(EvalConfig::Defaults(), 2);
  const SampleResult r = ev.Evaluate(f.scene, f.sample);
  const MeasureResult& fpfh = Find(r, "FPFH");
  ASSERT_TRUE(fpfh.details.contains("derived3d"));
  const Json& d = fpfh.details["derived3d"];
  EXPECT_GT(d["median_depth_m"].get<double>(), 3.0);
  EXPECT_GT(d["leaf_size_m"].get<double>(), 0.05) << "the leaf follows the noise at depth";
  EXPECT_LE(d["model_points"].get<std::size_t>(),
            EvalConfig::Defaults().ToJson()["features3d"]["max_points"].get<std::size_t>());
  EXPECT_LE(fpfh.details["keypoints_b"].get<std::size_t>(),
            EvalConfig::Defaults().ToJson()["features3d"]["max_keypoints"].get<std::size_t>());
  const MeasureResult& plus = Find(r, "MDv+");
  ASSERT_TRUE(plus.ok) << plus.reason;
  // Measured 0.002-0.010 deg on this room at 0/20/45 deg; 2D votes carry it where 3D is coarse.
  EXPECT_LT(plus.abs_error_deg, 0.05);
}

// ---- Register (mdreg/register.hpp): two frames in, no ground truth; Score is its own step ----

// Equal element by element, NaN equal to NaN.
bool SameBits(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) return false;
  for (Eigen::Index i = 0; i < a.size(); ++i)
    if (!(a(i) == b(i) || (std::isnan(a(i)) && std::isnan(b(i))))) return false;
  return true;
}

// Details without their timings (every key naming seconds, and prepare3d's stage times).
Json Untimed(const Json& j) {
  if (j.is_object()) {
    Json out = Json::object();
    for (const auto& [k, v] : j.items())
      if (k.find("seconds") == std::string::npos && k != "prepare3d") out[k] = Untimed(v);
    return out;
  }
  if (j.is_array()) {
    Json out = Json::array();
    for (const Json& v : j) out.push_back(Untimed(v));
    return out;
  }
  return j;
}

RegisterOptions Only(const std::string& measures, int threads = 1) {
  RegisterOptions o;
  o.config.Set("run.measures", measures);
  o.threads = threads;
  return o;
}

TEST(Register, TwoFramesGiveTheViewsPoseWithoutItsGroundTruth) {
  const Fixture f = MakeView(15, -10, 0.1);
  const Registration r = Register(f.scene.a, f.sample.frame, Only("SIFT,FPFH,MD2dR,MDv+", 2));
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_EQ(r.pose_from, "MDv+");
  EXPECT_LT(Geodesic(r.T_b_from_a, f.sample.T_sample_from_a), 0.1);
  EXPECT_LT((r.T_b_from_a.topRightCorner<3, 1>() - f.sample.T_sample_from_a.topRightCorner<3, 1>()).norm(), 0.005);
  ASSERT_EQ(r.measures.size(), 4u);
  for (const MeasureEstimate& m : r.measures) {
    EXPECT_TRUE(m.ok && m.has_pose) << m.measure << ": " << m.reason;
    EXPECT_GT(m.inliers, 0u) << m.measure;
    EXPECT_LE(m.inliers, m.correspondences) << m.measure;
  }
  EXPECT_FALSE(r.Find("SIFT")->match_px_a.empty());
  EXPECT_FALSE(r.Find("FPFH")->match_m_a.empty());
  const Json j = ToJson(r);
  EXPECT_EQ(j["measures"].size(), 4u);
  EXPECT_TRUE(j["measures"][0]["H_b_from_a"][0][0].is_null()) << "NaN is null";
  EXPECT_EQ(j["provenance"]["seed_key"], "register");
  // Results do not depend on the thread count.
  const Registration one = Register(f.scene.a, f.sample.frame, Only("SIFT,FPFH,MD2dR,MDv+", 1));
  EXPECT_TRUE(SameBits(one.T_b_from_a, r.T_b_from_a));
}

TEST(Register, APreparedModelServesManyFramesAndOnlyItsOwnRegistrar) {
  const Fixture view = MakeView(-20, 5, -0.1);
  const Fixture rotated = Make(30);
  const RegisterOptions o = Only("ORB,SHOT352,MDv+");
  const Registrar reg(o);
  const PreparedModel model = reg.PrepareModel(view.scene.a);
  for (const Frame* b : {&view.sample.frame, &rotated.sample.frame}) {
    const Registration once = reg.Register(model, *b);
    const Registration alone = Register(view.scene.a, *b, o);
    EXPECT_EQ(once.ok, alone.ok);
    EXPECT_TRUE(SameBits(once.T_b_from_a, alone.T_b_from_a));
    for (std::size_t k = 0; k < once.measures.size(); ++k)
      EXPECT_EQ(once.measures[k].inliers, alone.measures[k].inliers) << once.measures[k].measure;
  }
  const Registrar other(o);
  EXPECT_THROW(
      {
        try {
          other.Register(model, view.sample.frame);
        } catch (const Error& e) {
          EXPECT_NE(std::string(e.what()).find("another Registrar"), std::string::npos) << e.what();
          throw;
        }
      },
      Error);
  // A registrar made after the first is gone, perhaps at its address: the model is still not its.
  PreparedModel stale;
  {
    const Registrar first(Only("SIFT"));
    stale = first.PrepareModel(view.scene.a);
  }
  const Registrar second(Only("ORB"));
  EXPECT_THROW(second.Register(stale, view.sample.frame), Error);
  PairOptions bad_mask;
  bad_mask.image_mask.assign(10, 1);
  EXPECT_THROW(reg.Register(model, view.sample.frame, bad_mask), Error);
  RegisterOptions pose_from = o;
  pose_from.pose_from = "SIFT";  // not selected
  EXPECT_THROW(Registrar{pose_from}, Error);
}

// Evaluator caches the model per scene and runs at 2 threads; a fresh registrar at 1 thread, with
// the sample's pair options, then Score, gives the same row to the bit.
TEST(Register, TheEvaluatorsCachedModelGivesWhatAFreshRegistrarAndScoreGive) {
  for (const Fixture& f : {Make(30), MakeView(15, -10, 0.1)}) {
    Evaluator ev(EvalConfig::Defaults(), 2);
    const SampleResult evaluated = ev.Evaluate(f.scene, f.sample);
    RegisterOptions o;
    o.threads = 1;
    const Registrar reg(o);
    const SampleResult scored =
        Score(f.scene, f.sample, reg.Register(reg.PrepareModel(f.scene.a), f.sample.frame, PairOptionsFor(f.sample)));
    ASSERT_EQ(evaluated.measures.size(), scored.measures.size());
    for (std::size_t k = 0; k < scored.measures.size(); ++k) {
      const MeasureResult& a = evaluated.measures[k];
      const MeasureResult& b = scored.measures[k];
      EXPECT_EQ(a.ok, b.ok) << b.measure;
      EXPECT_TRUE(SameBits(a.T_sample_from_a, b.T_sample_from_a)) << b.measure;
      EXPECT_TRUE(SameBits(a.H_sample_from_a, b.H_sample_from_a)) << b.measure;
      Eigen::VectorXd ea(10), eb(10);
      ea << a.rre_deg, a.rte_m, a.ir_gt, a.error_deg, a.rmse_m, a.ir_mutual, a.info_error_m2, a.superglue_error_deg,
          a.imc_error_deg, a.computed_rotation_deg;
      eb << b.rre_deg, b.rte_m, b.ir_gt, b.error_deg, b.rmse_m, b.ir_mutual, b.info_error_m2, b.superglue_error_deg,
          b.imc_error_deg, b.computed_rotation_deg;
      EXPECT_TRUE(SameBits(ea, eb)) << b.measure;
      EXPECT_EQ(a.reason, b.reason) << b.measure;
      EXPECT_EQ(a.bestk_fraction_px, b.bestk_fraction_px) << b.measure;
      EXPECT_EQ(Untimed(a.details).dump(), Untimed(b.details).dump()) << b.measure;
    }
    // A registration made for another motion model is not scored against this sample.
    PairOptions wrong = PairOptionsFor(f.sample);
    wrong.motion = wrong.motion == MotionModel::kSixDof ? MotionModel::kInPlane : MotionModel::kSixDof;
    RegisterOptions sift = Only("SIFT");
    const Registrar r2(sift);
    EXPECT_THROW(Score(f.scene, f.sample, r2.Register(r2.PrepareModel(f.scene.a), f.sample.frame, wrong)), Error);
  }
}

// Each descriptor owns its options section (features2d.sift, .orb, ...; eval/src/measures/NAME.cpp):
// its keys are the configuration's, copied with it, and reach the descriptor that declared them.
TEST(EvalConfig, EachDescriptorOwnsItsSection) {
  EvalConfig c = EvalConfig::Defaults();
  EXPECT_EQ(c.ToJson()["features2d"]["orb"]["features"], 500);
  EXPECT_EQ(c.ToJson()["features2d"]["sift"]["octave_layers"], 3);
  EXPECT_EQ(c.ToJson()["features2d"]["surf"]["octaves"], 4);
  EXPECT_FALSE(c.ToJson()["features2d"].contains("orb_features")) << "no longer in the shared 2D options";
  try {
    c.Set("features2d.sift_features", "10");
    ADD_FAILURE() << "the old key was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("features2d.sift.features"), std::string::npos) << e.what();
  }
  c.Set("features2d.orb.features", "40");
  const EvalConfig copy = c;  // deep: a later change to c leaves it
  c.Set("features2d.orb.features", "500");
  EXPECT_EQ(copy.ToJson()["features2d"]["orb"]["features"], 40);
  const Fixture f = Make(30);
  RegisterOptions few = Only("ORB");
  few.config = copy;
  few.config.Set("run.measures", "ORB");
  const Registration r = Register(f.scene.a, f.sample.frame, few);
  const Registration d = Register(f.scene.a, f.sample.frame, Only("ORB"));
  EXPECT_LE(r.measures.at(0).keypoints_a, 40u);
  EXPECT_GT(d.measures.at(0).keypoints_a, 100u);
}

// The combinations and votes own their sections too: MD3dUR's `md3dur`, MDv's `vote`, MDv+'s
// `mdv_plus` (with the keys that were in `run`), each reaching its measure.
TEST(EvalConfig, EachCombinationAndVoteOwnsItsSection) {
  EvalConfig c = EvalConfig::Defaults();
  EXPECT_EQ(c.ToJson()["mdv_plus"]["model2d"], "similarity");
  EXPECT_EQ(c.ToJson()["mdv_plus"]["refine_max_depth_m"], 2.5);
  EXPECT_EQ(c.ToJson()["vote"]["vote_threshold_deg"], 0.2);
  EXPECT_FALSE(c.ToJson()["run"].contains("refine_max_depth_m")) << "no longer in run";
  for (const auto& [from, to] :
       {std::pair<std::string, std::string>{"run.refine_max_depth_m", "mdv_plus.refine_max_depth_m"},
        {"run.mdv_plus_model2d", "mdv_plus.model2d"},
        {"run.md3dur_with_shot1344", "md3dur.with_shot1344"}}) {
    try {
      c.Set(from, "1");
      ADD_FAILURE() << from << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("is now '" + to + "'"), std::string::npos) << e.what();
    }
  }
  EvalConfig bad = c;
  bad.Set("mdv_plus.refine_max_depth_m", "0");
  EXPECT_THROW(bad.Check(), Error);

  const Fixture f = Make(30);
  auto plus = [&](const std::string& key, const std::string& value) {
    EvalConfig o = EvalConfig::Defaults();
    o.Set("run.measures", "SIFT,ORB,FPFH,MDv+");
    if (!key.empty()) o.Set(key, value);
    const SampleResult r = Evaluator(o, 2).Evaluate(f.scene, f.sample);
    return Find(r, "MDv+").details;
  };
  const Json defaults = plus("", "");
  EXPECT_EQ(defaults["model2d_votes"], "similarity");
  ASSERT_TRUE(defaults.contains("refinement")) << defaults.dump();
  EXPECT_TRUE(defaults.at("refinement").contains("initial_deg"))
      << "the milk table-top (0.74 m) is refined by default: " << defaults.dump();
  EXPECT_EQ(plus("mdv_plus.model2d", "homography")["model2d_votes"], "homography");
  const Json shallow = plus("mdv_plus.refine_max_depth_m", "0.5");
  ASSERT_TRUE(shallow.contains("refinement") && shallow.at("refinement").contains("reason")) << shallow.dump();
  EXPECT_FALSE(shallow.at("refinement").contains("initial_deg")) << "not refined: " << shallow.dump();
  EXPECT_NE(shallow.at("refinement").at("reason").get<std::string>().find("mdv_plus.refine_max_depth_m"),
            std::string::npos)
      << shallow.dump();

  EXPECT_EQ(c.ToJson()["md3dur"]["with_shot1344"], false);
  RegisterOptions three = Only("MD3dUR", 2);
  const Registration two_way = Register(f.scene.a, f.sample.frame, three);
  three.config.Set("md3dur.with_shot1344", "true");
  const Registration three_way = Register(f.scene.a, f.sample.frame, three);
  ASSERT_NE(two_way.Find("MD3dUR"), nullptr);
  ASSERT_NE(three_way.Find("MD3dUR"), nullptr);
  EXPECT_LT(three_way.Find("MD3dUR")->correspondences, two_way.Find("MD3dUR")->correspondences)
      << "SHOT1344's matches intersected too";
}

// A vote that needs more than the estimates declares hooks; the evaluator runs them by the entry,
// knowing the vote by no id: prepare_model once per model, prepare_pair once per pair, and the
// vote sees both states.
TEST(Register, AVotesHooksRunOncePerModelAndOncePerPair) {
  struct Counts {
    std::atomic<int> model{0}, pair{0}, vote{0}, saw_both{0};
  };
  static Counts counts;
  eval::VoteHooks hooks;
  hooks.prepare_model = [](const eval::VoteModelInput& in) -> eval::VoteState {
    ++counts.model;
    return std::make_shared<const int>(static_cast<int>(in.a.Pixels()));
  };
  hooks.prepare_pair = [](const eval::VotePairInput& in) -> eval::VoteState {
    ++counts.pair;
    if (!in.model_state) return nullptr;
    return std::make_shared<const int>(*static_cast<const int*>(in.model_state) + 1);
  };
  const int id = eval::RegisterVote(
      "HookedMedian",
      [](const eval::VoteInput& in) {
        ++counts.vote;
        if (in.model_state && in.pair_state &&
            *static_cast<const int*>(in.pair_state) == *static_cast<const int*>(in.model_state) + 1)
          ++counts.saw_both;
        return test::Median2D(in);
      },
      hooks);
  EXPECT_GE(id, kFirstPluginMeasureId);
  const Fixture view = MakeView(15, -10, 0.1);
  const Registrar reg(Only("SIFT,ORB,HookedMedian", 2));
  const PreparedModel model = reg.PrepareModel(view.scene.a);
  EXPECT_EQ(counts.model.load(), 1);
  for (int k = 0; k < 3; ++k) {
    const Registration r = reg.Register(model, view.sample.frame);
    ASSERT_TRUE(r.ok) << r.reason;
    EXPECT_EQ(r.pose_from, "HookedMedian") << "the last selected, not declared default";
  }
  EXPECT_EQ(counts.model.load(), 1);
  EXPECT_EQ(counts.pair.load(), 3);
  EXPECT_EQ(counts.vote.load(), 3);
  EXPECT_EQ(counts.saw_both.load(), 3);
}

// The hpatches protocol's curve: every 2D descriptor's mutual nearest neighbours of all keypoints,
// scored at 1..10 px against the ground truth; MD2dR and the 3D measures have none.
TEST(Evaluator, TwoDDescriptorsCarryTheHpatchesCurve) {
  for (const Fixture& f : {Make(30), MakeView(15, -10, 0.1)}) {
    EvalConfig c = EvalConfig::Defaults();
    c.Set("run.measures", "SIFT,ORB,MD2dR,FPFH");
    Evaluator ev(c, 2);
    const SampleResult r = ev.Evaluate(f.scene, f.sample);
    for (const char* name : {"SIFT", "ORB"}) {
      const MeasureResult& m = Find(r, name);
      ASSERT_EQ(m.mma_mutual_px.size(), 10u) << name;
      for (std::size_t k = 1; k < 10; ++k) EXPECT_GE(m.mma_mutual_px[k], m.mma_mutual_px[k - 1]) << name;
      // Most mutual matches of a real frame against itself, moved, are right within 10 px, but
      // not all (the ratio test and best-K that the measure's own matches pass are not applied).
      EXPECT_GT(m.mma_mutual_px[9], 0.5) << name;
      EXPECT_LT(m.mma_mutual_px[0], 1.0) << name;
    }
    EXPECT_TRUE(Find(r, "MD2dR").mma_mutual_px.empty());
    EXPECT_TRUE(Find(r, "FPFH").mma_mutual_px.empty());
  }
}

// 3dmatch's FMR over tau1: each 3D descriptor's IR over all its mutual matches at 1..20 cm, the
// 10 cm entry its ir_mutual; 2D and fused measures have none.
TEST(Evaluator, ThreeDDescriptorsCarryTheirInlierRatioOverTau1) {
  const Fixture f = MakeView(15, -10, 0.1);
  EvalConfig c = EvalConfig::Defaults();
  c.Set("run.measures", "SIFT,FPFH,SHOT352,MD3dR");
  Evaluator ev(c, 2);
  const SampleResult r = ev.Evaluate(f.scene, f.sample);
  for (const char* name : {"FPFH", "SHOT352"}) {
    const MeasureResult& m = Find(r, name);
    ASSERT_EQ(m.ir_mutual_tau1.size(), 20u) << name;
    for (std::size_t k = 1; k < 20; ++k) EXPECT_GE(m.ir_mutual_tau1[k], m.ir_mutual_tau1[k - 1]) << name;
    EXPECT_EQ(m.ir_mutual_tau1[9], m.ir_mutual) << name;
    // Mutual matches of a frame against itself, moved: many within 20 cm, fewer within 1 cm.
    EXPECT_GT(m.ir_mutual_tau1[19], m.ir_mutual_tau1[0]) << name;
  }
  for (const char* name : {"SIFT", "MD3dR"}) EXPECT_TRUE(Find(r, name).ir_mutual_tau1.empty()) << name;
}

// The console's protocol tables: a per-scene protocol (3dmatch, imc) prints each scene's row, then
// the mean over scenes, the same values summary.csv holds; a pooled one (auc) prints no scene rows.
TEST(SummaryTable, PerSceneProtocolsPrintEachSceneThenTheirMean) {
  std::vector<SampleResult> results;
  // Scene a: 2 pairs, one registered (info error 0.01 <= 0.04); scene b: 1 pair, registered.
  for (const auto& [scene, info] : std::vector<std::pair<std::string, double>>{{"a", 0.01}, {"a", 0.5}, {"b", 0.0}}) {
    SampleResult r;
    r.scene = scene;
    r.sample = "s" + std::to_string(results.size());
    r.kind = SampleKind::kView;
    MeasureResult m;
    m.measure_id = 4;
    m.measure = "FPFH";
    m.ok = true;
    m.T_sample_from_a.setIdentity();
    m.rre_deg = m.rte_m = 0;
    m.info_error_m2 = info;
    r.measures.push_back(m);
    results.push_back(r);
  }
  const std::vector<std::string> protocols = {"3dmatch", "auc"};
  const std::vector<SummaryRow> all = Summarize(results, protocols);
  ASSERT_EQ(all.size(), 1u);
  EXPECT_DOUBLE_EQ(all[0].Metric("3dmatch.rr"), (0.5 + 1.0) / 2);  // per scene, then the mean
  const std::string table = SummaryTable(all, SummarizeByScene(results, protocols));
  std::istringstream in(table.substr(table.find("protocol 3dmatch")));
  std::vector<std::vector<std::string>> lines;
  for (std::string line; std::getline(in, line) && !line.empty();) {
    std::istringstream words(line);
    lines.emplace_back(std::istream_iterator<std::string>(words), std::istream_iterator<std::string>());
  }
  ASSERT_EQ(lines.size(), 5u) << table;  // title, header, a, b, (all)
  EXPECT_EQ(lines[1][0], "scene");
  EXPECT_EQ(lines[2][0], "a");
  EXPECT_EQ(lines[2][4], "0.5000");  // rr of scene a
  EXPECT_EQ(lines[3][0], "b");
  EXPECT_EQ(lines[3][4], "1.0000");
  EXPECT_EQ(lines[4][0], "(all)");
  EXPECT_EQ(lines[4][4], "0.7500");
  const std::string auc = table.substr(table.find("protocol auc"));
  EXPECT_EQ(auc.find("(all)"), std::string::npos) << auc;
  EXPECT_EQ(auc.find("\na "), std::string::npos) << auc;
}

TEST(Register, AVoteIsOneFileAndOneRegistrationLine) {
  const int id = eval::RegisterVote("Median2D", test::Median2D);  // the registration line
  EXPECT_GE(id, kFirstPluginMeasureId);
  for (const Fixture& f : {MakeView(15, -10, 0.1), Make(30)}) {
    EvalConfig c = EvalConfig::Defaults();
    c.Set("run.measures", "SIFT,SURF,ORB,BRISK,Median2D");
    Evaluator ev(c, 2);
    const SampleResult r = ev.Evaluate(f.scene, f.sample);
    ASSERT_EQ(r.measures.size(), 5u);
    const MeasureResult& m = Find(r, "Median2D");
    ASSERT_TRUE(m.ok) << m.reason;
    EXPECT_EQ(m.measure_id, id);
    EXPECT_EQ(m.inliers, 5u) << "the four 2D descriptors' estimates and MD2dR's";
    if (IsInPlane(f.sample.kind)) {
      EXPECT_LT(m.abs_error_deg, 0.5) << "scored on the angle";
    } else {
      EXPECT_LT(m.rre_deg, 0.5) << "scored in SE(3)";
      EXPECT_LT(m.rte_m, 0.01);
    }
    if (!IsInPlane(f.sample.kind)) continue;
    // It is the median: between the smallest and the largest 2D estimate of the angle.
    double lo = 1e9, hi = -1e9;
    for (const MeasureResult& x : r.measures)
      if (x.measure != "Median2D") {
        lo = std::min(lo, x.computed_rotation_deg);
        hi = std::max(hi, x.computed_rotation_deg);
      }
    EXPECT_GE(m.computed_rotation_deg, lo - 1e-9);
    EXPECT_LE(m.computed_rotation_deg, hi + 1e-9);
  }
}

}  // namespace
}  // namespace mdreg
