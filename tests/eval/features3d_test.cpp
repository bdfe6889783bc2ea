// The 3D pipeline: FPFH, SHOT352 and SHOT1344 recover known rotations on real Kinect frames
// (B synthesised with Kinect noise, then rotated), the MD3dR / MD3dUR input sets, the seeded
// RANSAC (reproducible, thread-count independent, in agreement with PCL's rejector), and the
// failure paths.
#include <gtest/gtest.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/features/fpfh.h>
#include <pcl/features/normal_3d.h>
#include <pcl/features/pfh_tools.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/features/shot.h>
#include <pcl/keypoints/sift_keypoint.h>
#include <pcl/registration/correspondence_rejection_sample_consensus.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <random>
#include <set>

#include "eval_config.hpp"
#include "features3d/features3d.hpp"
#include "features3d/features3d_internal.hpp"
#include "features3d/pair_features.hpp"
#include "features3d/parallel3d.hpp"
#include "measures/builtin.hpp"
#include "measures/pcl_describe.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/pcd_io.hpp"
#include "test_data.hpp"

namespace mdreg::eval {
namespace {

constexpr double kDeg = 180.0 / M_PI;
const std::vector<int> kAll3D = {kFpfh, kShot352, kShot1344};

// A number field of a measure's options section (the configuration's own fields; this test does
// not link the driver, which parses text into them).
double& SectionField(EvalConfig& config, const std::string& section, const std::string& field) {
  std::vector<::mdreg::Field> fields;
  config.impl().sections.at(section).AddFields(&fields);
  for (const ::mdreg::Field& f : fields)
    if (f.key == section + "." + field) return *std::get<double*>(f.ptr);
  throw Error("no field " + section + "." + field);
}
// FPFH's radius in the adaptive profile: its section's default factor times the scene's descriptor radius.
double FpfhRadius(double descriptor_radius_m) {
  EvalConfig defaults;
  return SectionField(defaults, "features3d.fpfh", "radius_factor") * descriptor_radius_m;
}

// One real frame as model A, B synthesised from it (exact ground truth), the model side
// prepared once as the evaluator does.
struct Scene {
  Frame a, b;
  Features3DOptions options;
  Ransac3DOptions ransac;
  Derived3D derived;
  std::shared_ptr<const Prepared3D> model;
};

Scene MakeScene(const std::string& path, const Intrinsics& k) {
  Scene s;
  s.a = LoadPcd(path, k);
  KinectNoiseOptions noise;
  noise.random_seed = 1;
  s.b = SynthesizeKinectB(s.a, noise);
  s.derived = DeriveParameters3D(s.a, s.options, s.ransac);
  s.model = Prepare3D(s.a, s.options, s.derived, kAll3D);
  return s;
}
const Scene& Milk() {
  static const Scene s = MakeScene(test::MilkPcd(), Intrinsics{});
  return s;
}
const Scene& Grabber() {
  static const Scene s = MakeScene(test::GrabberPcd(1), Intrinsics{525, 525, 320, 240});
  return s;
}

struct Sample {
  std::shared_ptr<const Prepared3D> prepared;
  double rotation_deg = 0;
};
Sample MakeSample(const Scene& scene, double rotation_deg) {
  return {Prepare3D(RotateFrame(scene.b, rotation_deg), scene.options, scene.derived, kAll3D), rotation_deg};
}

Estimate Run(const Scene& scene, const Sample& sample, int id) {
  const auto c = MatchFeatures3D(*scene.model, *sample.prepared, id, Match3DOptions{});
  return EstimateRigid3D(*scene.model, *sample.prepared, c, scene.ransac, scene.derived);
}

// Tolerance, from the sweeps in the features3d report (13 rotations 0..60 on milk and
// grabber-1, noise seed 1, default adaptive profile): the worst single-descriptor error was
// 0.40 deg and the mean about 0.1 deg. Keypoints are voxel centroids (leaf 1.5-1.8 cm here), so
// ~60 inliers at ~0.2 m spread give an angular noise of about 0.1 deg. 0.6 deg fails on any
// wrong model (those are off by degrees) while holding every measured sample.
constexpr double kToleranceDeg = 0.6;

void ExpectRecovers(const Scene& scene, double rotation_deg) {
  const Sample sample = MakeSample(scene, rotation_deg);
  for (int id : kAll3D) {
    const Estimate e = Run(scene, sample, id);
    ASSERT_TRUE(e.ok) << "measure " << id << ": " << e.reason;
    const double err = WrapDeg(e.rotation_deg - rotation_deg);
    EXPECT_LT(std::abs(err), kToleranceDeg) << "measure " << id << " at " << rotation_deg;
    EXPECT_GT(e.inlier_rate, 0.3) << "measure " << id;
    EXPECT_GE(e.inliers, 10u) << "measure " << id;
    // The whole motion is a rotation about the optical axis: no spurious translation.
    const double shift_m = e.T_sample_from_a.block<3, 1>(0, 3).norm();
    EXPECT_LT(shift_m, 0.02) << "measure " << id;
    EXPECT_GT(e.residual_rms, 0.0);
    EXPECT_LT(e.residual_rms, scene.derived.ransac_threshold_m);
    EXPECT_GT(e.inlier_spread, 0.05);
    std::printf("rot %4.1f measure %d: err %+.3f deg, inliers %zu/%zu, rms %.2f mm\n", rotation_deg, id, err, e.inliers,
                e.correspondences, e.residual_rms * 1000);
  }
}

TEST(Features3D, EachDescriptorRecoversARotationOnMilk) { ExpectRecovers(Milk(), 25.0); }
TEST(Features3D, EachDescriptorRecoversARotationOnGrabber) { ExpectRecovers(Grabber(), 50.0); }

// PCL's own sorted kd-tree, the reference the faster one is held to.
SearchTree3D::Ptr PclSortedTree(const PointCloud3D::ConstPtr& cloud) {
  SearchTree3D::Ptr tree(new SearchTree3D(/*sorted=*/true));
  tree->setInputCloud(cloud);
  return tree;
}

// SortedTree's radius searches give pcl::search::KdTree(sorted)'s neighbours and squared
// distances, in the same order and to the bit, at every radius the 3D chain uses (normals,
// descriptors, FPFH, the SIFT scale space's largest), with and without max_nn; k-nearest searches
// are untouched. On both model clouds and a noisy rotated sample, every point as a query.
TEST(Features3D, SortedTreeGivesPclsSortedNeighbours) {
  const Scene& milk = Milk();
  const Sample sample = MakeSample(milk, 35.0);
  const Features3DOptions o;
  std::size_t ties = 0, queries = 0;
  for (const auto& [cloud, derived] :
       {std::make_pair(milk.model->cloud, milk.derived), std::make_pair(Grabber().model->cloud, Grabber().derived),
        std::make_pair(sample.prepared->cloud, milk.derived)}) {
    const SearchTree3D::Ptr want_tree = PclSortedTree(cloud);
    const SearchTree3D::Ptr tree = SortedTree(cloud);
    EXPECT_TRUE(tree->getSortedResults());
    const double sift_radius =
        3 * derived.sift_min_scale_m * std::pow(2.0, (o.sift_scales_per_octave + 1.0) / o.sift_scales_per_octave);
    for (double radius : {derived.normal_radius_m, derived.descriptor_radius_m, FpfhRadius(derived.descriptor_radius_m),
                          sift_radius, 2 * sift_radius}) {
      for (unsigned max_nn : {0u, 30u}) {
        pcl::Indices want_nn, nn;
        std::vector<float> want_d2, d2;
        for (std::size_t i = 0; i < cloud->size(); ++i) {
          const int want_n = want_tree->radiusSearch((*cloud)[i], radius, want_nn, want_d2, max_nn);
          ASSERT_EQ(tree->radiusSearch((*cloud)[i], radius, nn, d2, max_nn), want_n);
          ASSERT_EQ(nn, want_nn) << "point " << i << ", radius " << radius << ", max_nn " << max_nn;
          ASSERT_EQ(d2.size(), want_d2.size());
          ASSERT_EQ(std::memcmp(d2.data(), want_d2.data(), d2.size() * sizeof(float)), 0) << "point " << i;
          for (std::size_t k = 1; k < d2.size(); ++k) ties += d2[k] == d2[k - 1];
          ++queries;
        }
      }
    }
    // k nearest, on the grid of the last radius searched (FLANN where ties or the radius forbid):
    // 1 as ICP-style lookups, 25 as the SIFT extrema, 200 mostly beyond the radius. Queries at the
    // cloud's points and between them.
    pcl::Indices want_nn, nn;
    std::vector<float> want_d2, d2;
    for (int k : {1, 25, 200})
      for (std::size_t i = 0; i < cloud->size(); i += 3) {
        Point3D q = (*cloud)[i];
        if (i % 2) {
          q.x += 0.3f * static_cast<float>(derived.normal_radius_m);
          q.z -= 0.2f * static_cast<float>(derived.normal_radius_m);
        }
        ASSERT_EQ(tree->nearestKSearch(q, k, nn, d2), want_tree->nearestKSearch(q, k, want_nn, want_d2));
        ASSERT_EQ(nn, want_nn) << "point " << i << ", k " << k;
        ASSERT_EQ(d2, want_d2) << "point " << i << ", k " << k;
      }
  }
  // Equal distances occur (a voxel grid's centroids), so the ties' index order was exercised.
  EXPECT_GT(ties, 0u) << queries << " queries";
  std::printf("%zu radius queries, %zu equal-distance neighbour pairs\n", queries, ties);
  // A PCL feature that switches sorting on (SHOT's local frames call setSortedResults(true)) gets
  // the same sorted answers; sorting off gives FLANN's unsorted set.
  const PointCloud3D::ConstPtr cloud = milk.model->cloud;
  const SearchTree3D::Ptr tree = SortedTree(cloud);
  tree->setSortedResults(false);
  pcl::Indices nn, want_nn;
  std::vector<float> d2, want_d2;
  tree->radiusSearch((*cloud)[0], milk.derived.descriptor_radius_m, nn, d2);
  PclSortedTree(cloud)->radiusSearch((*cloud)[0], milk.derived.descriptor_radius_m, want_nn, want_d2);
  std::sort(nn.begin(), nn.end());
  std::sort(want_nn.begin(), want_nn.end());
  EXPECT_EQ(nn, want_nn);
}

// SIFT 3D's last scale is computed only where the last inner scale's extrema need it: the
// keypoints are still PCL's at other numbers of scales an octave (with 1, the last inner scale is
// the first), and at a contrast of 0, where every point that is an extremum at the last inner scale
// needs it.
TEST(Features3D, SiftKeypointsArePclsAtAnyNumberOfScales) {
  const Scene& milk = Milk();
  const PointCloud3D::Ptr& cloud = milk.model->cloud;
  const float min_scale = static_cast<float>(milk.derived.sift_min_scale_m);
  for (const auto& [scales, contrast] : {std::make_pair(1, 1.5f), std::make_pair(2, 1.5f), std::make_pair(3, 0.0f),
                                         std::make_pair(8, 0.0f), std::make_pair(8, 3.0f)}) {
    pcl::SIFTKeypoint<Point3D, pcl::PointWithScale> sift;  // with its own kd-tree (initCompute)
    sift.setInputCloud(cloud);
    sift.setScales(min_scale, 4, scales);
    sift.setMinimumContrast(contrast);
    pcl::PointCloud<pcl::PointWithScale> want;
    sift.compute(want);
    ASSERT_GT(want.size(), 10u) << scales << " scales, contrast " << contrast;
    const auto got = ParallelSiftKeypoints(cloud, min_scale, 4, scales, contrast);
    ASSERT_EQ(got.size(), want.size()) << scales << " scales, contrast " << contrast;
    for (std::size_t i = 0; i < got.size(); ++i) {
      ASSERT_EQ(got[i].x, want[i].x) << scales << " scales, keypoint " << i;
      ASSERT_EQ(got[i].y, want[i].y) << scales << " scales, keypoint " << i;
      ASSERT_EQ(got[i].z, want[i].z) << scales << " scales, keypoint " << i;
    }
  }
}

// The parallel normals and SIFT keypoints are PCL's, bit for bit, at 1 and 2 threads: on both
// scenes' model clouds and on a noisy rotated sample.
TEST(Features3D, ParallelStagesAreExactlyPcls) {
  const Scene& milk = Milk();
  const Scene& grabber = Grabber();
  const Sample sample = MakeSample(milk, 35.0);
  const Features3DOptions o;
  for (const auto& [cloud, derived] :
       {std::make_pair(milk.model->cloud, milk.derived), std::make_pair(grabber.model->cloud, grabber.derived),
        std::make_pair(sample.prepared->cloud, milk.derived)}) {
    ASSERT_GT(cloud->size(), 1000u);
    pcl::NormalEstimation<Point3D, pcl::Normal> ne;
    ne.setInputCloud(cloud);
    ne.setSearchMethod(PclSortedTree(cloud));
    ne.setRadiusSearch(derived.normal_radius_m);
    ne.setViewPoint(0, 0, 0);
    Normals3D want_normals;
    ne.compute(want_normals);
    pcl::SIFTKeypoint<Point3D, pcl::PointWithScale> sift;
    sift.setInputCloud(cloud);
    sift.setSearchMethod(PclSortedTree(cloud));
    sift.setScales(static_cast<float>(derived.sift_min_scale_m), o.sift_octaves, o.sift_scales_per_octave);
    sift.setMinimumContrast(static_cast<float>(o.sift_min_contrast));
    pcl::PointCloud<pcl::PointWithScale> want_keypoints;
    sift.compute(want_keypoints);
    ASSERT_GT(want_keypoints.size(), 20u);
    for (int threads : {1, 2}) {
      tbb::global_control limit(tbb::global_control::max_allowed_parallelism, threads);
      const Normals3D normals =
          ParallelNormals(cloud, SortedTree(cloud), derived.normal_radius_m, Eigen::Vector3f::Zero());
      ASSERT_EQ(normals.size(), want_normals.size());
      for (std::size_t i = 0; i < normals.size(); ++i)  // bits, so that NaN equals NaN
        ASSERT_EQ(std::memcmp(normals[i].data_n, want_normals[i].data_n, 3 * sizeof(float)), 0) << "point " << i;
      const auto keypoints = ParallelSiftKeypoints(cloud, static_cast<float>(derived.sift_min_scale_m), o.sift_octaves,
                                                   o.sift_scales_per_octave, static_cast<float>(o.sift_min_contrast));
      ASSERT_EQ(keypoints.size(), want_keypoints.size()) << threads << " thread(s)";
      for (std::size_t i = 0; i < keypoints.size(); ++i) {
        EXPECT_EQ(keypoints[i].x, want_keypoints[i].x) << "keypoint " << i;
        EXPECT_EQ(keypoints[i].y, want_keypoints[i].y) << "keypoint " << i;
        EXPECT_EQ(keypoints[i].z, want_keypoints[i].z) << "keypoint " << i;
      }
    }
  }
}

// FPFH's pair features are pcl::computePairFeatures' bit for bit, its return value included, and
// a pair said to be ordered with no zero offset coordinate gives the same features both ways: on
// every pair within FPFH's radius in milk's model cloud (real normals), on pairs whose two angles
// tie or nearly tie, whose normals are parallel to the offset or NaN, and whose points coincide or
// share a coordinate.
TEST(Features3D, PairFeaturesArePclsBitForBit) {
  const Scene& milk = Milk();
  const PointCloud3D& cloud = *milk.model->cloud;
  const Normals3D& normals = *milk.model->normals;
  std::size_t checked = 0, ordered = 0, near_ties = 0;
  auto check = [&](const Eigen::Vector4f& p1, const Eigen::Vector4f& n1, const Eigen::Vector4f& p2,
                   const Eigen::Vector4f& n2) {
    float want[4];
    const bool full = pcl::computePairFeatures(p1, n1, p2, n2, want[0], want[1], want[2], want[3]);
    const PairFeatures got = ComputePairFeatures(p1, n1, p2, n2);
    const float have[4] = {got.f1, got.f2, got.f3, got.f4};
    ASSERT_EQ(got.full, full) << checked;
    ASSERT_EQ(std::memcmp(have, want, sizeof want), 0)
        << "pair " << checked << ": " << have[0] << " " << have[1] << " " << have[2] << " " << have[3] << " against "
        << want[0] << " " << want[1] << " " << want[2] << " " << want[3];
    ++checked;
    if (got.ordered && p1[0] != p2[0] && p1[1] != p2[1] && p1[2] != p2[2]) {
      ++ordered;
      float back[4];
      pcl::computePairFeatures(p2, n2, p1, n1, back[0], back[1], back[2], back[3]);
      ASSERT_EQ(std::memcmp(back, want, 3 * sizeof(float)), 0) << "pair " << checked << " reversed";
    }
  };
  pcl::KdTreeFLANN<Point3D> tree;
  tree.setInputCloud(milk.model->cloud);
  const double radius = FpfhRadius(CloudView(*milk.model, milk.derived).descriptor_radius_m);
  pcl::Indices nn;
  std::vector<float> d2;
  for (std::size_t i = 0; i < cloud.size(); i += 7) {
    tree.radiusSearch(cloud[i], radius, nn, d2);
    for (const pcl::index_t j : nn) {
      check(cloud[i].getVector4fMap(), normals[i].getNormalVector4fMap(), cloud[j].getVector4fMap(),
            normals[j].getNormalVector4fMap());
      if (::testing::Test::HasFatalFailure()) return;
    }
  }
  ASSERT_GT(checked, 100000u);
  // Crafted pairs: the second normal is the first reflected in the plane normal to the offset
  // (equal angles), then turned by a few ulp, or made parallel to the offset, NaN or zero.
  std::mt19937 rng(20261224);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  for (int k = 0; k < 20000; ++k) {
    const Eigen::Vector4f p1(u(rng), u(rng), 1.5f + u(rng), 1.0f);
    Eigen::Vector4f p2 = p1 + Eigen::Vector4f(0.01f * u(rng), 0.01f * u(rng), 0.01f * u(rng), 0.0f);
    if (k % 5 == 0) p2[k % 3] = p1[k % 3];  // a shared coordinate
    if (k % 97 == 0) p2 = p1;               // the same point
    Eigen::Vector3f d = (p2 - p1).head<3>();
    Eigen::Vector3f a(u(rng), u(rng), u(rng));
    a.normalize();
    const Eigen::Vector3f dn = d.norm() > 0 ? Eigen::Vector3f(d.normalized()) : Eigen::Vector3f::UnitZ();
    Eigen::Vector3f b = a - 2.0f * a.dot(dn) * dn;  // the same angle with the offset, up to rounding
    for (int ulp = k % 4; ulp > 0; --ulp) b[0] = std::nextafter(b[0], 2.0f);
    if (k % 11 == 0) b = dn;  // along the offset: d x u = 0 once swapped
    if (k % 13 == 0) a = dn;
    Eigen::Vector4f n1(a.x(), a.y(), a.z(), 0.0f), n2(b.x(), b.y(), b.z(), 0.0f);
    if (k % 101 == 0) n2[1] = std::numeric_limits<float>::quiet_NaN();
    if (k % 103 == 0) n1 = Eigen::Vector4f::Zero();
    const float c1 = std::acos(std::fabs(n1.head<3>().dot(d) / d.norm()));
    const float c2 = std::acos(std::fabs(n2.head<3>().dot(d) / d.norm()));
    near_ties += std::fabs(c1 - c2) < 1e-5f;
    check(p1, n1, p2, n2);
    if (::testing::Test::HasFatalFailure()) return;
    check(p2, n2, p1, n1);
    if (::testing::Test::HasFatalFailure()) return;
  }
  EXPECT_GT(ordered, checked / 2);
  EXPECT_GT(near_ties, 5000u);  // the acos path is taken, not only the cosines' order
}

// The FPFH measure runs PCL's FPFH passes in parallel: its descriptors are PCL's FPFHEstimation's,
// bit for bit, on both model clouds and a noisy rotated sample (prepared at 1 and at 2 threads).
TEST(Features3D, FpfhIsPclsBitForBit) {
  const Scene& milk = Milk();
  const Scene& grabber = Grabber();
  const Frame rotated = RotateFrame(milk.b, 35.0);
  std::shared_ptr<const Prepared3D> one_thread;
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
    one_thread = Prepare3D(rotated, milk.options, milk.derived, kAll3D);
  }
  const std::shared_ptr<const Prepared3D> two_threads = Prepare3D(rotated, milk.options, milk.derived, kAll3D);
  for (const auto& [prepared, derived] :
       {std::make_pair(milk.model, milk.derived), std::make_pair(grabber.model, grabber.derived),
        std::make_pair(one_thread, milk.derived), std::make_pair(two_threads, milk.derived)}) {
    const ::mdreg::Cloud3D view = CloudView(*prepared, derived);
    ASSERT_GT(view.keypoints, 50u);
    pcl::FPFHEstimation<Point3D, pcl::Normal, pcl::FPFHSignature33> pcl_fpfh;
    const Descriptors3DOut want = DescribeWithPcl<decltype(pcl_fpfh), pcl::FPFHSignature33, 33>(
        pcl_fpfh, view, FpfhRadius(view.descriptor_radius_m));
    std::vector<int> want_rows;
    std::vector<float> want_data;
    for (std::size_t k = 0; k < view.keypoints; ++k) {
      const float* h = want.data.data() + 33 * k;
      if (!std::all_of(h, h + 33, [](float v) { return std::isfinite(v); })) continue;
      want_rows.push_back(static_cast<int>(k));
      want_data.insert(want_data.end(), h, h + 33);
    }
    const Descriptors3D* got = prepared->Find(kFpfh);
    ASSERT_NE(got, nullptr);
    EXPECT_EQ(got->rows, want_rows);
    ASSERT_EQ(got->data.size(), want_data.size());
    EXPECT_EQ(std::memcmp(got->data.data(), want_data.data(), want_data.size() * sizeof(float)), 0);
  }
  EXPECT_EQ(FpfhPclSpfhRuns(), 0u);  // each pair's features computed once, not PCL's per-point way
}

// FPFH's radius is its own option, features3d.fpfh.radius_factor, times the scene's descriptor
// radius (the shared preparation's); the report profile uses the descriptor radius itself.
TEST(Features3D, FpfhRadiusComesFromItsOwnSection) {
  const Scene& milk = Milk();
  const Frame rotated = RotateFrame(milk.b, 20.0);
  const MeasureInfo* fpfh = FindMeasure(kFpfh);
  ASSERT_NE(fpfh, nullptr);
  auto rows_of = [](const std::shared_ptr<const Prepared3D>& prepared) { return prepared->Find(kFpfh)->data; };
  auto with = [&](const EvalConfig& config) {
    return rows_of(Prepare3D(rotated, milk.options, milk.derived, {Slot3D(*fpfh, config)}));
  };
  // PCL's FPFH at a radius, on the same prepared cloud, finite rows only (as mdreg keeps them).
  const std::shared_ptr<const Prepared3D> prepared = Prepare3D(rotated, milk.options, milk.derived, kAll3D);
  const ::mdreg::Cloud3D view = CloudView(*prepared, milk.derived);
  auto pcl_at = [&](double radius_m) {
    pcl::FPFHEstimation<Point3D, pcl::Normal, pcl::FPFHSignature33> pcl_fpfh;
    const Descriptors3DOut out =
        DescribeWithPcl<decltype(pcl_fpfh), pcl::FPFHSignature33, 33>(pcl_fpfh, view, radius_m);
    std::vector<float> rows;
    for (std::size_t k = 0; k < view.keypoints; ++k) {
      const float* h = out.data.data() + 33 * k;
      if (std::all_of(h, h + 33, [](float v) { return std::isfinite(v); })) rows.insert(rows.end(), h, h + 33);
    }
    return rows;
  };
  const double r = view.descriptor_radius_m;
  EXPECT_EQ(rows_of(prepared), pcl_at(0.5 * r));  // the default factor
  EvalConfig narrow_config;
  SectionField(narrow_config, "features3d.fpfh", "radius_factor") = 0.3;
  const std::vector<float> narrow = with(narrow_config);
  EXPECT_EQ(narrow, pcl_at(0.3 * r));
  EXPECT_NE(narrow, pcl_at(0.5 * r));
  EvalConfig report;
  report.impl().features3d.profile = Profile3D::kReport;
  EXPECT_EQ(with(report), pcl_at(r));

  SectionField(narrow_config, "features3d.fpfh", "radius_factor") = 1.5;
  try {
    narrow_config.impl().sections.at("features3d.fpfh").Check();
    ADD_FAILURE() << "a radius factor of 1.5 was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("features3d.fpfh.radius_factor"), std::string::npos) << e.what();
  }
}

// SHOT352 and SHOT1344 share their local reference frames inside Prepare3D (shot_frames.hpp): the
// descriptors are those PCL gives when each estimator computes its own frames.
TEST(Features3D, ShotWithSharedFramesIsPclsBitForBit) {
  const Scene& milk = Milk();
  const Frame rotated = RotateFrame(milk.b, 20.0);
  const std::shared_ptr<const Prepared3D> prepared = Prepare3D(rotated, milk.options, milk.derived, kAll3D);
  const ::mdreg::Cloud3D view = CloudView(*prepared, milk.derived);
  ASSERT_GT(view.keypoints, 50u);
  auto expect_pcl = [&](int id, const Descriptors3DOut& want, int dims) {
    std::vector<int> want_rows;
    std::vector<float> want_data;
    for (std::size_t k = 0; k < view.keypoints; ++k) {
      const float* h = want.data.data() + dims * k;
      if (!std::all_of(h, h + dims, [](float v) { return std::isfinite(v); })) continue;
      want_rows.push_back(static_cast<int>(k));
      want_data.insert(want_data.end(), h, h + dims);
    }
    const Descriptors3D* got = prepared->Find(id);
    ASSERT_NE(got, nullptr);
    EXPECT_EQ(got->rows, want_rows) << id;
    ASSERT_EQ(got->data.size(), want_data.size()) << id;
    EXPECT_EQ(std::memcmp(got->data.data(), want_data.data(), want_data.size() * sizeof(float)), 0) << id;
  };
  pcl::SHOTEstimation<Point3D, pcl::Normal, pcl::SHOT352> shot352;
  expect_pcl(kShot352, DescribeWithPcl<decltype(shot352), pcl::SHOT352, 352>(shot352, view, view.descriptor_radius_m),
             352);
  pcl::SHOTColorEstimation<Point3D, pcl::Normal, pcl::SHOT1344> shot1344;
  expect_pcl(kShot1344,
             DescribeWithPcl<decltype(shot1344), pcl::SHOT1344, 1344>(shot1344, view, view.descriptor_radius_m), 1344);
}

TEST(Features3D, CombinedSetsRecoverTheRotation) {
  const Scene& scene = Milk();
  const Sample sample = MakeSample(scene, 40.0);
  std::vector<std::vector<Correspondence>> sets;
  for (int id : kAll3D) sets.push_back(MatchFeatures3D(*scene.model, *sample.prepared, id, Match3DOptions{}));
  const auto md3dr = Interleave3D(sets);
  EXPECT_GT(md3dr.size(), sets[0].size());
  const Estimate r = EstimateRigid3D(*scene.model, *sample.prepared, md3dr, scene.ransac, scene.derived);
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_LT(std::abs(WrapDeg(r.rotation_deg - 40.0)), kToleranceDeg);
  const auto md3dur = Intersect3D(sets[0], sets[1]);
  ASSERT_GE(md3dur.size(), 3u);
  const Estimate u = EstimateRigid3D(*scene.model, *sample.prepared, md3dur, scene.ransac, scene.derived);
  ASSERT_TRUE(u.ok) << u.reason;
  // Descriptors that agree are mostly right (the report: few, high inlier rate).
  EXPECT_GT(u.inlier_rate, 0.6);
  EXPECT_LT(std::abs(WrapDeg(u.rotation_deg - 40.0)), 1.0);
}

TEST(Features3D, RefinementWithIcpIsAccurate) {
  const Scene& scene = Milk();
  const Sample sample = MakeSample(scene, 30.0);
  Ransac3DOptions ransac = scene.ransac;
  ransac.refine_icp = true;
  const auto c = MatchFeatures3D(*scene.model, *sample.prepared, kShot352, Match3DOptions{});
  const Estimate e = EstimateRigid3D(*scene.model, *sample.prepared, c, ransac, scene.derived);
  ASSERT_TRUE(e.ok) << e.reason;
  ASSERT_TRUE(e.details.contains("icp"));
  EXPECT_TRUE(e.details["icp"]["accepted"].get<bool>()) << e.details["icp"].dump();
  // Dense ICP (pixel step 4, ~17k points, zero-mean noise): measured mean 0.006, max 0.013 deg
  // over rotations 0..60 on milk and grabber-1.
  EXPECT_LT(std::abs(WrapDeg(e.rotation_deg - 30.0)), 0.025);
}

TEST(Features3D, MatchesAreSortedReciprocalAndCapped) {
  const Scene& scene = Milk();
  const Sample sample = MakeSample(scene, 10.0);
  Match3DOptions options;
  options.best_k = 50;
  for (int id : kAll3D) {
    const auto c = MatchFeatures3D(*scene.model, *sample.prepared, id, options);
    ASSERT_FALSE(c.empty());
    EXPECT_LE(c.size(), 50u);
    std::set<int> as, bs;
    for (std::size_t i = 0; i < c.size(); ++i) {
      if (i > 0) {
        EXPECT_LE(c[i - 1].distance, c[i].distance);
      }
      EXPECT_TRUE(as.insert(c[i].a).second) << "a used twice";
      EXPECT_TRUE(bs.insert(c[i].b).second) << "b used twice";
    }
    // Capping keeps the head of the uncapped list.
    Match3DOptions all = options;
    all.best_k = 0;
    const auto full = MatchFeatures3D(*scene.model, *sample.prepared, id, all);
    ASSERT_GE(full.size(), c.size());
    for (std::size_t i = 0; i < c.size(); ++i) {
      EXPECT_EQ(full[i].a, c[i].a);
      EXPECT_EQ(full[i].b, c[i].b);
    }
  }
  EXPECT_THROW(MatchFeatures3D(*scene.model, *sample.prepared, kSift, options), Error);
}

Correspondence C(int a, int b, float d) { return Correspondence{a, b, d}; }

TEST(Features3D, InterleaveTakesRanksInTurnAndSkipsRepeats) {
  const std::vector<std::vector<Correspondence>> sets = {
      {C(0, 0, 0.1f), C(1, 1, 0.2f), C(4, 4, 0.3f)},
      {C(2, 2, 5.0f), C(0, 0, 6.0f)},
      {C(3, 3, 0.01f)},
  };
  const auto out = Interleave3D(sets);
  const std::vector<std::pair<int, int>> expected = {{0, 0}, {2, 2}, {3, 3}, {1, 1}, {4, 4}};
  ASSERT_EQ(out.size(), expected.size());
  for (std::size_t i = 0; i < out.size(); ++i) {
    EXPECT_EQ(out[i].a, expected[i].first) << i;
    EXPECT_EQ(out[i].b, expected[i].second) << i;
  }
  EXPECT_FLOAT_EQ(out[0].distance, 0.1f);  // the first occurrence's distance
  EXPECT_TRUE(Interleave3D({}).empty());
  EXPECT_TRUE(Interleave3D({{}, {}}).empty());
}

TEST(Features3D, IntersectKeepsPairsBothAgreeOnInFirstOrder) {
  const std::vector<Correspondence> x = {C(5, 1, 0.1f), C(2, 2, 0.2f), C(3, 9, 0.3f), C(7, 7, 0.4f), C(5, 1, 0.5f)};
  const std::vector<Correspondence> y = {C(7, 7, 10.f), C(3, 8, 11.f), C(5, 1, 12.f), C(2, 3, 13.f)};
  const auto out = Intersect3D(x, y);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[0].a, 5);
  EXPECT_EQ(out[0].b, 1);
  EXPECT_FLOAT_EQ(out[0].distance, 0.1f);
  EXPECT_EQ(out[1].a, 7);
  EXPECT_EQ(out[1].b, 7);
  EXPECT_TRUE(Intersect3D(x, {}).empty());
  EXPECT_TRUE(Intersect3D({}, y).empty());
}

