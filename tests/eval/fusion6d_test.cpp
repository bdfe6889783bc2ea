// MDv and MDv+ on SE(3) (eval/src/fusion/mdv6d.cpp): known answers on synthetic pose votes, and
// MDv+'s ICP refinement on a real view sample of the milk frame.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "fusion/feature_refine.hpp"
#include "fusion/fusion.hpp"
#include "mdreg/catalogue.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/pcd_io.hpp"
#include "mdreg/view.hpp"
#include "metrics/metrics.hpp"
#include "test_data.hpp"

namespace mdreg::eval {
namespace {

constexpr double kPi = 3.14159265358979323846;

// The truth of the synthetic cases: yaw 12, pitch -7, roll 3 about a pivot at 1 m, plus a shift.
Eigen::Matrix4d Truth() {
  ViewPose p;
  p.yaw_deg = 12;
  p.pitch_deg = -7;
  p.roll_deg = 3;
  p.tx_m = 0.05;
  p.tz_m = -0.1;
  return ViewTransform(p, 1.0);
}

// T moved by a rotation of angle_deg about `axis` (applied after T) and a translation shift.
Eigen::Matrix4d Perturb(const Eigen::Matrix4d& T, double angle_deg, Eigen::Vector3d axis, Eigen::Vector3d shift_m) {
  Eigen::Matrix4d D = Eigen::Matrix4d::Identity();
  D.topLeftCorner<3, 3>() = Eigen::AngleAxisd(angle_deg * kPi / 180, axis.normalized()).toRotationMatrix();
  Eigen::Matrix4d out = D * T;
  out.topRightCorner<3, 1>() += shift_m;
  return out;
}

// An ok pose estimate whose residual, spread and inliers predict sigma_deg, with sigma_m.
Estimate PoseVote(int id, const Eigen::Matrix4d& T, double sigma_deg = 0.05, double sigma_m = 0.003,
                  std::size_t inliers = 50) {
  Estimate e;
  e.measure_id = id;
  e.ok = true;
  e.has_pose = true;
  e.T_sample_from_a = T;
  e.rotation_deg = AngleFromRigidDeg(T);
  e.correspondences = 2 * inliers;
  e.inliers = inliers;
  e.inlier_rate = 0.5;
  e.inlier_spread = 0.3;
  e.residual_rms = sigma_deg * kPi / 180.0 * e.inlier_spread * std::sqrt(double(inliers));
  e.translation_sigma_m = sigma_m;
  return e;
}

double Rre(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  return RotationErrorDeg(a.topLeftCorner<3, 3>(), b.topLeftCorner<3, 3>());
}
double Rte(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  return (a.topRightCorner<3, 1>() - b.topRightCorner<3, 1>()).norm();
}

Eigen::Matrix4d MatrixFromFusedJson(const Json& rows) {
  Eigen::Matrix4d T;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) T(r, c) = rows.at(r).at(c).get<double>();
  return T;
}

MdvPlusOptions NoRefine() {
  MdvPlusOptions o;
  o.refine = false;
  return o;
}

const Eigen::Vector3d kX(1, 0, 0), kY(0, 1, 0), kZ(0, 0, 1);

TEST(Mdv6D, ClustersByRotationThenTranslationAndAveragesTheWinner) {
  const Eigen::Matrix4d T = Truth();
  // Four votes within 0.1 deg and 5 mm of the truth, one 2D outlier (3 deg off) and a 3D vote
  // with the right rotation but 0.2 m off in translation: it must not join.
  const std::vector<Estimate> in = {PoseVote(kSift, Perturb(T, 0.05, kX, {0.002, 0, 0})),
                                    PoseVote(kSurf, Perturb(T, 3.0, kY, {0, 0, 0})),
                                    PoseVote(kOrb, Perturb(T, 0.08, kY, {0, -0.003, 0})),
                                    PoseVote(kFpfh, Perturb(T, 0.04, kZ, {0, 0, 0.004})),
                                    PoseVote(kShot352, Perturb(T, 0.0, kZ, {0.2, 0, 0})),
                                    PoseVote(kMd3dR, Perturb(T, 0.06, -kX, {-0.001, 0.001, 0}))};
  const FusionResult r = MultiDescriptorVote6D(in, VoteOptions{});
  ASSERT_TRUE(r.estimate.ok) << r.estimate.reason;
  ASSERT_GE(r.winner, 0);
  const VoteCluster& w = r.clusters[r.winner];
  EXPECT_EQ(w.members, (std::vector<int>{kSift, kOrb, kFpfh, kMd3dR}));
  EXPECT_EQ(r.clusters.size(), 3u);  // the winner, SURF's, SHOT352's
  EXPECT_TRUE(r.estimate.has_pose);
  // The mean of four votes each within 0.08 deg / 5 mm lies within those bounds.
  EXPECT_LT(Rre(r.estimate.T_sample_from_a, T), 0.08);
  EXPECT_LT(Rte(r.estimate.T_sample_from_a, T), 0.005);
  // The translation is the plain mean of the members'.
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int i : {0, 2, 3, 5}) mean += in[i].T_sample_from_a.topRightCorner<3, 1>();
  EXPECT_NEAR((r.estimate.T_sample_from_a.topRightCorner<3, 1>() - mean / 4).norm(), 0, 1e-12);
}

