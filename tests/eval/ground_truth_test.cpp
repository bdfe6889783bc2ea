// The 3dmatch protocol's ground-truth correspondences (eval/src/features3d/ground_truth.cpp,
// eval/METRICS.md "3dmatch"): the toolbox's rule on synthetic planes with known overlap.
#include <gtest/gtest.h>

#include <set>
#include <tuple>

#include "features3d/ground_truth.hpp"
#include "mdreg/metrics.hpp"

namespace mdreg {
namespace {

// A fronto-parallel plane at z = 1 m: w x h points 2 mm apart, shifted by dx metres.
Frame Plane(int w, int h, double dx = 0) {
  Frame f = Frame::Allocate(w, h);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      float* p = f.Point(u, v);
      p[0] = static_cast<float>(0.002 * u + 0.001 + dx);
      p[1] = static_cast<float>(0.002 * v + 0.001);
      p[2] = 1.0f;
    }
  return f;
}

std::set<std::tuple<double, double, double>> AsSet(const std::vector<Eigen::Vector3d>& v) {
  std::set<std::tuple<double, double, double>> s;
  for (const auto& p : v) s.insert({p.x(), p.y(), p.z()});
  return s;
}

TEST(GroundTruthCorrespondences, EveryGridCellOfAnIdenticalFrameCorresponds) {
  // 100 x 50 points over 20 x 10 cm: 20 x 10 cells of 1 cm, each a correspondence at 0 mm.
  const Frame a = Plane(100, 50);
  const auto q = GroundTruthCorrespondences(a, a, Eigen::Matrix4d::Identity(), 1);
  EXPECT_EQ(q.size(), 200u);
  // A perfect estimate has no error; 1 cm along x is an error of (1 cm)^2.
  const metrics::Matrix6d info = metrics::InformationMatrix(q);
  EXPECT_NEAR(metrics::InformationErrorM2(Eigen::Matrix4d::Identity(), Eigen::Matrix4d::Identity(), info), 0, 1e-15);
  Eigen::Matrix4d off = Eigen::Matrix4d::Identity();
  off(0, 3) = 0.01;
  EXPECT_NEAR(metrics::InformationErrorM2(off, Eigen::Matrix4d::Identity(), info), 1e-4, 1e-12);
}

TEST(GroundTruthCorrespondences, OnlyTheOverlapWithinSixMillimetresIsKept) {
  // The sample sees the right half of A's 20 cm (T_gt = I): the left 10 cm have no partner within
  // 6 mm (the nearest cell centre is 1 cm away or more). A wrong T_gt (1 m off) leaves none.
  const Frame a = Plane(100, 50), b = Plane(50, 50, 0.10);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  EXPECT_EQ(GroundTruthCorrespondences(a, b, T, 1).size(), 100u);
  T(0, 3) = 1.0;
  EXPECT_TRUE(GroundTruthCorrespondences(a, b, T, 1).empty());
  EXPECT_TRUE(GroundTruthCorrespondences(a, b, Eigen::Matrix4d::Constant(std::nan("")), 1).empty());
}

TEST(GroundTruthCorrespondences, AtMost5000DrawnWithTheSeed) {
  // 640 x 200 points over 128 x 40 cm: 5120 cells, more than the toolbox's 5000.
  const Frame a = Plane(640, 200);
  const auto q1 = GroundTruthCorrespondences(a, a, Eigen::Matrix4d::Identity(), 7);
  const auto q2 = GroundTruthCorrespondences(a, a, Eigen::Matrix4d::Identity(), 7);
  const auto q3 = GroundTruthCorrespondences(a, a, Eigen::Matrix4d::Identity(), 8);
  EXPECT_EQ(q1.size(), metrics::kInfoMaxCorrespondences);
  EXPECT_EQ(q1, q2);                       // the same seed draws the same set, in the same order
  EXPECT_NE(AsSet(q1), AsSet(q3));         // another seed another set
  EXPECT_EQ(AsSet(q1).size(), q1.size());  // without repetition
}

}  // namespace
}  // namespace mdreg