// Synthetic pairs: n points in a 1 m box, a known rigid motion, 2 mm noise on the inliers and
// uniform outliers.
struct Pairs {
  std::vector<Eigen::Vector3f> a, b;
  std::vector<bool> inlier;
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
};
Pairs MakePairs(std::size_t n, double inlier_fraction, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> box(-0.5f, 0.5f);
  std::normal_distribution<float> noise(0.0f, 0.002f);
  Pairs p;
  p.T.block<3, 3>(0, 0) =
      Eigen::AngleAxisd(20.0 / kDeg, Eigen::Vector3d(0.1, -0.2, 1.0).normalized()).toRotationMatrix();
  p.T.block<3, 1>(0, 3) = Eigen::Vector3d(0.05, -0.02, 0.1);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f x(box(rng), box(rng), 1.5f + box(rng));
    p.a.push_back(x);
    const bool in = i < inlier_fraction * n;
    p.inlier.push_back(in);
    if (in) {
      const Eigen::Vector3d y = p.T.block<3, 3>(0, 0) * x.cast<double>() + p.T.block<3, 1>(0, 3);
      p.b.push_back(y.cast<float>() + Eigen::Vector3f(noise(rng), noise(rng), noise(rng)));
    } else {
      p.b.push_back(Eigen::Vector3f(box(rng), box(rng), 1.5f + box(rng)));
    }
  }
  return p;
}