TEST(Mdv6D, AnchorsAtTheFirstVoteAsTheReport) {
  // The report's order dependence, kept: SIFT at +0.15 deg anchors; FPFH at -0.1 deg is 0.25 deg
  // from it and starts its own cluster although it is nearer the truth.
  const Eigen::Matrix4d T = Truth();
  const std::vector<Estimate> in = {PoseVote(kSift, Perturb(T, 0.15, kX, {0, 0, 0})),
                                    PoseVote(kFpfh, Perturb(T, -0.1, kX, {0, 0, 0}))};
  const FusionResult r = MultiDescriptorVote6D(in, VoteOptions{});
  EXPECT_EQ(r.clusters.size(), 2u);
  EXPECT_FALSE(r.estimate.ok);  // no cluster holds both modalities
  EXPECT_NE(r.estimate.reason.find("both 2D and 3D"), std::string::npos) << r.estimate.reason;
}

TEST(Mdv6D, NoPoseNoVote) {
  Estimate failed;
  failed.measure_id = kSift;
  failed.reason = "too few matches";
  Estimate no_pose = PoseVote(kFpfh, Truth());
  no_pose.has_pose = false;
  const FusionResult r = MultiDescriptorVote6D({failed, no_pose}, VoteOptions{});
  EXPECT_FALSE(r.estimate.ok);
  EXPECT_NE(r.estimate.reason.find("no estimate voted"), std::string::npos);
  EXPECT_FALSE(r.estimate.T_sample_from_a.allFinite());  // no made-up motion
}

TEST(MdvPlus6D, WeightsPreciseVotesAndIgnoresOutliers) {
  const Eigen::Matrix4d T = Truth();
  // A precise 3D vote 0.01 deg / 0.5 mm off, coarse 2D votes 0.15-0.2 deg off to one side, and
  // a far outlier. The weighted mean must sit much nearer the precise vote than a plain mean.
  const std::vector<Estimate> in = {PoseVote(kSift, Perturb(T, 0.15, kX, {0.004, 0, 0}), 0.1, 0.006),
                                    PoseVote(kSurf, Perturb(T, 0.2, kX, {0.005, 0, 0}), 0.1, 0.006),
                                    PoseVote(kOrb, Perturb(T, 4.0, kY, {0.05, 0, 0}), 0.1, 0.006),
                                    PoseVote(kFpfh, Perturb(T, 0.01, kX, {0.0005, 0, 0}), 0.01, 0.0005)};
  const FusionResult r = MdvPlus6D(in, Frame{}, Frame{}, NoRefine());
  ASSERT_TRUE(r.estimate.ok) << r.estimate.reason;
  const VoteCluster& w = r.clusters[r.winner];
  EXPECT_EQ(w.members, (std::vector<int>{kSift, kSurf, kFpfh}));
  EXPECT_TRUE(w.has_2d && w.has_3d);
  EXPECT_LT(Rre(r.estimate.T_sample_from_a, T), 0.02);
  EXPECT_LT(Rte(r.estimate.T_sample_from_a, T), 0.001);
  // A plain mean of the three members would be ~0.12 deg off.
  EXPECT_EQ(r.estimate.details["source"], "fused");
}

