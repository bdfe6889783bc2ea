// The standard metrics on hand-computed cases (eval/METRICS.md, mdreg/metrics.hpp).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <limits>

#include "mdreg/metrics.hpp"

namespace mdreg::metrics {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
Eigen::Matrix3d Rot(double deg, const Eigen::Vector3d& axis) {
  return Eigen::AngleAxisd(deg * M_PI / 180.0, axis.normalized()).toRotationMatrix();
}

TEST(Metrics, GeodesicRotationError) {
  const Eigen::Matrix3d I = Eigen::Matrix3d::Identity();
  EXPECT_EQ(RotationErrorDeg(I, I), 0.0);
  EXPECT_NEAR(RotationErrorDeg(Rot(30, Eigen::Vector3d::UnitZ()), I), 30.0, 1e-12);
  EXPECT_NEAR(RotationErrorDeg(I, Rot(-30, Eigen::Vector3d::UnitZ())), 30.0, 1e-12);  // unsigned
  // Rx(90)^T Ry(90) has trace 0: a rotation by 120 degrees.
  EXPECT_NEAR(RotationErrorDeg(Rot(90, Eigen::Vector3d::UnitX()), Rot(90, Eigen::Vector3d::UnitY())), 120.0, 1e-12);
  EXPECT_NEAR(RotationErrorDeg(Rot(180, Eigen::Vector3d::UnitZ()), I), 180.0, 1e-6);
  // Rounding puts the trace a hair above 3: clamped, never NaN.
  const Eigen::Matrix3d tiny = Rot(1e-9, Eigen::Vector3d(1, 2, 3));
  EXPECT_TRUE(std::isfinite(RotationErrorDeg(tiny, I)));
  EXPECT_LT(RotationErrorDeg(tiny * 1.0000000001, I), 1e-3);
  EXPECT_TRUE(std::isnan(RotationErrorDeg(Eigen::Matrix3d::Constant(kNaN), I)));
}

TEST(Metrics, TranslationErrorAndPointRmse) {
  EXPECT_DOUBLE_EQ(TranslationErrorM({1, 2, 2}, {0, 0, 0}), 3.0);
  const std::vector<Eigen::Vector3d> points = {{1, 0, 0}, {0, 1, 0}};
  Eigen::Matrix4d shifted = Eigen::Matrix4d::Identity();
  shifted(0, 3) = 0.1;
  EXPECT_NEAR(PointRmseM(points, shifted, Eigen::Matrix4d::Identity()), 0.1, 1e-15);
  // Rz(90) about the origin moves each point by sqrt(2).
  Eigen::Matrix4d turned = Eigen::Matrix4d::Identity();
  turned.topLeftCorner<3, 3>() = Rot(90, Eigen::Vector3d::UnitZ());
  EXPECT_NEAR(PointRmseM(points, turned, Eigen::Matrix4d::Identity()), std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(PointRmseM(points, turned, turned), 0.0, 1e-15);
  EXPECT_TRUE(std::isnan(PointRmseM({}, turned, turned)));
}

TEST(Metrics, RecallAndMaaCountFailuresAsWrongAndThresholdsInclusive) {
  // Inclusive thresholds: 1.0 deg and 0.02 m register at (1 deg, 2 cm); NaN (a failure) never does.
  EXPECT_DOUBLE_EQ(RegistrationRecall({0.5, 1.0, 1.5, kNaN}, {0.01, 0.02, 0.01, 0.0}, 1.0, 0.02), 0.5);
  EXPECT_DOUBLE_EQ(RegistrationRecall({0.5}, {0.021}, 1.0, 0.02), 0.0);
  EXPECT_TRUE(std::isnan(RegistrationRecall({}, {}, 1.0, 0.02)));
  EXPECT_DOUBLE_EQ(FractionWithin({0.5, 2.5, 12, kNaN}, 3), 0.5);
  // mAA over 1..10 deg: 1/4 at 1 and 2 deg, 2/4 from 3 to 10 deg -> (0.25 + 0.25 + 8 * 0.5) / 10.
  EXPECT_DOUBLE_EQ(RotationAccuracy10Deg({0.5, 2.5, 12, kNaN}), 0.45);
  EXPECT_DOUBLE_EQ(RotationAccuracy10Deg({0.0, 0.0}), 1.0);
  EXPECT_DOUBLE_EQ(RotationAccuracy10Deg({kNaN}), 0.0);
}

TEST(Metrics, RmseRecallIsStrictAs3DMatch) {
  // rr_rmse_20cm counts RMSE < 0.2 m: exactly 0.2 is not registered, a failure (NaN) never is.
  EXPECT_DOUBLE_EQ(FractionBelow({0.1, 0.2, 0.19999, kNaN}, 0.2), 0.5);
  EXPECT_DOUBLE_EQ(FractionWithin({0.1, 0.2, 0.19999, kNaN}, 0.2), 0.75);
  EXPECT_TRUE(std::isnan(FractionBelow({}, 0.2)));
}

}  // namespace
}  // namespace mdreg::metrics