double RotationDiffDeg(const Eigen::Matrix4d& x, const Eigen::Matrix4d& y) {
  const Eigen::Matrix3d d = x.block<3, 3>(0, 0).transpose() * y.block<3, 3>(0, 0);
  return Eigen::AngleAxisd(d).angle() * kDeg;
}

std::vector<int> Inliers(const Estimate& e) { return e.details.at("inlier_indices").get<std::vector<int>>(); }

TEST(Ransac3D, RecoversASyntheticMotionAndIsSeeded) {
  const Pairs p = MakePairs(300, 0.3, 5);
  Ransac3DOptions o;
  const Estimate e1 = EstimateRigidFromPairs(p.a, p.b, 0.01, o);
  ASSERT_TRUE(e1.ok) << e1.reason;
  EXPECT_LT(RotationDiffDeg(e1.T_sample_from_a, p.T), 0.1);
  const double t_err_m = (e1.T_sample_from_a.block<3, 1>(0, 3) - p.T.block<3, 1>(0, 3)).norm();
  EXPECT_LT(t_err_m, 0.003);
  EXPECT_EQ(e1.inliers, 90u);                  // 2 mm noise (3.5 mm norm) vs 10 mm: all inliers, no outlier
  EXPECT_LT(e1.iterations, o.max_iterations);  // adaptive stop
  const Estimate e2 = EstimateRigidFromPairs(p.a, p.b, 0.01, o);
  EXPECT_EQ(e1.T_sample_from_a, e2.T_sample_from_a);  // same seed, same bits
  EXPECT_EQ(e1.iterations, e2.iterations);
  o.random_seed = 99;
  const Estimate e3 = EstimateRigidFromPairs(p.a, p.b, 0.01, o);
  ASSERT_TRUE(e3.ok);
  EXPECT_LT(RotationDiffDeg(e1.T_sample_from_a, e3.T_sample_from_a), 0.05);
}