TEST(MdvPlus6D, IsOrderFreeToTheBit) {
  const Eigen::Matrix4d T = Truth();
  std::vector<Estimate> in = {PoseVote(kSift, Perturb(T, 0.12, kX, {0.003, 0, 0}), 0.08),
                              PoseVote(kOrb, Perturb(T, -0.05, kY, {0, 0.002, 0}), 0.1),
                              PoseVote(kFpfh, Perturb(T, 0.03, kZ, {0, 0, 0.001}), 0.03),
                              PoseVote(kMd3dR, Perturb(T, 0.07, kX, {0.001, 0, 0}), 0.05)};
  const Eigen::Matrix4d first = MdvPlus6D(in, Frame{}, Frame{}, NoRefine()).estimate.T_sample_from_a;
  std::reverse(in.begin(), in.end());
  std::swap(in[1], in[2]);
  const Eigen::Matrix4d second = MdvPlus6D(in, Frame{}, Frame{}, NoRefine()).estimate.T_sample_from_a;
  EXPECT_TRUE(first == second) << first << "\n" << second;
}

TEST(MdvPlus6D, NeedsBothModalitiesWhenBothVote) {
  const Eigen::Matrix4d T = Truth();
  // Coherent 2D votes far from coherent 3D votes: no mode holds both.
  const std::vector<Estimate> in = {PoseVote(kSift, T), PoseVote(kSurf, Perturb(T, 0.01, kX, {0, 0, 0})),
                                    PoseVote(kFpfh, Perturb(T, 5.0, kY, {0.1, 0, 0})),
                                    PoseVote(kShot352, Perturb(T, 5.01, kY, {0.1, 0, 0}))};
  const FusionResult r = MdvPlus6D(in, Frame{}, Frame{}, NoRefine());
  EXPECT_FALSE(r.estimate.ok);
  EXPECT_NE(r.estimate.reason.find("modalities disagree"), std::string::npos) << r.estimate.reason;
  MdvPlusOptions any = NoRefine();
  any.require_both_modalities = false;
  EXPECT_TRUE(MdvPlus6D(in, Frame{}, Frame{}, any).estimate.ok);
}

