// Point-to-plane ICP: the measured residual motion of the real grabber pair 1 -> 2, a known
// synthetic rotation, determinism, and failures that must not crash.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>

#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/icp.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/pcd_io.hpp"
#include "test_data.hpp"

namespace mdreg {
namespace {

constexpr double kDeg = 180.0 / M_PI;

double ZAngleDeg(const Eigen::Matrix4d& T) { return std::atan2(T(1, 0), T(0, 0)) * kDeg; }
double TranslationM(const Eigen::Matrix4d& T) { return T.block<3, 1>(0, 3).norm(); }
double TotalAngleDeg(const Eigen::Matrix4d& T) {
  return Eigen::AngleAxisd(Eigen::Matrix3d(T.block<3, 3>(0, 0))).angle() * kDeg;
}

// The grabber frames 1 and 2 were measured before the project (point-to-plane ICP, Open3D):
// 0.86 deg total rotation, -0.62 deg about the optical axis, 7.3 mm translation (issue 2).
TEST(Icp, GrabberPairResidualMatchesTheMeasurement) {
  const Intrinsics k{525, 525, 320, 240};
  const Frame a = LoadPcd(test::GrabberPcd(1), k);
  const Frame b = LoadPcd(test::GrabberPcd(2), k);
  const IcpResult r = PointToPlaneIcp(a, b, IcpOptions{});
  ASSERT_TRUE(r.converged) << r.reason;
  EXPECT_NEAR(TotalAngleDeg(r.T_target_from_source), 0.86, 0.1);
  EXPECT_NEAR(ZAngleDeg(r.T_target_from_source), -0.62, 0.1);
  EXPECT_NEAR(TranslationM(r.T_target_from_source) * 1000, 7.3, 2.0);
  EXPECT_GT(r.fitness, 0.95);  // same scene, 0.25 s apart
  EXPECT_GT(r.rmse_m, 0.0);
  EXPECT_LT(r.rmse_m, 0.01);
  EXPECT_GT(r.source_points, 50000u);  // pixel_step 2 on 640x480 with ~90 % valid depth
  // The inverse direction measures the inverse motion.
  const IcpResult back = PointToPlaneIcp(b, a, IcpOptions{});
  ASSERT_TRUE(back.converged) << back.reason;
  EXPECT_NEAR(ZAngleDeg(back.T_target_from_source), -ZAngleDeg(r.T_target_from_source), 0.03);
  std::printf(
      "grabber 1->2: total %.3f deg, z %.3f deg, t %.2f mm, fitness %.3f, rmse %.2f mm, "
      "%d iterations, %.3f s\n",
      TotalAngleDeg(r.T_target_from_source), ZAngleDeg(r.T_target_from_source),
      TranslationM(r.T_target_from_source) * 1000, r.fitness, r.rmse_m * 1000, r.iterations, r.seconds);
}

// Exact ground truth: B synthesised from the milk frame with Kinect noise and rotated by a
// known angle. The noise is zero-mean and ~1.4 mm at 0.74 m over ~60k points, so the angle is
// recovered to a few thousandths of a degree; 0.02 deg leaves margin for the re-gridding of
// RotateFrame.
TEST(Icp, RecoversAKnownRotationAndTranslation) {
  const Frame a = LoadPcd(test::MilkPcd());
  KinectNoiseOptions noise;
  noise.random_seed = 7;
  const Frame b = RotateFrame(SynthesizeKinectB(a, noise), 3.0);
  const IcpResult r = PointToPlaneIcp(a, b, IcpOptions{});
  ASSERT_TRUE(r.converged) << r.reason;
  EXPECT_NEAR(ZAngleDeg(r.T_target_from_source), 3.0, 0.02);
  EXPECT_LT(TranslationM(r.T_target_from_source), 0.002);
  // From a wrong initial guess (1 deg and 2 cm off) to the same answer.
  Eigen::Matrix4d initial = RotationAboutOpticalAxis(2.0);
  initial(0, 3) = 0.02;
  const IcpResult r2 = PointToPlaneIcp(a, b, IcpOptions{}, initial);
  ASSERT_TRUE(r2.converged) << r2.reason;
  EXPECT_NEAR(ZAngleDeg(r2.T_target_from_source), 3.0, 0.02);
}

TEST(Icp, IsDeterministic) {
  const Frame a = LoadPcd(test::MilkPcd());
  const Frame b = RotateFrame(SynthesizeKinectB(a, KinectNoiseOptions{}), 1.0);
  IcpOptions options;
  options.pixel_step = 4;
  const IcpResult r1 = PointToPlaneIcp(a, b, options);
  const IcpResult r2 = PointToPlaneIcp(a, b, options);
  ASSERT_TRUE(r1.converged) << r1.reason;
  EXPECT_EQ(r1.T_target_from_source, r2.T_target_from_source);
  EXPECT_EQ(r1.fitness, r2.fitness);
  EXPECT_EQ(r1.iterations, r2.iterations);
}

// A target prepared ahead (PrepareIcpTarget) gives the one-call result bit for bit, reused across
// sources and initial guesses, with and without the voxel grid; other target options are refused.
TEST(Icp, PreparedTargetGivesTheSameResult) {
  const Frame a = LoadPcd(test::MilkPcd());
  const Frame b = RotateFrame(SynthesizeKinectB(a, KinectNoiseOptions{}), 4.0);
  for (const double voxel_m : {0.0, 0.01}) {
    IcpOptions options;
    options.voxel_m = voxel_m;
    const std::shared_ptr<const IcpTarget> prepared = PrepareIcpTarget(b, options);
    for (const double start_deg : {0.0, 3.0}) {
      const Eigen::Matrix4d initial = RotationAboutOpticalAxis(start_deg);
      const IcpResult want = PointToPlaneIcp(a, b, options, initial);
      const IcpResult got = PointToPlaneIcp(a, *prepared, options, initial);
      ASSERT_TRUE(want.converged) << want.reason;
      EXPECT_EQ(got.T_target_from_source, want.T_target_from_source) << "voxel " << voxel_m;
      EXPECT_EQ(got.fitness, want.fitness);
      EXPECT_EQ(got.rmse_m, want.rmse_m);
      EXPECT_EQ(got.iterations, want.iterations);
      EXPECT_EQ(got.target_points, want.target_points);
      EXPECT_GE(got.seconds, 0.0);
    }
    // Iterations and distances are the run's, not the target's: they may differ.
    IcpOptions run = options;
    run.max_iterations = 60;
    run.max_correspondence_m = 0.08;
    EXPECT_EQ(PointToPlaneIcp(a, *prepared, run).T_target_from_source, PointToPlaneIcp(a, b, run).T_target_from_source);
    IcpOptions other = options;
    other.pixel_step = 4;
    EXPECT_THROW(PointToPlaneIcp(a, *prepared, other), Error);
  }
  // A target without usable depth prepares, and the run says why it cannot.
  Frame empty = a;
  std::fill(empty.xyz.begin(), empty.xyz.end(), kInvalidDepth);
  const IcpResult r = PointToPlaneIcp(a, *PrepareIcpTarget(empty, IcpOptions{}), IcpOptions{});
  EXPECT_FALSE(r.converged);
  EXPECT_NE(r.reason.find("target"), std::string::npos) << r.reason;
}

TEST(Icp, VoxelOptionWorks) {
  const Frame a = LoadPcd(test::MilkPcd());
  const Frame b = RotateFrame(SynthesizeKinectB(a, KinectNoiseOptions{}), 2.0);
  IcpOptions options;
  options.voxel_m = 0.01;
  const IcpResult r = PointToPlaneIcp(a, b, options);
  ASSERT_TRUE(r.converged) << r.reason;
  EXPECT_NEAR(ZAngleDeg(r.T_target_from_source), 2.0, 0.05);
  EXPECT_LT(r.source_points, 30000u);
}

TEST(Icp, NoValidDepthFailsWithAReason) {
  const Frame a = LoadPcd(test::MilkPcd());
  Frame empty = a;
  std::fill(empty.xyz.begin(), empty.xyz.end(), kInvalidDepth);
  const IcpResult r = PointToPlaneIcp(a, empty, IcpOptions{});
  EXPECT_FALSE(r.converged);
  EXPECT_NE(r.reason.find("target"), std::string::npos) << r.reason;
  const IcpResult r2 = PointToPlaneIcp(empty, a, IcpOptions{});
  EXPECT_FALSE(r2.converged);
  EXPECT_NE(r2.reason.find("source"), std::string::npos) << r2.reason;
  // Disjoint clouds: no correspondence within reach.
  Eigen::Matrix4d far = Eigen::Matrix4d::Identity();
  far(0, 3) = 5.0;
  const IcpResult r3 = PointToPlaneIcp(a, a, IcpOptions{}, far);
  EXPECT_FALSE(r3.converged);
  EXPECT_NE(r3.reason.find("correspondences"), std::string::npos) << r3.reason;
}

// A single plane fixes only three of the six degrees of freedom.
TEST(Icp, APlaneIsDegenerate) {
  Frame plane = Frame::Allocate(160, 120, Intrinsics{525, 525, 80, 60});
  for (int v = 0; v < plane.height; ++v) {
    for (int u = 0; u < plane.width; ++u) {
      float* p = plane.Point(u, v);
      p[2] = 1.0f;
      p[0] = static_cast<float>((u - 80) / 525.0);
      p[1] = static_cast<float>((v - 60) / 525.0);
    }
  }
  const IcpResult r = PointToPlaneIcp(plane, plane, IcpOptions{});
  EXPECT_FALSE(r.converged);
  EXPECT_NE(r.reason.find("degenerate"), std::string::npos) << r.reason;
}

TEST(Icp, CheckNamesTheBadField) {
  IcpOptions o;
  o.pixel_step = 0;
  try {
    o.Check();
    FAIL() << "no exception";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("pixel_step"), std::string::npos);
  }
  o = IcpOptions{};
  o.coarse_correspondence_m = 0.01;  // narrower than the fine stage
  EXPECT_THROW(o.Check(), Error);
  o = IcpOptions{};
  o.max_correspondence_m = -1;
  EXPECT_THROW(o.Check(), Error);
}

}  // namespace
}  // namespace mdreg