TEST(Ransac3D, AgreesWithPclSampleConsensusRejector) {
  auto compare = [](const std::vector<Eigen::Vector3f>& a, const std::vector<Eigen::Vector3f>& b, double threshold,
                    double max_rotation_diff_deg, double min_jaccard, const Eigen::Matrix4d& truth) {
    Ransac3DOptions o;
    const Estimate ours = EstimateRigidFromPairs(a, b, threshold, o);
    ASSERT_TRUE(ours.ok) << ours.reason;
    pcl::PointCloud<pcl::PointXYZ>::Ptr ca(new pcl::PointCloud<pcl::PointXYZ>), cb(new pcl::PointCloud<pcl::PointXYZ>);
    pcl::Correspondences in;
    for (std::size_t i = 0; i < a.size(); ++i) {
      ca->push_back(pcl::PointXYZ(a[i].x(), a[i].y(), a[i].z()));
      cb->push_back(pcl::PointXYZ(b[i].x(), b[i].y(), b[i].z()));
      in.emplace_back(static_cast<int>(i), static_cast<int>(i), 0.0f);
    }
    std::srand(1);  // PCL's sample consensus draws from rand()
    pcl::registration::CorrespondenceRejectorSampleConsensus<pcl::PointXYZ> rejector;
    rejector.setInputSource(ca);
    rejector.setInputTarget(cb);
    rejector.setInlierThreshold(threshold);
    rejector.setMaximumIterations(10000);
    rejector.setRefineModel(false);
    pcl::Correspondences kept;
    rejector.getRemainingCorrespondences(in, kept);
    const Eigen::Matrix4d theirs_raw = rejector.getBestTransformation().cast<double>();
    // PCL returns the best minimal sample's model (no refit); refit it by least squares on its
    // own inliers, as ours does, to compare like with like.
    Eigen::Matrix3Xd src(3, kept.size()), dst(3, kept.size());
    for (std::size_t k = 0; k < kept.size(); ++k) {
      src.col(k) = a[kept[k].index_query].cast<double>();
      dst.col(k) = b[kept[k].index_query].cast<double>();
    }
    const Eigen::Matrix4d theirs = Eigen::umeyama(src, dst, false);
    std::set<int> s_ours, s_theirs, s_union;
    for (int i : Inliers(ours)) s_ours.insert(i);
    for (const auto& k : kept) s_theirs.insert(k.index_query);
    std::size_t common = 0;
    for (int i : s_ours) common += s_theirs.count(i);
    s_union = s_ours;
    s_union.insert(s_theirs.begin(), s_theirs.end());
    const double jaccard = static_cast<double>(common) / s_union.size();
    const double rot = RotationDiffDeg(ours.T_sample_from_a, theirs);
    std::printf(
        "vs PCL: ours %zu inliers, PCL %zu, Jaccard %.3f, rotation diff %.4f deg "
        "(%.4f to PCL's unrefined model)\n",
        s_ours.size(), s_theirs.size(), jaccard, rot, RotationDiffDeg(ours.T_sample_from_a, theirs_raw));
    EXPECT_GE(jaccard, min_jaccard);
    EXPECT_LT(rot, max_rotation_diff_deg);
    // Ours refits on the inliers, so it keeps at least about as many.
    EXPECT_GE(s_ours.size() + 3, s_theirs.size());
    // And it is at least about as close to the truth as PCL's refitted answer.
    const double err_ours = RotationDiffDeg(ours.T_sample_from_a, truth);
    const double err_theirs = RotationDiffDeg(theirs, truth);
    std::printf("        error to the truth: ours %.4f deg, PCL refitted %.4f deg\n", err_ours, err_theirs);
    EXPECT_LE(err_ours, err_theirs + 0.1);
  };
  {
    SCOPED_TRACE("synthetic");
    const Pairs p = MakePairs(300, 0.4, 11);
    compare(p.a, p.b, 0.01, 0.05, 0.9, p.T);
  }
  {
    SCOPED_TRACE("real SHOT352 correspondences, milk at 20 deg");
    const Scene& scene = Milk();
    const Sample sample = MakeSample(scene, 20.0);
    const auto c = MatchFeatures3D(*scene.model, *sample.prepared, kShot352, Match3DOptions{});
    const auto ka = KeypointPositions(*scene.model), kb = KeypointPositions(*sample.prepared);
    std::vector<Eigen::Vector3f> a, b;
    for (const auto& x : c) {
      a.push_back(ka[x.a]);
      b.push_back(kb[x.b]);
    }
    // Keypoints are voxel centroids with ~8 mm residuals: a few inliers more or less move a
    // ~55-inlier fit by up to ~0.2 deg.
    compare(a, b, scene.derived.ransac_threshold_m, 0.3, 0.8, RotationAboutOpticalAxis(20.0));
  }
}