// A real view sample: the milk frame seen from yaw 10, pitch -6, roll 2, moved 5 cm sideways and
// 10 cm nearer, with Kinect noise synthesised in the view. Votes 0.2-0.35 deg and 4-9 mm off.
TEST(MdvPlus6D, IcpRefinesTheFusedPoseOnARealViewSample) {
  SceneRecord scene;
  scene.name = "milk";
  scene.a = LoadPcd(test::MilkPcd());
  KinectNoiseOptions noise;
  noise.random_seed = 3;
  scene.b = SynthesizeKinectB(scene.a, noise);
  scene.b_origin = "synthesized";
  PlannedPose pose;
  pose.pose.yaw_deg = 10;
  pose.pose.pitch_deg = -6;
  pose.pose.roll_deg = 2;
  pose.pose.tx_m = 0.05;
  pose.pose.tz_m = -0.1;
  pose.source = "pose";
  const SampleRecord sample = MakeViewSample(scene, pose, MedianDepth(scene.a), ViewSampleOptions{});
  const Eigen::Matrix4d T = sample.T_sample_from_a;
  const std::vector<Estimate> in = {PoseVote(kSift, Perturb(T, 0.3, kX, {0.006, 0, 0}), 0.15, 0.008),
                                    PoseVote(kSurf, Perturb(T, 0.35, kY, {0, 0.009, 0}), 0.2, 0.01),
                                    PoseVote(kFpfh, Perturb(T, 0.2, kZ, {0, 0, 0.004}), 0.1, 0.004),
                                    PoseVote(kMd3dR, Perturb(T, 0.25, -kX, {0.005, 0, 0}), 0.12, 0.005)};
  MdvPlusOptions options;
  options.icp = IcpOptionsForDepth(scene.a, options.icp);
  const FusionResult r = MdvPlus6D(in, scene.a, sample.frame, options);
  ASSERT_TRUE(r.estimate.ok) << r.estimate.reason;
  const Json& ref = r.estimate.details["refinement"];
  ASSERT_EQ(ref["status"], "accepted") << ref.dump(1);
  const Eigen::Matrix4d fused = MatrixFromFusedJson(r.estimate.details["fused_T"]);
  const double rre = Rre(r.estimate.T_sample_from_a, T), rte = Rte(r.estimate.T_sample_from_a, T);
  std::printf("milk view: fused %.4f deg %.4f m, ICP %.4f deg %.4f m, fitness %.3f, %.2f s\n", Rre(fused, T),
              Rte(fused, T), rre, rte, ref["fitness"].get<double>(), ref["seconds"].get<double>());
  EXPECT_LT(rre, 0.05);
  EXPECT_LT(rte, 0.002);
  EXPECT_LT(rre, Rre(fused, T));
}

// The refinement over every vote's matches: 2D reprojections (0.5 px noise) and noisier 3D pairs
// (5 mm) of a known motion; the duplicates a combination repeats count once; the fit recovers the
// motion from 0.1 deg off, and its sigma predicts its error.
TEST(FeatureRefine, RecoversTheMotionFromBothModalitiesAtTheirOwnScales) {
  const Eigen::Matrix4d T = Truth();
  const Intrinsics k{525, 525, 319.5, 239.5};
  std::mt19937 rng(7);
  std::normal_distribution<double> px(0, 0.5), m(0, 0.005);
  std::uniform_real_distribution<double> u(-0.6, 0.6), z(0.8, 2.0);
  auto sift = std::make_shared<FeatureEvidence>(), fpfh = std::make_shared<FeatureEvidence>();
  for (int i = 0; i < 300; ++i) {
    const Eigen::Vector3d a(u(rng), u(rng), z(rng));
    const Eigen::Vector3d q = T.topLeftCorner<3, 3>() * a + T.topRightCorner<3, 1>();
    sift->a_m.push_back(a);
    sift->b_px.emplace_back(k.fx * q.x() / q.z() + k.cx + px(rng), k.fy * q.y() / q.z() + k.cy + px(rng));
    if (i % 3 == 0) {
      fpfh->a_m.push_back(a);
      fpfh->b_m.push_back(q + Eigen::Vector3d(m(rng), m(rng), m(rng)));
    }
  }
  // 20 gross outliers in 2D (off by 40 px): outside the inlier test at the start.
  for (int i = 0; i < 20; ++i) {
    sift->a_m.push_back(Eigen::Vector3d(u(rng), u(rng), z(rng)));
    sift->b_px.emplace_back(320 + 40 * (i % 5), 240 - 40 * (i % 4));
  }
  const auto md2dr = std::make_shared<FeatureEvidence>(*sift);  // MD2dR repeats SIFT's matches
  const Eigen::Matrix4d start = Perturb(T, 0.1, kY, {0.002, -0.001, 0});
  FeatureRefineOptions o;  // reprojections and one scale per modality: what this case checks
  o.inlier_m = 0.03;
  o.lift_2d = false;
  o.scale_per_measure = false;
  const FeatureRefineResult r = RefineOnFeatures({sift.get(), md2dr.get(), fpfh.get()}, k, start, o);
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_EQ(r.given_2d, 320u);  // SIFT's 320, MD2dR's copies merged
  EXPECT_EQ(r.given_3d, 100u);
  EXPECT_LE(r.kept_2d, 300u + 2u);
  EXPECT_GE(r.kept_2d, 290u);
  EXPECT_NEAR(r.scale_px, 0.5, 0.1);  // each modality's residual scale, from the data
  EXPECT_NEAR(r.scale_m, 0.005, 0.0015);
  const double rre = Rre(r.T_sample_from_a, T), rte = Rte(r.T_sample_from_a, T);
  std::printf("feature refinement: %.4f deg %.5f m (sigma %.4f deg %.5f m), %d iterations\n", rre, rte, r.sigma_deg,
              r.sigma_m, r.iterations);
  EXPECT_LT(rre, 4 * r.sigma_deg);
  EXPECT_LT(rte, 4 * r.sigma_m);
  EXPECT_LT(rre, 0.03);
  EXPECT_GT(r.sigma_deg, 0.001);  // not overconfident: 300 points at 0.5 px give ~0.005 deg

  // Too few pairs, or none near the start, is a failure with a reason, never a pose.
  const FeatureRefineResult none = RefineOnFeatures({fpfh.get()}, k, Perturb(T, 5, kX, {0.2, 0, 0}), o);
  EXPECT_FALSE(none.ok);
  EXPECT_NE(none.reason.find("agree with the fused pose"), std::string::npos) << none.reason;
}

