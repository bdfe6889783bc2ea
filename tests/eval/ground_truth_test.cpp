// The 3dmatch protocol's ground-truth correspondences (eval/src/features3d/ground_truth.cpp,
// eval/METRICS.md "3dmatch"): the toolbox's rule on synthetic planes with known overlap.
#include <gtest/gtest.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <random>
#include <set>
#include <tuple>

#include "features3d/ground_truth.hpp"
#include "features3d/near_grid.hpp"
#include "mdreg/metrics.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/pcd_io.hpp"
#include "test_data.hpp"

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

// The toolbox's rule as first written here, with PCL's kd-tree: each of A's grid points moved by
// T_gt, kept when its nearest sample grid point is nearer than 6 mm; then the seeded draw.
std::vector<Eigen::Vector3d> WithKdTree(const Frame& a, const Frame& sample, const Eigen::Matrix4d& T_gt,
                                        std::uint64_t seed) {
  auto grid = [](const Frame& f) {
    auto cloud = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
    for (std::size_t i = 0; i < f.Pixels(); ++i)
      if (f.IsValid(i)) cloud->push_back(pcl::PointXYZ(f.xyz[3 * i], f.xyz[3 * i + 1], f.xyz[3 * i + 2]));
    auto out = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
    pcl::VoxelGrid<pcl::PointXYZ> g;
    g.setInputCloud(cloud);
    g.setLeafSize(metrics::kInfoGridM, metrics::kInfoGridM, metrics::kInfoGridM);
    g.filter(*out);
    return out;
  };
  const auto source = grid(a), target = grid(sample);
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(target);
  std::vector<int> index(1);
  std::vector<float> sq(1);
  std::vector<Eigen::Vector3d> kept;
  for (const pcl::PointXYZ& p : *source) {
    const Eigen::Vector3d q =
        T_gt.topLeftCorner<3, 3>() * p.getVector3fMap().cast<double>() + T_gt.topRightCorner<3, 1>();
    const pcl::PointXYZ moved(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
    if (tree.nearestKSearch(moved, 1, index, sq) == 1 && std::sqrt(sq[0]) < metrics::kInfoCorrespondenceM)
      kept.push_back(q);
  }
  if (kept.size() > metrics::kInfoMaxCorrespondences) {
    std::mt19937_64 rng(seed);
    for (std::size_t i = 0; i < metrics::kInfoMaxCorrespondences; ++i) {
      std::uniform_int_distribution<std::size_t> pick(i, kept.size() - 1);
      std::swap(kept[i], kept[pick(rng)]);
    }
    kept.resize(metrics::kInfoMaxCorrespondences);
  }
  return kept;
}

TEST(GroundTruthCorrespondences, AreThoseOfPclsKdTreeOnARealFrame) {
  // The milk frame against its Kinect-noised copy, moved by offsets that put many grid points'
  // nearest partners about 6 mm away (the rule's edge), and by a small rotation: the same points,
  // in the same order, as the kd-tree's nearest neighbours give.
  const Frame a = LoadPcd(test::MilkPcd(), Intrinsics{});
  KinectNoiseOptions noise;
  noise.random_seed = 3;
  const Frame b = SynthesizeKinectB(a, noise);
  std::set<std::size_t> sizes;
  for (const Eigen::Vector3d& t :
       {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0.004, 0, 0), Eigen::Vector3d(0.0055, 0.001, 0),
        Eigen::Vector3d(0.003, 0.003, 0.003), Eigen::Vector3d(0, 0.006, 0), Eigen::Vector3d(0.05, -0.02, 0.01)}) {
    for (const double deg : {0.0, 1.5}) {
      Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
      T.topLeftCorner<3, 3>() = Eigen::AngleAxisd(deg * M_PI / 180, Eigen::Vector3d(0.2, 1, 0.1).normalized()).matrix();
      T.topRightCorner<3, 1>() = t;
      for (const Frame* sample : {&a, &b}) {
        const auto got = GroundTruthCorrespondences(a, *sample, T, 11);
        EXPECT_EQ(got, WithKdTree(a, *sample, T, 11)) << "t = " << t.transpose() << ", " << deg << " deg";
        sizes.insert(got.size());
      }
    }
  }
  // The offsets keep different numbers of A's points, some fewer than the draw's 5000.
  EXPECT_GE(sizes.size(), 4u);
  EXPECT_GT(*sizes.begin(), 0u);
  EXPECT_LT(*sizes.begin(), metrics::kInfoMaxCorrespondences);
}