// Same inputs, any thread count, concurrent calls: same bits.
TEST(Features3D, ResultsDoNotDependOnThreads) {
  const Scene& scene = Milk();
  const Frame sample_frame = RotateFrame(scene.b, 15.0);
  auto run = [&](int threads) {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, threads);
    const auto prepared = Prepare3D(sample_frame, scene.options, scene.derived, kAll3D);
    std::vector<std::vector<Correspondence>> sets(3);
    std::vector<Estimate> estimates(3);
    tbb::parallel_for(0, 3, [&](int k) {
      sets[k] = MatchFeatures3D(*scene.model, *prepared, kAll3D[k], Match3DOptions{});
      estimates[k] = EstimateRigid3D(*scene.model, *prepared, sets[k], scene.ransac, scene.derived);
    });
    return std::make_pair(sets, estimates);
  };
  const auto one = run(1);
  const auto two = run(2);
  for (int k = 0; k < 3; ++k) {
    ASSERT_EQ(one.first[k].size(), two.first[k].size());
    for (std::size_t i = 0; i < one.first[k].size(); ++i) {
      EXPECT_EQ(one.first[k][i].a, two.first[k][i].a);
      EXPECT_EQ(one.first[k][i].b, two.first[k][i].b);
      EXPECT_EQ(one.first[k][i].distance, two.first[k][i].distance);
    }
    ASSERT_TRUE(one.second[k].ok);
    EXPECT_EQ(one.second[k].T_sample_from_a, two.second[k].T_sample_from_a);
    EXPECT_EQ(one.second[k].inliers, two.second[k].inliers);
  }
}

