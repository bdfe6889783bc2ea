// Geometry conventions: the 2D and 3D ground truth describe the same motion, on real data.
#include <gtest/gtest.h>

#include <cmath>

#include "mdreg/geometry.hpp"
#include "mdreg/pcd_io.hpp"
#include "test_data.hpp"

namespace mdreg {
namespace {

Frame LoadMilkWithFittedIntrinsics() {
  Frame f = LoadPcd(test::MilkPcd());
  Intrinsics k;
  double rms = 1;
  EXPECT_TRUE(FitIntrinsics(f, &k, &rms));
  EXPECT_LT(rms, 0.01) << "the milk cloud is an exact back-projection";
  f.intrinsics = k;
  return f;
}

TEST(Geometry, WrapIsHalfOpenAtMinus180) {
  EXPECT_DOUBLE_EQ(WrapDeg(180.0), 180.0);
  EXPECT_DOUBLE_EQ(WrapDeg(-180.0), 180.0);
  EXPECT_DOUBLE_EQ(WrapDeg(190.0), -170.0);
  EXPECT_DOUBLE_EQ(WrapDeg(-190.0), 170.0);
  EXPECT_DOUBLE_EQ(WrapDeg(720.5), 0.5);
  EXPECT_NEAR(WrapDeg(359.9), -0.1, 1e-9);
}

TEST(Geometry, AnglesReadBackFromHAndT) {
  Intrinsics k;
  for (double r : {-90.0, -35.5, 0.0, 5.0, 60.0, 179.0}) {
    EXPECT_NEAR(AngleFromHomographyDeg(HomographyFromRotation(k, r)), r, 1e-9);
    EXPECT_NEAR(AngleFromRigidDeg(RotationAboutOpticalAxis(r)), r, 1e-9);
    EXPECT_NEAR(RotationMagnitudeDeg(RotationAboutOpticalAxis(r)), std::abs(r), 1e-6);
  }
}

TEST(Geometry, PositiveAngleTurnsXTowardsY) {
  // x right, y down: +90 deg takes a point right of the principal point to below it.
  Intrinsics k;
  Eigen::Vector3d p = HomographyFromRotation(k, 90.0) * Eigen::Vector3d(k.cx + 100, k.cy, 1);
  EXPECT_NEAR(p.x() / p.z(), k.cx, 1e-9);
  EXPECT_NEAR(p.y() / p.z(), k.cy + 100, 1e-9);
}

TEST(Geometry, HomographyAndRigidAgreeOnRealPoints) {
  const Frame a = LoadMilkWithFittedIntrinsics();
  const Intrinsics& k = a.intrinsics;
  for (double r : {5.0, 30.0, -45.0}) {
    const Eigen::Matrix4d t = RotationAboutOpticalAxis(r);
    const Eigen::Matrix3d h = HomographyFromRigid(k, t);
    double worst = 0;
    std::size_t n = 0;
    for (int v = 0; v < a.height; ++v)
      for (int u = 0; u < a.width; ++u) {
        if (!a.IsValid(a.Index(u, v))) continue;
        const float* p = a.Point(u, v);
        const Eigen::Vector3d q = t.topLeftCorner<3, 3>() * Eigen::Vector3d(p[0], p[1], p[2]);
        const Eigen::Vector2d through_t(k.fx * q.x() / q.z() + k.cx, k.fy * q.y() / q.z() + k.cy);
        const Eigen::Vector3d hu = h * Eigen::Vector3d(u, v, 1);
        worst = std::max(worst, (through_t - hu.hnormalized()).norm());
        ++n;
      }
    EXPECT_GT(n, 200000u);
    EXPECT_LT(worst, 0.01) << "rotation " << r << ": H and T disagree by " << worst << " px";
  }
}

TEST(Geometry, RotatedCloudStaysOrganizedAndExact) {
  const Frame a = LoadMilkWithFittedIntrinsics();
  const Intrinsics& k = a.intrinsics;
  std::vector<std::uint8_t> mask;
  const Frame s = RotateFrame(a, 30.0, &mask);
  ASSERT_EQ(s.width, a.width);
  ASSERT_EQ(s.height, a.height);
  std::size_t valid = 0;
  double worst = 0;
  for (int v = 0; v < s.height; ++v)
    for (int u = 0; u < s.width; ++u) {
      if (!s.IsValid(s.Index(u, v))) continue;
      ++valid;
      const float* p = s.Point(u, v);
      worst = std::max(worst, std::hypot(k.fx * p[0] / p[2] + k.cx - u, k.fy * p[1] / p[2] + k.cy - v));
    }
  // Nearest-neighbour resampling: a stored point projects within half a pixel diagonal of its pixel.
  EXPECT_LT(worst, 0.7072);
  EXPECT_GT(valid, a.CountValid() * 8 / 10);
  // Each stored point is exactly Rz * (a point of the source): its norm and z are preserved, so the
  // inverse rotation of every point lands on a source pixel that holds the same point.
  const Eigen::Matrix3d r_inv = RotationAboutOpticalAxis(-30.0).topLeftCorner<3, 3>();
  std::size_t exact = 0, checked = 0;
  for (int v = 0; v < s.height; v += 7)
    for (int u = 0; u < s.width; u += 7) {
      if (!s.IsValid(s.Index(u, v))) continue;
      const float* p = s.Point(u, v);
      const Eigen::Vector3d q = r_inv * Eigen::Vector3d(p[0], p[1], p[2]);
      const int su = static_cast<int>(std::lround(k.fx * q.x() / q.z() + k.cx));
      const int sv = static_cast<int>(std::lround(k.fy * q.y() / q.z() + k.cy));
      ++checked;
      const float* o = a.Point(su, sv);
      if (std::abs(o[0] - q.x()) < 1e-5 && std::abs(o[1] - q.y()) < 1e-5 && std::abs(o[2] - q.z()) < 1e-5) ++exact;
    }
  EXPECT_EQ(exact, checked);
  // The image mask marks what came from inside the source.
  std::size_t inside = 0;
  for (auto m : mask) inside += m;
  EXPECT_GT(inside, s.Pixels() * 6 / 10);
  EXPECT_LT(inside, s.Pixels());
}

TEST(Geometry, RotateThenUnrotateReturnsTheImage) {
  const Frame a = LoadPcd(test::GrabberPcd(1), Intrinsics{525, 525, 320, 240});
  std::vector<std::uint8_t> m1, m2;
  const Frame back = RotateFrame(RotateFrame(a, 25.0, &m1), -25.0, &m2);
  double sum = 0;
  std::size_t n = 0;
  for (int v = 40; v < a.height - 40; ++v)
    for (int u = 40; u < a.width - 40; ++u) {
      const std::size_t i = a.Index(u, v);
      if (!m2[i]) continue;
      for (int c = 0; c < 3; ++c) sum += std::abs(int(back.rgb[3 * i + c]) - int(a.rgb[3 * i + c]));
      n += 3;
    }
  ASSERT_GT(n, 300000u);
  // Two bilinear resamplings blur the image a little; a wrong sign or centre would give tens of levels.
  EXPECT_LT(sum / n, 4.0);
  const Frame wrong = RotateFrame(RotateFrame(a, 25.0), 25.0);
  double sum_wrong = 0;
  for (int v = 40; v < a.height - 40; ++v)
    for (int u = 40; u < a.width - 40; ++u)
      for (int c = 0; c < 3; ++c) sum_wrong += std::abs(int(wrong.Color(u, v)[c]) - int(a.Color(u, v)[c]));
  EXPECT_GT(sum_wrong / n, 4 * sum / n);
}

}  // namespace
}  // namespace mdreg