TEST(GroundTruthCorrespondences, AreThoseOfPclsKdTreeOnTwoFramesOfARoom) {
  // Two frames of a grabbed room sequence (metres of extent, real geometry that differs between
  // them), compared as they are and with offsets about the 6 mm edge.
  const Frame a = LoadPcd(test::GrabberPcd(1), Intrinsics{}), b = LoadPcd(test::GrabberPcd(2), Intrinsics{});
  for (const Eigen::Vector3d& t : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0.0045, -0.002, 0.001)}) {
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T.topRightCorner<3, 1>() = t;
    const auto got = GroundTruthCorrespondences(a, b, T, 5);
    EXPECT_EQ(got, WithKdTree(a, b, T, 5)) << "t = " << t.transpose();
    EXPECT_GT(got.size(), 0u);
  }
}

TEST(GroundTruthCorrespondences, AreThoseOfPclsKdTreeWhenTheSampleSpansKilometres) {
  // A sample with a point 50 km away along each axis: more cells than the grid takes, so the
  // kd-tree answers; moved points far outside the sample keep nothing.
  const Frame a = Plane(100, 50);
  Frame b = Plane(100, 50, 0.003);
  for (int k = 0; k < 3; ++k) b.Point(99, 49)[k] = 50000.0f;
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  EXPECT_EQ(GroundTruthCorrespondences(a, b, T, 1), WithKdTree(a, b, T, 1));
  EXPECT_GT(GroundTruthCorrespondences(a, b, T, 1).size(), 0u);
  T(2, 3) = -1e6;
  EXPECT_TRUE(GroundTruthCorrespondences(a, Plane(100, 50), T, 1).empty());
}

TEST(GroundTruthCorrespondences, AMovedPointBeyondFloatRangeIsNeverNear) {
  // T_gt 1e20 m off: every moved point's squared distance overflows. The kd-tree left its output
  // distance as it was (0 before the first search), so every point was kept; now none is, on the
  // grid and on the kd-tree (a sample spanning kilometres).
  const Frame a = Plane(100, 50);
  Frame wide = Plane(100, 50);
  for (int k = 0; k < 3; ++k) wide.Point(99, 49)[k] = 50000.0f;
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T(0, 3) = 1e20;
  EXPECT_TRUE(GroundTruthCorrespondences(a, a, T, 1).empty());
  EXPECT_TRUE(GroundTruthCorrespondences(a, wide, T, 1).empty());
  T(0, 3) = 1e39;  // beyond float: the moved point is infinite
  EXPECT_TRUE(GroundTruthCorrespondences(a, wide, T, 1).empty());
}

// The brute-force answer NearGrid must give: some point with NearEnough(its L2_Simple distance).
bool BruteForceNear(const pcl::PointCloud<pcl::PointXYZ>& cloud, const pcl::PointXYZ& q) {
  for (const pcl::PointXYZ& p : cloud)
    if (NearEnough(SquaredDistanceL2(q, p.x, p.y, p.z))) return true;
  return false;
}

// NearEnough is the toolbox's rule as first written here, sqrt(d) < 6 mm, without the square root:
// for every float within 2^20 ulp of (6 mm)^2, a million seeded ones up to 1 m^2, and the specials.
TEST(NearGrid, NearEnoughIsTheSquareRootRule) {
  auto rule = [](float d) { return std::sqrt(d) < metrics::kInfoCorrespondenceM; };
  const float r2 = static_cast<float>(metrics::kInfoCorrespondenceM * metrics::kInfoCorrespondenceM);
  float d = r2;
  for (int k = 0; k < (1 << 20); ++k) d = std::nextafter(d, 0.0f);
  std::size_t near = 0;
  for (int k = 0; k < (1 << 21); ++k, d = std::nextafter(d, 1.0f)) {
    ASSERT_EQ(NearEnough(d), rule(d)) << d;
    near += rule(d);
  }
  EXPECT_GT(near, 1000000u);  // the bound lies inside the range
  EXPECT_LT(near, 1100000u);
  std::mt19937 rng(6);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (int k = 0; k < 1000000; ++k) {
    const float v = k % 2 ? u(rng) : u(rng) * 1e-4f;
    ASSERT_EQ(NearEnough(v), rule(v)) << v;
  }
  for (float v : {0.0f, -0.0f, -1e-9f, std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(),
                  std::numeric_limits<float>::denorm_min()})
    EXPECT_EQ(NearEnough(v), rule(v)) << v;
}