TEST(Features3D, NoValidDepthOrTooFewCorrespondencesFailCleanly) {
  const Scene& scene = Milk();
  Frame empty = scene.a;
  std::fill(empty.xyz.begin(), empty.xyz.end(), kInvalidDepth);
  const auto prepared = Prepare3D(empty, scene.options, scene.derived, kAll3D);
  const Prepared3DInfo info = Info(*prepared);
  EXPECT_EQ(info.keypoints, 0u);
  EXPECT_EQ(info.reason, "no valid depth");
  for (int id : kAll3D) {
    const auto c = MatchFeatures3D(*scene.model, *prepared, id, Match3DOptions{});
    EXPECT_TRUE(c.empty());
    const Estimate e = EstimateRigid3D(*scene.model, *prepared, c, scene.ransac, scene.derived);
    EXPECT_FALSE(e.ok);
    EXPECT_NE(e.reason.find("no valid depth"), std::string::npos) << e.reason;
  }
  EXPECT_THROW(DeriveParameters3D(empty, scene.options, scene.ransac), Error);

  const Sample sample = MakeSample(scene, 5.0);
  auto c = MatchFeatures3D(*scene.model, *sample.prepared, kShot352, Match3DOptions{});
  ASSERT_GE(c.size(), 2u);
  c.resize(2);
  const Estimate e = EstimateRigid3D(*scene.model, *sample.prepared, c, scene.ransac, scene.derived);
  EXPECT_FALSE(e.ok);
  EXPECT_NE(e.reason.find("correspondences"), std::string::npos) << e.reason;
  // Pure outliers: no model with three inliers.
  const Pairs junk = MakePairs(50, 0.0, 3);
  const Estimate j = EstimateRigidFromPairs(junk.a, junk.b, 0.001, Ransac3DOptions{});
  EXPECT_FALSE(j.ok);
  EXPECT_FALSE(j.reason.empty());
  // Out-of-range indices are a caller bug: an exception, not a crash.
  EXPECT_THROW(EstimateRigid3D(*scene.model, *sample.prepared, {C(0, 1 << 20, 0), C(1, 1, 0), C(2, 2, 0)}, scene.ransac,
                               scene.derived),
               Error);
}