// The ray noise model (ray_noise_2d): lifted 2D pairs precise across their rays (0.5 px) and noisy
// along them (3 mm at 1 m, growing with depth squared), points 0.8-4 m deep. The fit estimates
// both scales from the residuals, and through the far points' bearings it recovers the rotation
// better than the isotropic model, which weighs a far point by its depth error as a whole.
TEST(FeatureRefine, RayNoiseModelKeepsTheBearingsOfFarPoints) {
  const Eigen::Matrix4d T = Truth();
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const Intrinsics k{525, 525, 319.5, 239.5};
  std::mt19937 rng(11);
  std::normal_distribution<double> n01(0, 1);
  std::uniform_real_distribution<double> u(-0.5, 0.5), z(0.8, 4.0);
  // A point seen at x, moved across its ray by 0.5 px and along it by 0.003 z^2 (one draw each).
  auto observe = [&](const Eigen::Vector3d& x) {
    const Eigen::Vector3d ray = x.normalized();
    Eigen::Vector3d across = ray.cross(Eigen::Vector3d::UnitX()).normalized();
    const Eigen::Vector3d across2 = ray.cross(across);
    const double sl = 0.5 * x.z() / k.fx, sa = 0.003 * x.z() * x.z();
    across = across * n01(rng) * sl + across2 * n01(rng) * sl;
    return Eigen::Vector3d(x + across + ray * n01(rng) * sa);
  };
  auto surf = std::make_shared<FeatureEvidence>();
  for (int i = 0; i < 400; ++i) {
    const double d = z(rng);
    const Eigen::Vector3d a(u(rng) * d, u(rng) * d * 0.75, d);
    const Eigen::Vector3d q = R * a + T.topRightCorner<3, 1>();
    surf->a_m.push_back(observe(a));
    surf->b_m.push_back(observe(q));
    surf->b_px.emplace_back(k.fx * q.x() / q.z() + k.cx, k.fy * q.y() / q.z() + k.cy);
  }
  const Eigen::Matrix4d start = Perturb(T, 0.1, kY, {0.002, -0.001, 0});
  FeatureRefineOptions o;
  o.inlier_m = 0.2;  // every pair takes part: the models differ in weights, not in selection
  o.lift_2d = true;
  o.ray_noise_2d = false;
  const FeatureRefineResult iso = RefineOnFeatures({surf.get()}, k, start, o);
  o.ray_noise_2d = true;
  const FeatureRefineResult ray = RefineOnFeatures({surf.get()}, k, start, o);
  ASSERT_TRUE(iso.ok) << iso.reason;
  ASSERT_TRUE(ray.ok) << ray.reason;
  EXPECT_NEAR(ray.scale_ray_px, 0.5, 0.1);      // across the ray: each side's pixel error
  EXPECT_NEAR(ray.scale_ray_z, 0.003, 0.0008);  // along it, at 1 m
  const double rre_iso = Rre(iso.T_sample_from_a, T), rre_ray = Rre(ray.T_sample_from_a, T);
  std::printf("ray noise: isotropic %.4f deg %.5f m, ray model %.4f deg %.5f m (sigma %.4f deg)\n", rre_iso,
              Rte(iso.T_sample_from_a, T), rre_ray, Rte(ray.T_sample_from_a, T), ray.sigma_deg);
  EXPECT_LT(rre_ray, 0.6 * rre_iso);
  EXPECT_LT(rre_ray, 4 * ray.sigma_deg);
}