TEST(NearGrid, AnyNearIsBruteForceAtTheRadiusAndBeyondTheGrid) {
  // 400 seeded points in a 20 cm box (17 cells a side) and queries 6 mm from some of them, give or
  // take a few parts in 10^7, along 26 directions (axes, face and body diagonals: every pair of
  // cells and every corner of the 2 x 2 x 2 block), and queries up to two cells outside the box.
  std::mt19937 rng(17);
  std::uniform_real_distribution<float> u(0.0f, 0.2f);
  pcl::PointCloud<pcl::PointXYZ> cloud;
  for (int i = 0; i < 400; ++i) cloud.push_back(pcl::PointXYZ(1.0f + u(rng), -0.5f + u(rng), 2.0f + u(rng)));
  const std::unique_ptr<NearGrid> grid = NearGrid::Build(cloud);
  ASSERT_TRUE(grid);
  const double r = metrics::kInfoCorrespondenceM;
  std::size_t near = 0, far = 0;
  for (int i = 0; i < 400; i += 7)
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          if (dx == 0 && dy == 0 && dz == 0) continue;
          const double n = std::sqrt(double(dx * dx + dy * dy + dz * dz));
          for (int k = -4; k <= 4; ++k) {
            const double d = r * (1 + k * 1e-7) / n;
            const pcl::PointXYZ q(static_cast<float>(cloud[i].x + dx * d), static_cast<float>(cloud[i].y + dy * d),
                                  static_cast<float>(cloud[i].z + dz * d));
            const bool want = BruteForceNear(cloud, q);
            ASSERT_EQ(grid->AnyNear(q), want) << "point " << i << " direction " << dx << dy << dz << " k " << k;
            ++(want ? near : far);
          }
        }
  EXPECT_GT(near, 1000u);
  EXPECT_GT(far, 1000u);  // just outside, with no other point near
  std::uniform_real_distribution<float> around(-0.025f, 0.225f);
  for (int i = 0; i < 20000; ++i) {
    const pcl::PointXYZ q(1.0f + around(rng), -0.5f + around(rng), 2.0f + around(rng));
    ASSERT_EQ(grid->AnyNear(q), BruteForceNear(cloud, q)) << q;
  }
  const float inf = std::numeric_limits<float>::infinity(), nan = std::numeric_limits<float>::quiet_NaN();
  EXPECT_FALSE(grid->AnyNear(pcl::PointXYZ(inf, -0.5f, 2.0f)));
  EXPECT_FALSE(grid->AnyNear(pcl::PointXYZ(1.0f, nan, 2.0f)));
  EXPECT_FALSE(grid->AnyNear(pcl::PointXYZ(1e30f, -1e30f, 1e30f)));
}

TEST(NearGrid, IsNotBuiltForNonFinitePointsOrKilometres) {
  pcl::PointCloud<pcl::PointXYZ> cloud;
  EXPECT_FALSE(NearGrid::Build(cloud));  // empty
  cloud.push_back(pcl::PointXYZ(0, 0, 1));
  EXPECT_TRUE(NearGrid::Build(cloud));  // one point, one cell
  cloud.push_back(pcl::PointXYZ(20000.0f, 0, 1));
  EXPECT_TRUE(NearGrid::Build(cloud));  // 20 km: 1.66 million cells along x
  cloud.push_back(pcl::PointXYZ(30000.0f, 0, 1));
  EXPECT_FALSE(NearGrid::Build(cloud));  // 30 km: beyond 2^21 cells
  cloud.resize(1);
  cloud.push_back(pcl::PointXYZ(0, std::numeric_limits<float>::quiet_NaN(), 1));
  EXPECT_FALSE(NearGrid::Build(cloud));
}

}  // namespace
}  // namespace mdreg