TEST(Features3D, ProfilesAndDerivedParameters) {
  const Scene& scene = Milk();
  Features3DOptions report;
  report.profile = Profile3D::kReport;
  const Derived3D r = DeriveParameters3D(scene.a, report, scene.ransac);
  EXPECT_EQ(r.leaf_size_m, 0.01);
  EXPECT_EQ(r.normal_radius_m, 0.05);
  EXPECT_EQ(r.descriptor_radius_m, 0.1);
  EXPECT_EQ(r.ransac_threshold_m, 0.01);
  EXPECT_EQ(r.sift_min_scale_m, 0.005);
  const Derived3D& a = scene.derived;
  EXPECT_NEAR(a.median_depth_m, 0.74, 0.05);  // the milk table-top
  EXPECT_LE(a.model_points, scene.options.max_points);
  EXPECT_GE(a.leaf_size_m, a.median_depth_m / scene.options.reference_depth_m * 0.01);
  EXPECT_NEAR(a.normal_radius_m / a.leaf_size_m, 5.0, 1e-9);  // the report's ratios
  EXPECT_NEAR(a.descriptor_radius_m / a.leaf_size_m, 10.0, 1e-9);
  EXPECT_NEAR(a.ransac_threshold_m, a.leaf_size_m, 1e-12);
  const Json j = a.ToJson();
  for (const char* key :
       {"leaf_size_m", "normal_radius_m", "descriptor_radius_m", "ransac_threshold_m", "median_depth_m", "sigma_z_m"})
    EXPECT_TRUE(j.contains(key)) << key;

  // A far scene: the leaf follows the noise (3 sigma_z at 4 m is ~8 cm) and the cloud stays
  // within the point cap, so its cost is bounded.
  Frame far = scene.a;
  for (std::size_t i = 0; i < far.Pixels(); ++i) {
    for (int c = 0; c < 3; ++c) far.xyz[3 * i + c] *= 5.5f;  // 0.74 m -> ~4 m, same rays
  }
  const Derived3D f = DeriveParameters3D(far, scene.options, scene.ransac);
  EXPECT_NEAR(f.median_depth_m, 4.07, 0.3);
  EXPECT_GE(f.leaf_size_m, 3 * f.sigma_z_m - 1e-12);
  EXPECT_LE(f.model_points, scene.options.max_points);
  const auto prepared = Prepare3D(far, scene.options, f, std::vector<int>{kFpfh});
  EXPECT_LE(Info(*prepared).points, scene.options.max_points);
  EXPECT_LE(Info(*prepared).keypoints, scene.options.max_keypoints);
}

