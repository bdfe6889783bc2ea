// 6-DoF poses from 2D matches (eval/src/features2d/pose2d.cpp): exact correspondences of a real
// frame under a known view motion, with outliers, recovered by PnP and by the rigid fit.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "features2d/pose2d.hpp"
#include "mdreg/catalogue.hpp"
#include "mdreg/pcd_io.hpp"
#include "mdreg/view.hpp"
#include "metrics/metrics.hpp"
#include "test_data.hpp"

namespace mdreg::eval {
namespace {

struct Case {
  Frame a, b;
  Eigen::Matrix4d T;
  std::vector<cv::Point2f> pa, pb;
};

// A's pixels on a grid with depth, projected exactly by T into a noise-free view of A; then
// `outliers` random pairs.
Case Make(std::size_t outliers) {
  Case c;
  c.a = LoadPcd(test::MilkPcd());
  SceneRecord scene;
  scene.name = "milk";
  scene.a = c.a;
  scene.b = c.a;
  scene.b_origin = "synthesized";
  PlannedPose pose;
  pose.pose.yaw_deg = 12;
  pose.pose.pitch_deg = -8;
  pose.pose.tz_m = 0.1;
  pose.source = "pose";
  ViewSampleOptions o;
  o.add_noise = false;
  const SampleRecord s = MakeViewSample(scene, pose, MedianDepth(c.a), o);
  c.b = s.frame;
  c.T = s.T_sample_from_a;
  const Intrinsics& k = c.a.intrinsics;
  for (int v = 20; v < c.a.height; v += 23)
    for (int u = 20; u < c.a.width; u += 23) {
      const float* p = c.a.Point(u, v);
      if (!(std::isfinite(p[2]) && p[2] > 0)) continue;
      // A keypoint sits at the pixel centre its point was measured at.
      const cv::Point2f ka(static_cast<float>(k.fx * p[0] / p[2] + k.cx),
                           static_cast<float>(k.fy * p[1] / p[2] + k.cy));
      const Eigen::Vector3d q =
          c.T.topLeftCorner<3, 3>() * Eigen::Vector3d(p[0], p[1], p[2]) + c.T.topRightCorner<3, 1>();
      const cv::Point2f kb(static_cast<float>(k.fx * q.x() / q.z() + k.cx),
                           static_cast<float>(k.fy * q.y() / q.z() + k.cy));
      if (!LiftPixel(c.b, kb).allFinite()) continue;  // occluded or out of view
      c.pa.push_back(ka);
      c.pb.push_back(kb);
    }
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> x(0, 639), y(0, 479);
  for (std::size_t i = 0; i < outliers; ++i) {
    c.pa.emplace_back(x(rng), y(rng));
    c.pb.emplace_back(x(rng), y(rng));
  }
  return c;
}

double Rre(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  return RotationErrorDeg(a.topLeftCorner<3, 3>(), b.topLeftCorner<3, 3>());
}
double Rte(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  return (a.topRightCorner<3, 1>() - b.topRightCorner<3, 1>()).norm();
}

TEST(LiftPixel, BackProjectsThroughTheSubPixelPosition) {
  const Frame a = LoadPcd(test::MilkPcd());
  const Intrinsics& k = a.intrinsics;
  const int u = 320, v = 240;
  ASSERT_TRUE(std::isfinite(a.Point(u, v)[2]));
  const Eigen::Vector3d x = LiftPixel(a, cv::Point2f(u + 0.3f, v - 0.2f));
  const double z = a.Point(u, v)[2];
  EXPECT_NEAR(x.z(), z, 1e-6);
  EXPECT_NEAR(x.x(), (u + 0.3 - k.cx) * z / k.fx, 1e-6);
  EXPECT_NEAR(x.y(), (v - 0.2 - k.cy) * z / k.fy, 1e-6);
  EXPECT_FALSE(LiftPixel(a, cv::Point2f(-1, 10)).allFinite());
  EXPECT_FALSE(LiftPixel(a, cv::Point2f(10, 480.6f)).allFinite());
}

TEST(EstimatePose2D, PnpAndRigidRecoverAKnownViewMotionThroughOutliers) {
  const Case c = Make(150);  // ~25 % outliers
  ASSERT_GT(c.pa.size(), 450u);
  for (Pose2D method : {Pose2D::kPnp, Pose2D::kRigid}) {
    Pose2DOptions o;
    o.method = method;
    const Estimate e = EstimatePose2D(c.pa, c.pb, c.a, c.b, o, 0.01);
    ASSERT_TRUE(e.ok) << ToString(method) << ": " << e.reason;
    EXPECT_TRUE(e.has_pose);
    // Exact pixels; the depths are the nearest pixel's (up to half a pixel of the surface away).
    EXPECT_LT(Rre(e.T_sample_from_a, c.T), method == Pose2D::kPnp ? 0.02 : 0.1) << ToString(method);
    EXPECT_LT(Rte(e.T_sample_from_a, c.T), method == Pose2D::kPnp ? 0.0005 : 0.002) << ToString(method);
    // Rigid: a sample pixel's depth is that of the surface point drawn there, which at a depth
    // edge can be another surface, so some true pairs miss the 1 cm threshold.
    const std::size_t truth = c.pa.size() - 150;
    EXPECT_GE(e.inliers, method == Pose2D::kPnp ? truth - 10 : truth * 85 / 100) << ToString(method);
    std::printf("%s: rre %.4f deg, rte %.5f m, %zu inliers of %zu true pairs\n", ToString(method),
                Rre(e.T_sample_from_a, c.T), Rte(e.T_sample_from_a, c.T), e.inliers, truth);
    EXPECT_LE(e.inliers, c.pa.size() - 150 + 10) << ToString(method);  // random pairs are rarely consistent
    EXPECT_GT(e.translation_sigma_m, 0);
    // Same seed, same bits.
    const Estimate again = EstimatePose2D(c.pa, c.pb, c.a, c.b, o, 0.01);
    EXPECT_TRUE(again.T_sample_from_a == e.T_sample_from_a) << ToString(method);
  }
}

TEST(EstimatePose2D, FailsWithAReasonWithoutDepth) {
  Case c = Make(0);
  std::fill(c.a.xyz.begin(), c.a.xyz.end(), kInvalidDepth);
  const Estimate e = EstimatePose2D(c.pa, c.pb, c.a, c.b, Pose2DOptions{}, 0.01);
  EXPECT_FALSE(e.ok);
  EXPECT_FALSE(e.has_pose);
  EXPECT_NE(e.reason.find("too few pairs with depth"), std::string::npos) << e.reason;
  EXPECT_FALSE(e.T_sample_from_a.allFinite());  // no made-up motion
  EXPECT_EQ(e.details["pairs_without_depth"].get<std::size_t>(), c.pa.size());
}

}  // namespace
}  // namespace mdreg::eval