// Near-duplicates across descriptors (dedup_px), on a real frame's geometry (grabber 1, its own
// depth): one descriptor (SURF-like) finds 150 details over the whole image with independent
// errors; three others (SIFT-, ORB-, BRISK-like) find the same 120 details of one textured patch
// (the left third), each within 0.3 px of the others, and so share that patch's error: one draw
// of noise per detail and a 1.5 cm depth bias along the rays. Counted as 360 observations they
// pull the fit toward the patch's bias; counted as the 120 they are, they do not.
TEST(FeatureRefine, NearDuplicatesOfSeveralDescriptorsCountOnceOnARealFrame) {
  const Frame a = LoadPcd(test::GrabberPcd(1));
  const Intrinsics& k = a.intrinsics;
  const Eigen::Matrix4d T = Truth();
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = T.topRightCorner<3, 1>();
  std::mt19937 rng(5);
  std::normal_distribution<double> n01(0, 1);
  std::uniform_int_distribution<int> col(0, a.width - 1), row(0, a.height - 1), left(0, a.width / 3 - 1);
  auto valid_point = [&](auto& pick_u) {
    for (;;) {
      const int u = pick_u(rng), v = row(rng);
      const float* p = a.Point(u, v);
      if (std::isfinite(p[2]) && p[2] > 0.3) return Eigen::Vector3d(p[0], p[1], p[2]);
    }
  };
  auto noise = [&](double s) { return Eigen::Vector3d(s * n01(rng), s * n01(rng), s * n01(rng)); };
  auto add = [&](FeatureEvidence* e, const Eigen::Vector3d& x_a, const Eigen::Vector3d& x_b) {
    e->a_m.push_back(x_a);
    e->b_m.push_back(x_b);
    e->b_px.emplace_back(k.fx * x_b.x() / x_b.z() + k.cx, k.fy * x_b.y() / x_b.z() + k.cy);
  };
  FeatureEvidence surf, sift, orb, brisk;
  for (int i = 0; i < 150; ++i) {
    const Eigen::Vector3d x = valid_point(col);
    add(&surf, x, R * x + t + noise(0.003));
  }
  for (int i = 0; i < 120; ++i) {
    const Eigen::Vector3d x = valid_point(left);
    const Eigen::Vector3d q = R * x + t;
    const Eigen::Vector3d shared = q + 0.015 * q.normalized() + noise(0.003);  // the patch's error
    for (FeatureEvidence* e : {&sift, &orb, &brisk}) {
      // Each descriptor places the detail within 0.3 px (at this depth) of the others.
      const Eigen::Vector3d jitter_a = noise(0.3 * x.z() / k.fx), jitter_b = noise(0.3 * q.z() / k.fx);
      add(e, x + jitter_a, shared + jitter_b);
    }
  }
  const Eigen::Matrix4d start = Perturb(T, 0.05, kY, {0.001, 0, 0});
  FeatureRefineOptions o;
  o.inlier_m = 0.05;  // every pair takes part: the rules differ in weights, not in selection
  const std::vector<const FeatureEvidence*> evidence = {&surf, &sift, &orb, &brisk};
  const FeatureRefineResult plain = RefineOnFeatures(evidence, k, start, o);
  o.dedup_px = 3;
  const FeatureRefineResult dedup = RefineOnFeatures(evidence, k, start, o);
  ASSERT_TRUE(plain.ok) << plain.reason;
  ASSERT_TRUE(dedup.ok) << dedup.reason;
  EXPECT_DOUBLE_EQ(plain.dedup_ratio, 1.0);
  EXPECT_NEAR(dedup.dedup_ratio, (150.0 + 120.0) / (150.0 + 360.0), 0.02);  // the copies weigh 1/3 each
  const double rre_plain = Rre(plain.T_sample_from_a, T), rre_dedup = Rre(dedup.T_sample_from_a, T);
  const double rte_plain = Rte(plain.T_sample_from_a, T), rte_dedup = Rte(dedup.T_sample_from_a, T);
  std::printf("near-duplicates: counted %.4f deg %.5f m, merged %.4f deg %.5f m\n", rre_plain, rte_plain, rre_dedup,
              rte_dedup);
  EXPECT_LT(rre_dedup, 0.75 * rre_plain);
  EXPECT_LT(rte_dedup, 0.75 * rte_plain);
}