TEST(Features3D, CheckNamesTheBadField) {
  auto expect_field = [](auto&& check, const std::string& field) {
    try {
      check();
      ADD_FAILURE() << "no exception for " << field;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  Features3DOptions f;
  expect_field([&] { ParseEnum<Profile3D>("fast", "features3d.profile"); },
               "features3d.profile must be adaptive or report");
  expect_field([&] { ParseEnum<Keypoints3D>("harris", "features3d.keypoints"); }, "must be sift, uniform or iss");
  f.leaf_size_m = 0;
  expect_field([&] { f.Check(); }, "leaf_size_m");
  Ransac3DOptions r;
  r.confidence = 1.5;
  expect_field([&] { r.Check(); }, "confidence");
  r = Ransac3DOptions{};
  r.max_iterations = 0;
  expect_field([&] { r.Check(); }, "max_iterations");
  Match3DOptions m;
  m.lowe_ratio = 2;
  expect_field([&] { m.Check(); }, "lowe_ratio");
  EXPECT_THROW(Prepare3D(Milk().a, Features3DOptions{}, Milk().derived, std::vector<int>{kSift}), Error);
}

}  // namespace
}  // namespace mdreg::eval

namespace mdreg::eval {
namespace {

TEST(Features3D, UniquenessDropsModelKeypointsTheTypesDisagreeOn) {
  // Keypoint 1 is matched to 10 by FPFH and to 11 by SHOT352: ambiguous, dropped everywhere.
  // Keypoint 2 agrees (20 in both) and keypoint 3 is seen by one type only: both kept.
  std::vector<std::vector<Correspondence>> sets = {
      {{1, 10, 0.1f}, {2, 20, 0.2f}, {3, 30, 0.3f}},
      {{2, 20, 0.5f}, {1, 11, 0.6f}},
      {{4, 40, 0.7f}},
  };
  UniquenessFilter3D(&sets);
  ASSERT_EQ(sets[0].size(), 2u);
  EXPECT_EQ(sets[0][0].a, 2);
  EXPECT_EQ(sets[0][1].a, 3);
  ASSERT_EQ(sets[1].size(), 1u);
  EXPECT_EQ(sets[1][0].b, 20);
  EXPECT_EQ(sets[1][0].distance, 0.5f);
  ASSERT_EQ(sets[2].size(), 1u);
}

}  // namespace
}  // namespace mdreg::eval
