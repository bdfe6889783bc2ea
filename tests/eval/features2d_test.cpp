// Tests of the 2D measures: rotation recovery on synthetic and real images, MD2dR input,
// failures without texture, determinism.
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <set>
#include <thread>

#include "features2d/features2d.hpp"
#include "measures/builtin.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/pcd_io.hpp"
#include "test_data.hpp"

namespace mdreg::eval {
namespace {

const int kDescriptors[] = {kSift, kSurf, kOrb, kBrisk};
const char* Name(int id) { return id == kSift ? "SIFT" : id == kSurf ? "SURF" : id == kOrb ? "ORB" : "BRISK"; }

// A deterministic textured RGB image: blurred noise under random ellipses and rectangles.
cv::Mat TexturedImage(int width, int height, std::uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat noise(height, width, CV_8UC3);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::Mat img;
  cv::GaussianBlur(noise, img, {0, 0}, 3.0);
  for (int i = 0; i < 150; ++i) {
    const cv::Point c(rng.uniform(0, width), rng.uniform(0, height));
    const cv::Scalar colour(rng.uniform(0, 256), rng.uniform(0, 256), rng.uniform(0, 256));
    if (i % 2) {
      cv::ellipse(img, c, {rng.uniform(4, 40), rng.uniform(4, 40)}, rng.uniform(0, 180), 0, 360, colour, cv::FILLED,
                  cv::LINE_AA);
    } else {
      cv::rectangle(img, c, c + cv::Point(rng.uniform(4, 50), rng.uniform(4, 50)), colour, cv::FILLED, cv::LINE_AA);
    }
  }
  return img;
}

// Rotation about the principal point with mdreg's sign (positive turns +x towards +y).
cv::Mat RotateImage(const cv::Mat& img, const Intrinsics& k, double angle_deg) {
  const cv::Mat m = cv::getRotationMatrix2D(cv::Point2f(k.cx, k.cy), -angle_deg, 1.0);
  cv::Mat out;
  cv::warpAffine(img, out, m, img.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
  return out;
}

Ransac2DOptions Model(const std::string& model) {
  Ransac2DOptions o;
  o.model = ParseEnum<Model2D>(model, "model");
  return o;
}

cv::Mat MaskFromFrame(const std::vector<std::uint8_t>& m, int width, int height) {
  cv::Mat mask(height, width, CV_8UC1);
  for (std::size_t i = 0; i < m.size(); ++i) mask.data[i] = m[i] ? 255 : 0;
  return mask;
}

TEST(Features2D, RecoversRotationOnSyntheticImage) {
  const Intrinsics k;
  const cv::Mat a = TexturedImage(640, 480, 7);
  const Features2DOptions fopt;
  for (int id : kDescriptors) {
    const Features2D fa = ComputeFeatures2D(id, a, cv::Mat(), fopt);
    ASSERT_GT(fa.keypoints.size(), 100u) << Name(id);
    for (double angle : {10.0, 35.0, 60.0}) {
      const cv::Mat b = RotateImage(a, k, angle);
      const Features2D fb = ComputeFeatures2D(id, b, RotatedImageMask(k, 640, 480, angle), fopt);
      for (const std::string model : {"homography", "similarity"}) {
        const Estimate e = RunDescriptor2D(id, fa, fb, Match2DOptions(), Model(model));
        ASSERT_TRUE(e.ok) << Name(id) << " " << model << " " << angle << ": " << e.reason;
        // Noise-free bilinear resampling only. Over 0..60 deg by 5 (mdreg-features2d-bench
        // --synthetic) the worst errors were 0.084 deg (ORB, homography) and 0.034 deg (ORB,
        // similarity); 0.1 / 0.05 deg is about 0.7 / 0.35 px at the image corners.
        const double tol = model == "homography" ? 0.1 : 0.05;
        EXPECT_NEAR(e.rotation_deg, angle, tol) << Name(id) << " " << model;
        EXPECT_GT(e.inlier_rate, 0.5) << Name(id) << " " << model << " " << angle;
        EXPECT_LT(e.residual_rms, 1.5) << Name(id) << " " << model;
        EXPECT_GT(e.inlier_spread, 100.0) << Name(id) << " " << model;
      }
    }
  }
}

TEST(Features2D, RecoversRotationOnKinectFrame) {
  const Frame a = LoadPcd(test::GrabberPcd(1));
  KinectNoiseOptions noise;
  noise.random_seed = 3;
  const Features2DOptions fopt;
  // Worst abs errors (deg) over 65 samples (noise seeds 1-5, rotations 0..60 by 5) of this
  // frame at 3 px (mdreg-features2d-bench), rounded up: the full homography absorbs keypoint noise
  // into shear and perspective, which moves atan2(H10, H00) (read at pixel (0, 0)); read at the
  // inliers' centroid it moves about half as much; the similarity cannot absorb it.
  // Order: SIFT, SURF, ORB, BRISK.
  const double homography_tol[] = {0.5, 0.8, 1.3, 1.1};
  const double centroid_tol[] = {0.25, 0.35, 0.35, 0.35};
  const double similarity_tol[] = {0.06, 0.1, 0.2, 0.12};
  const Frame b = SynthesizeKinectB(a, noise);
  std::vector<Features2D> fa;
  for (int id : kDescriptors) fa.push_back(ComputeFeatures2D(id, RgbMat(a), cv::Mat(), fopt));
  for (double angle : {25.0, 50.0}) {
    std::vector<std::uint8_t> m;
    const Frame s = RotateFrame(b, angle, &m);
    const cv::Mat mask = MaskFromFrame(m, s.width, s.height);
    for (int d = 0; d < 4; ++d) {
      const int id = kDescriptors[d];
      const Features2D fb = ComputeFeatures2D(id, RgbMat(s), mask, fopt);
      for (const std::string config : {"homography", "centroid", "similarity"}) {
        Ransac2DOptions o = Model(config == "similarity" ? "similarity" : "homography");
        if (config == "centroid") o.angle_reading = AngleReading::kCentroid;
        const Estimate e = RunDescriptor2D(id, fa[d], fb, Match2DOptions(), o);
        ASSERT_TRUE(e.ok) << Name(id) << " " << config << ": " << e.reason;
        const double tol = config == "homography" ? homography_tol[d]
                           : config == "centroid" ? centroid_tol[d]
                                                  : similarity_tol[d];
        EXPECT_NEAR(e.rotation_deg, angle, tol) << Name(id) << " " << config;
        EXPECT_GE(e.inliers, 20u) << Name(id) << " " << config;
      }
    }
  }
}

TEST(Features2D, RotatedImageMaskMatchesRotateFrame) {
  const Frame a = LoadPcd(test::GrabberPcd(1));
  for (double angle : {0.0, 20.0, 55.0}) {
    std::vector<std::uint8_t> m;
    RotateFrame(a, angle, &m);
    const cv::Mat expected = MaskFromFrame(m, a.width, a.height);
    const cv::Mat mask = RotatedImageMask(a.intrinsics, a.width, a.height, angle);
    EXPECT_LE(cv::countNonZero(expected != mask), 0.001 * a.Pixels()) << angle;
  }
}

TEST(Features2D, KeypointsAvoidTheInvalidArea) {
  const Intrinsics k;
  const cv::Mat b = RotateImage(TexturedImage(640, 480, 11), k, 40.0);
  const cv::Mat mask = RotatedImageMask(k, 640, 480, 40.0);
  Features2DOptions fopt;
  fopt.mask_erode_px = 6;
  cv::Mat far;
  cv::erode(mask, far, cv::getStructuringElement(cv::MORPH_ELLIPSE, {11, 11}));  // 5 px
  for (int id : kDescriptors) {
    const Features2D f = ComputeFeatures2D(id, b, mask, fopt);
    ASSERT_FALSE(f.keypoints.empty()) << Name(id);
    for (const cv::KeyPoint& kp : f.keypoints) {
      ASSERT_TRUE(far.at<std::uint8_t>(cvRound(kp.pt.y), cvRound(kp.pt.x))) << Name(id) << " " << kp.pt;
    }
  }
}

// Hand-made features: descriptor rows are chosen so that each a_i's nearest b is known.
Features2D HandMade(const std::vector<cv::Point2f>& pts, const cv::Mat& desc, int norm) {
  Features2D f;
  for (const cv::Point2f& p : pts) f.keypoints.emplace_back(p, 5.f);
  f.descriptors = desc;
  f.norm_type = norm;
  return f;
}

TEST(Features2D, MatchingSortsCrossChecksAndKeepsBestK) {
  // 1-D float descriptors. a = {0, 10, 20, 30.5}, b = {30, 0.3, 10.2, 21}: nearest pairs with
  // distances 0.3 (a0-b1), 0.2 (a1-b2), 1 (a2-b3), 0.5 (a3-b0).
  const cv::Mat da = (cv::Mat_<float>(4, 1) << 0, 10, 20, 30.5);
  const cv::Mat db = (cv::Mat_<float>(4, 1) << 30, 0.3, 10.2, 21);
  const std::vector<cv::Point2f> pa = {{1, 1}, {2, 2}, {3, 3}, {4, 4}};
  const std::vector<cv::Point2f> pb = {{5, 5}, {6, 6}, {7, 7}, {8, 8}};
  const Features2D a = HandMade(pa, da, cv::NORM_L2), b = HandMade(pb, db, cv::NORM_L2);
  Match2DOptions mo;
  auto m = MatchFeatures2D(a, b, mo);
  ASSERT_EQ(m.size(), 4u);
  EXPECT_EQ(m[0].a, 1);
  EXPECT_EQ(m[0].b, 2);
  EXPECT_EQ(m[1].a, 0);
  EXPECT_EQ(m[1].b, 1);
  EXPECT_EQ(m[2].a, 3);
  EXPECT_EQ(m[2].b, 0);
  EXPECT_EQ(m[3].a, 2);
  EXPECT_EQ(m[3].b, 3);
  EXPECT_NEAR(m[0].distance, 0.2f, 1e-5);
  mo.best_k = 2;
  m = MatchFeatures2D(a, b, mo);
  ASSERT_EQ(m.size(), 2u);
  EXPECT_EQ(m[1].a, 0);

  // Cross-check: a2 = 20 and an extra a4 = 21.2 both want b3 = 21; only a4 survives.
  const cv::Mat da2 = (cv::Mat_<float>(5, 1) << 0, 10, 20, 30.5, 21.2);
  std::vector<cv::Point2f> pa2 = pa;
  pa2.push_back({9, 9});
  const Features2D a2 = HandMade(pa2, da2, cv::NORM_L2);
  m = MatchFeatures2D(a2, b, Match2DOptions());
  ASSERT_EQ(m.size(), 4u);
  for (const Correspondence& c : m) EXPECT_NE(c.a, 2);
  Match2DOptions no_cc;
  no_cc.cross_check = false;
  EXPECT_EQ(MatchFeatures2D(a2, b, no_cc).size(), 5u);
  // Lowe at 0.05: d1/d2 = 0.3/9.9 (a0), 0.2/9.7 (a1), 1/9.8 (a2), 0.5/9.5 (a3), 0.2/8.8 (a4).
  Match2DOptions lowe = no_cc;
  lowe.lowe_ratio = 0.05;
  m = MatchFeatures2D(a2, b, lowe);
  std::vector<int> kept;
  for (const Correspondence& c : m) kept.push_back(c.a);
  std::sort(kept.begin(), kept.end());
  EXPECT_EQ(kept, (std::vector<int>{0, 1, 4}));
}

TEST(Features2D, Md2dRSortsPerDescriptorBeforeMerging) {
  // Descriptor 0: L2 with distances 0.3, 0.2, 1.0, 0.5 (as above). Descriptor 1: Hamming with
  // distances 1, 2, 3 bits, whose scale is unrelated: a global sort would interleave them.
  const cv::Mat da0 = (cv::Mat_<float>(4, 1) << 0, 10, 20, 30.5);
  const cv::Mat db0 = (cv::Mat_<float>(4, 1) << 30, 0.3, 10.2, 21);
  const std::vector<cv::Point2f> pa0 = {{1, 1}, {2, 2}, {3, 3}, {4, 4}};
  const std::vector<cv::Point2f> pb0 = {{5, 5}, {6, 6}, {7, 7}, {8, 8}};
  const cv::Mat da1 = (cv::Mat_<std::uint8_t>(3, 1) << 0x00, 0xF0, 0x0F);
  const cv::Mat db1 = (cv::Mat_<std::uint8_t>(3, 1) << 0xF3, 0x01, 0x8F);
  // Nearest (and mutual) pairs: a0 (0x00) - b1 (0x01) 1 bit; a2 (0x0F) - b2 (0x8F) 1 bit;
  // a1 (0xF0) - b0 (0xF3) 2 bits. a0 -> b1 repeats the points of descriptor 0's best pair
  // (a1 -> b2 there): kept once.
  const std::vector<cv::Point2f> pa1 = {{2, 2}, {20, 20}, {30, 30}};
  const std::vector<cv::Point2f> pb1 = {{21, 21}, {7, 7}, {31, 31}};
  const Features2D a0 = HandMade(pa0, da0, cv::NORM_L2), b0 = HandMade(pb0, db0, cv::NORM_L2);
  const Features2D a1 = HandMade(pa1, da1, cv::NORM_HAMMING), b1 = HandMade(pb1, db1, cv::NORM_HAMMING);
  Match2DOptions mo;
  mo.best_k = 3;
  const auto in = Md2dRInput({&a0, &a1}, {&b0, &b1}, mo);
  // Descriptor 0's best 3 in its own order, then descriptor 1's best 3 minus the duplicate.
  ASSERT_EQ(in.size(), 5u);
  const float expected_d[] = {0.2f, 0.3f, 0.5f, 1.f, 2.f};
  const int expected_src[] = {0, 0, 0, 1, 1};
  for (std::size_t i = 0; i < in.size(); ++i) {
    EXPECT_EQ(in[i].source, expected_src[i]) << i;
    EXPECT_NEAR(in[i].distance, expected_d[i], 1e-5) << i;
  }
  EXPECT_EQ(in[0].a, cv::Point2f(2, 2));
  EXPECT_EQ(in[0].b, cv::Point2f(7, 7));
  EXPECT_EQ(in[3].a, cv::Point2f(30, 30));  // a2 -> b2 of descriptor 1 (1 bit; a0's is the dup)
  EXPECT_EQ(in[4].a, cv::Point2f(20, 20));
  // Mismatched lists are an error, not a crash.
  EXPECT_THROW(Md2dRInput({&a0}, {&b0, &b1}, mo), Error);
  EXPECT_THROW(Md2dRInput({&a0}, {&b1}, mo), Error);  // L2 against Hamming
}

TEST(Features2D, Md2dRRecoversRotation) {
  const Intrinsics k;
  const cv::Mat a = TexturedImage(640, 480, 5);
  const cv::Mat b = RotateImage(a, k, 20.0);
  const cv::Mat mask = RotatedImageMask(k, 640, 480, 20.0);
  std::vector<Features2D> fa, fb;
  for (int id : kDescriptors) {
    fa.push_back(ComputeFeatures2D(id, a, cv::Mat(), Features2DOptions()));
    fb.push_back(ComputeFeatures2D(id, b, mask, Features2DOptions()));
  }
  std::vector<const Features2D*> pa, pb;
  for (std::size_t i = 0; i < fa.size(); ++i) pa.push_back(&fa[i]), pb.push_back(&fb[i]);
  for (const std::string model : {"homography", "similarity"}) {
    const Estimate e = RunMd2dR(pa, pb, Match2DOptions(), Model(model));
    ASSERT_TRUE(e.ok) << e.reason;
    EXPECT_EQ(e.measure_id, kMd2dR);
    EXPECT_GT(e.correspondences, 300u);  // four best-100 sets, few duplicates
    EXPECT_NEAR(e.rotation_deg, 20.0, 0.05) << model;
  }
}

TEST(Features2D, UntexturedImageFailsWithReason) {
  const cv::Mat flat(480, 640, CV_8UC3, cv::Scalar(120, 120, 120));
  const cv::Mat textured = TexturedImage(640, 480, 3);
  for (int id : kDescriptors) {
    const Features2D f = ComputeFeatures2D(id, flat, cv::Mat(), Features2DOptions());
    EXPECT_TRUE(f.keypoints.empty()) << Name(id);
    const Features2D t = ComputeFeatures2D(id, textured, cv::Mat(), Features2DOptions());
    for (const std::string model : {"homography", "similarity", "affine"}) {
      const Estimate e = RunDescriptor2D(id, t, f, Match2DOptions(), Model(model));
      EXPECT_FALSE(e.ok) << Name(id);
      EXPECT_FALSE(e.reason.empty()) << Name(id);
      EXPECT_TRUE(std::isnan(e.rotation_deg));
    }
    const Estimate md = RunMd2dR({&t, &f}, {&f, &f}, Match2DOptions(), Ransac2DOptions());
    EXPECT_FALSE(md.ok);
    EXPECT_FALSE(md.reason.empty());
  }
}

TEST(Features2D, DegenerateInputsFailWithReason) {
  Ransac2DOptions o;
  EXPECT_FALSE(EstimateMotion2D({{1, 1}}, {{2, 2}}, o).ok);
  const std::vector<cv::Point2f> same(10, cv::Point2f(5, 5));
  Estimate e = EstimateMotion2D(same, same, o);
  EXPECT_FALSE(e.ok);
  EXPECT_NE(e.reason.find("degenerate"), std::string::npos) << e.reason;
  // Collinear points determine no homography.
  std::vector<cv::Point2f> line_a, line_b;
  for (int i = 0; i < 20; ++i) line_a.emplace_back(10.f * i, 5.f * i), line_b.emplace_back(10.f * i + 3, 5.f * i + 1);
  for (const char* method : {"ransac", "lmeds", "rho", "magsac", "prosac"}) {
    o.method = ParseEnum<Method2D>(method, "method");
    e = EstimateMotion2D(line_a, line_b, o);
    EXPECT_FALSE(e.ok) << method << " found " << e.rotation_deg;
    EXPECT_FALSE(e.reason.empty()) << method;
  }
  EXPECT_THROW(EstimateMotion2D(line_a, same, o), Error);  // sizes differ
}

TEST(Features2D, OptionsCheckNamesTheField) {
  auto message = [](auto&& fn) {
    try {
      fn();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  Features2DOptions f;
  f.mask_erode_px = 101;
  EXPECT_NE(message([&] { f.Check(); }).find("mask_erode_px"), std::string::npos);
  Ransac2DOptions r;
  r.method = Method2D::kMagsac;
  r.model = Model2D::kSimilarity;
  EXPECT_NE(message([&] { r.Check(); }).find("the similarity model supports ransac, lmeds only"), std::string::npos)
      << message([&] { r.Check(); });
  EXPECT_FALSE(Model2DSupports(Model2D::kAffine, Method2D::kRho));
  EXPECT_EQ(MethodFor(Model2D::kSimilarity, Method2D::kMagsac), Method2D::kRansac);
  EXPECT_EQ(MethodFor(Model2D::kAffine, Method2D::kMagsac), Method2D::kMagsac);
  EXPECT_NE(message([&] {
              ParseEnum<AngleReading>("middle", "ransac2d.angle_reading");
            }).find("ransac2d.angle_reading must be origin or centroid, got 'middle'"),
            std::string::npos);
  r = Ransac2DOptions();
  r.threshold_px = 0;
  EXPECT_NE(message([&] { r.Check(); }).find("threshold_px"), std::string::npos);
  Match2DOptions m;
  m.lowe_ratio = 2;
  EXPECT_NE(message([&] { m.Check(); }).find("lowe_ratio"), std::string::npos);
  EXPECT_THROW(ComputeFeatures2D(kFpfh, TexturedImage(64, 64, 1), cv::Mat(), Features2DOptions()), Error);
  EXPECT_EQ(Ransac2DOptions().ToJson()["threshold_px"], 3.0);
}

bool SameFeatures(const Features2D& x, const Features2D& y) {
  if (x.keypoints.size() != y.keypoints.size() || x.norm_type != y.norm_type) return false;
  for (std::size_t i = 0; i < x.keypoints.size(); ++i) {
    const cv::KeyPoint &p = x.keypoints[i], &q = y.keypoints[i];
    if (p.pt != q.pt || p.size != q.size || p.angle != q.angle || p.response != q.response) return false;
  }
  if (x.descriptors.size() != y.descriptors.size() || x.descriptors.type() != y.descriptors.type()) return false;
  return x.descriptors.empty() ||
         std::memcmp(x.descriptors.data, y.descriptors.data, x.descriptors.total() * x.descriptors.elemSize()) == 0;
}

bool SameEstimate(const Estimate& x, const Estimate& y) {
  return x.ok == y.ok && x.inliers == y.inliers && x.correspondences == y.correspondences &&
         std::memcmp(x.H_sample_from_a.data(), y.H_sample_from_a.data(), 9 * sizeof(double)) == 0 &&
         std::memcmp(&x.rotation_deg, &y.rotation_deg, sizeof(double)) == 0;
}

TEST(Features2D, DeterministicAcrossCallsAndThreads) {
  const Intrinsics k;
  const cv::Mat a = TexturedImage(640, 480, 9);
  const cv::Mat b = RotateImage(a, k, 33.0);
  const cv::Mat mask = RotatedImageMask(k, 640, 480, 33.0);
  struct Run {
    Features2D fb;
    Estimate ransac, magsac;
  };
  for (int id : kDescriptors) {
    auto run = [&](Run* out) {
      const Features2D fa = ComputeFeatures2D(id, a, cv::Mat(), Features2DOptions());
      out->fb = ComputeFeatures2D(id, b, mask, Features2DOptions());
      Ransac2DOptions o;
      out->ransac = RunDescriptor2D(id, fa, out->fb, Match2DOptions(), o);
      o.method = Method2D::kMagsac;
      out->magsac = RunDescriptor2D(id, fa, out->fb, Match2DOptions(), o);
    };
    Run r1, r2, r3, r4;
    run(&r1);
    // Two concurrent runs, then one with OpenCV's own parallel loops off.
    std::thread t([&] { run(&r2); });
    run(&r3);
    t.join();
    const int threads = cv::getNumThreads();
    cv::setNumThreads(1);
    run(&r4);
    cv::setNumThreads(threads);
    EXPECT_TRUE(r1.ransac.ok && r1.magsac.ok) << Name(id);
    for (const Run* r : {&r2, &r3, &r4}) {
      EXPECT_TRUE(SameFeatures(r1.fb, r->fb)) << Name(id);
      EXPECT_TRUE(SameEstimate(r1.ransac, r->ransac)) << Name(id) << " ransac";
      EXPECT_TRUE(SameEstimate(r1.magsac, r->magsac)) << Name(id) << " magsac";
    }
  }
}

TEST(Features2D, UsacSeedIsUsed) {
  // Noisy pairs with a third of outliers: the same seed repeats its fit bit for bit.
  cv::RNG rng(4);
  std::vector<cv::Point2f> pa, pb;
  const Eigen::Matrix3d h = HomographyFromRotation(Intrinsics(), 12.0);
  for (int i = 0; i < 200; ++i) {
    const cv::Point2f p(rng.uniform(0.f, 640.f), rng.uniform(0.f, 480.f));
    const Eigen::Vector3d q = h * Eigen::Vector3d(p.x, p.y, 1);
    pa.push_back(p);
    if (i % 3 == 0)
      pb.emplace_back(rng.uniform(0.f, 640.f), rng.uniform(0.f, 480.f));
    else
      pb.emplace_back(q[0] / q[2] + rng.gaussian(0.7), q[1] / q[2] + rng.gaussian(0.7));
  }
  Ransac2DOptions o;
  o.method = Method2D::kMagsac;
  o.random_seed = 1;
  const Estimate e1 = EstimateMotion2D(pa, pb, o), e1b = EstimateMotion2D(pa, pb, o);
  o.random_seed = 2;
  const Estimate e2 = EstimateMotion2D(pa, pb, o);
  ASSERT_TRUE(e1.ok && e2.ok);
  EXPECT_TRUE(SameEstimate(e1, e1b));
  EXPECT_NEAR(e1.rotation_deg, 12.0, 0.2);
  EXPECT_NEAR(e2.rotation_deg, 12.0, 0.2);
  // Converged fits end on the same inlier set whatever the seed; a single draw shows that the
  // seed reaches the sampler.
  o.max_iterations = 1;
  std::set<std::size_t> inlier_counts;
  for (std::uint64_t seed = 1; seed <= 8; ++seed) {
    o.random_seed = seed;
    const Estimate e = EstimateMotion2D(pa, pb, o);
    inlier_counts.insert(e.ok ? e.inliers : 0);
  }
  EXPECT_GT(inlier_counts.size(), 1u);
}

}  // namespace
}  // namespace mdreg::eval