// The depth slope (depth_slope), on a real frame's depth (grabber 1): 300 keypoints, each found
// 1 px from its true pixel, so its lifted point takes the depth one pixel over; on a depth edge
// that is centimetres off along the ray, on a smooth surface a millimetre. The sample is A moved
// by 0.5 deg and 5 mm (its depth is A's within a pixel there, so A serves as the sample frame for
// the slopes). Weighed by their slope, the edge keypoints no longer pull the fit.
TEST(FeatureRefine, DepthSlopeDiscountsKeypointsOnDepthEdgesOfARealFrame) {
  const Frame a = LoadPcd(test::GrabberPcd(1));
  const Intrinsics& k = a.intrinsics;
  const Eigen::Matrix4d T = Perturb(Eigen::Matrix4d::Identity(), 0.5, Eigen::Vector3d(1, 2, 0), {0.005, 0, 0.002});
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = T.topRightCorner<3, 1>();
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> col(2, a.width - 3), row(2, a.height - 3);
  std::normal_distribution<double> n01(0, 1);
  auto lift = [&](int u, int v) {
    const float* p = a.Point(u, v);
    return Eigen::Vector3d(p[0], p[1], p[2]);
  };
  auto valid = [&](int u, int v) { return std::isfinite(a.Point(u, v)[2]) && a.Point(u, v)[2] > 0.3; };
  FeatureEvidence orb;
  int edges = 0;
  while (orb.a_m.size() < 300) {
    const int u = col(rng), v = row(rng), du = (rng() % 2) ? 1 : -1;
    if (!valid(u, v) || !valid(u + du, v)) continue;
    const bool edge = std::abs(a.Point(u + du, v)[2] - a.Point(u, v)[2]) > 0.03;
    if (!edge && edges < 60 && orb.a_m.size() >= 240) continue;  // a fifth of them on edges
    edges += edge;
    const Eigen::Vector3d q = R * lift(u, v) + t;
    orb.a_m.push_back(lift(u + du, v));  // the keypoint 1 px off: the depth one pixel over
    orb.b_m.push_back(q + 0.001 * Eigen::Vector3d(n01(rng), n01(rng), n01(rng)));
    orb.b_px.emplace_back(k.fx * q.x() / q.z() + k.cx + n01(rng), k.fy * q.y() / q.z() + k.cy + n01(rng));
  }
  ASSERT_GE(edges, 40);
  FeatureRefineOptions o;
  o.inlier_m = 0.5;  // every pair takes part: the rules differ in weights, not in selection
  o.huber_k = 1e9;   // and no robust loss, so that only the slope model can discount the edges
  const FeatureRefineResult plain = RefineOnFeatures({&orb}, k, T, o, &a, &a);
  o.depth_slope = true;
  const FeatureRefineResult slope = RefineOnFeatures({&orb}, k, T, o, &a, &a);
  ASSERT_TRUE(plain.ok) << plain.reason;
  ASSERT_TRUE(slope.ok) << slope.reason;
  EXPECT_GT(slope.slope_delta_px, 0.5);  // the keypoints' pixel error, read off their reprojections
  const double rre_plain = Rre(plain.T_sample_from_a, T), rre_slope = Rre(slope.T_sample_from_a, T);
  const double rte_plain = Rte(plain.T_sample_from_a, T), rte_slope = Rte(slope.T_sample_from_a, T);
  std::printf("depth slope (%d of 300 on edges): plain %.4f deg %.5f m, slope-weighted %.4f deg %.5f m\n", edges,
              rre_plain, rte_plain, rre_slope, rte_slope);
  EXPECT_LT(rre_slope, 0.5 * rre_plain);
  EXPECT_LT(rte_slope, 0.5 * rte_plain);
}

// The failure the real-motion benchmark found (issue 22): the votes agree closely, ICP on a real
// pair converges 0.4 deg away from them, and the old absolute bound (0.5 deg) accepted it. The
// bound now comes from the votes' own agreement, so that move is rejected and the fused pose
// stands. Real frames: grabber 1 -> 2, a captured pair that moved 0.86 deg.
TEST(MdvPlus6D, RejectsARefinementFarOutsideTheVotesAgreementOnARealPair) {
  const Frame a = LoadPcd(test::GrabberPcd(1));
  Frame b = LoadPcd(test::GrabberPcd(2));
  Frame a_k = a;
  a_k.intrinsics = b.intrinsics = Intrinsics{525, 525, 320, 240};
  MdvPlusOptions options;
  options.icp = IcpOptionsForDepth(a_k, options.icp);
  const IcpResult optimum = PointToPlaneIcp(a_k, b, options.icp);
  ASSERT_TRUE(optimum.converged) << optimum.reason;
  // Four votes within 0.02 deg and 1 mm of each other, all 0.4 deg (about the optical axis) from
  // where ICP goes.
  const Eigen::Matrix4d centre = Perturb(optimum.T_target_from_source, 0.4, kZ, {0, 0, 0});
  const std::vector<Estimate> in = {PoseVote(kSift, Perturb(centre, 0.02, kX, {0.001, 0, 0}), 0.02, 0.001),
                                    PoseVote(kBrisk, Perturb(centre, 0.02, -kX, {-0.001, 0, 0}), 0.02, 0.001),
                                    PoseVote(kShot352, Perturb(centre, 0.02, kY, {0, 0.001, 0}), 0.02, 0.001),
                                    PoseVote(kMd3dR, Perturb(centre, 0.02, -kY, {0, -0.001, 0}), 0.02, 0.001)};
  const FusionResult r = MdvPlus6D(in, a_k, b, options);
  ASSERT_TRUE(r.estimate.ok) << r.estimate.reason;
  const Json& ref = r.estimate.details["refinement"];
  EXPECT_GT(ref["shift_deg"].get<double>(), 0.3) << ref.dump(1);                // ICP did go back to its optimum
  EXPECT_LT(ref["shift_deg"].get<double>(), options.max_refinement_shift_deg);  // within the old bound
  EXPECT_EQ(ref["status"], "rejected") << ref.dump(1);
  EXPECT_LT(ref["bound_deg"].get<double>(), 0.2) << ref.dump(1);
  const Eigen::Matrix4d fused = MatrixFromFusedJson(r.estimate.details["fused_T"]);
  EXPECT_TRUE(r.estimate.T_sample_from_a == fused);
  EXPECT_EQ(r.estimate.details["source"], "fused");
}

}  // namespace
}  // namespace mdreg::eval
