// SURF validation: scale covariance on synthetic blobs, rotation covariance and rotation recovery
// on a synthetic texture, repeatability and matching beside OpenCV's SIFT on a real Kinect frame.
#include <gtest/gtest.h>
#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "mdreg/error.hpp"
#include "mdreg/pcd_io.hpp"
#include "surf/surf.hpp"
#include "test_data.hpp"

namespace mdreg::eval {
namespace {

constexpr double kPi = 3.14159265358979323846;

struct Features {
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
};

Features Surf(const cv::Mat& gray, const cv::Mat& mask = cv::Mat(), const SurfOptions& options = SurfOptions()) {
  Features f;
  DetectAndComputeSurf(gray, mask, options, &f.keypoints, &f.descriptors);
  return f;
}

Features Sift(const cv::Mat& gray, const cv::Mat& mask = cv::Mat()) {
  Features f;
  cv::SIFT::create()->detectAndCompute(gray, mask, f.keypoints, f.descriptors);
  return f;
}

double Wrap180(double deg) {
  deg = std::fmod(deg, 360.0);
  if (deg > 180.0) deg -= 360.0;
  if (deg <= -180.0) deg += 360.0;
  return deg;
}

double Median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

cv::Point2f Map(const cv::Mat& m, const cv::Point2f& p) {  // 2x3 CV_64F
  return {static_cast<float>(m.at<double>(0, 0) * p.x + m.at<double>(0, 1) * p.y + m.at<double>(0, 2)),
          static_cast<float>(m.at<double>(1, 0) * p.x + m.at<double>(1, 1) * p.y + m.at<double>(1, 2))};
}

// The image rotated counter-clockwise on screen by angle_deg about `centre`, and the mask of its
// valid area shrunk by 2 px so that no interpolated border pixel counts as valid.
struct Rotated {
  cv::Mat image, mask, m_b_from_a;
};
Rotated Rotate(const cv::Mat& image, const cv::Point2f& centre, double angle_deg) {
  Rotated r;
  r.m_b_from_a = cv::getRotationMatrix2D(centre, angle_deg, 1.0);
  cv::warpAffine(image, r.image, r.m_b_from_a, image.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::Mat ones(image.size(), CV_8UC1, cv::Scalar(255));
  cv::warpAffine(ones, r.mask, r.m_b_from_a, image.size(), cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::erode(r.mask, r.mask, cv::Mat(), cv::Point(-1, -1), 2);
  return r;
}

// Brute-force L2 matching with cross-check.
std::vector<cv::DMatch> Match(const Features& a, const Features& b) {
  std::vector<cv::DMatch> matches;
  if (a.keypoints.empty() || b.keypoints.empty()) return matches;
  cv::BFMatcher(cv::NORM_L2, true).match(a.descriptors, b.descriptors, matches);
  return matches;
}

// RANSAC similarity fit; returns the rotation atan2(M10, M00) in degrees (image coordinates,
// y down) and the inlier mask.
double FitRotationDeg(const Features& a, const Features& b, const std::vector<cv::DMatch>& matches,
                      std::vector<uchar>* inliers) {
  std::vector<cv::Point2f> pa, pb;
  for (const cv::DMatch& m : matches) {
    pa.push_back(a.keypoints[m.queryIdx].pt);
    pb.push_back(b.keypoints[m.trainIdx].pt);
  }
  if (pa.size() < 3) return std::numeric_limits<double>::quiet_NaN();
  cv::Mat m = cv::estimateAffinePartial2D(pa, pb, *inliers, cv::RANSAC, 1.0, 5000, 0.999, 20);
  if (m.empty()) return std::numeric_limits<double>::quiet_NaN();
  return std::atan2(m.at<double>(1, 0), m.at<double>(0, 0)) * 180.0 / kPi;
}

// ---------------------------------------------------------------------------------------------
// Scale: isolated Gaussian blobs of known sigma. Box-filter det(H) peaks at a fixed fraction of
// the blob's sigma (about 0.73 here: the box lobes are wider than the Gaussian derivative's), so
// the test checks proportionality: s / sigma within 15% of its mean over a 6x range of sizes.
TEST(Surf, ScaleFollowsBlobSize) {
  const double sigmas[] = {2.5, 3.5, 5.0, 7.0, 10.0, 15.0};
  std::vector<double> ratios;
  for (double sigma : sigmas) {
    const int side = std::max(160, static_cast<int>(12 * sigma));
    for (int polarity : {+1, -1}) {
      // Off-grid centre, so that the sub-pixel interpolation is exercised.
      const double cx = side / 2.0 + 0.37, cy = side / 2.0 - 0.21;
      cv::Mat image(side, side, CV_32F);
      for (int y = 0; y < side; ++y) {
        for (int x = 0; x < side; ++x) {
          const double r2 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
          image.at<float>(y, x) = static_cast<float>(128.0 + polarity * 100.0 * std::exp(-r2 / (2 * sigma * sigma)));
        }
      }
      cv::Mat gray;
      image.convertTo(gray, CV_8U);
      const Features f = Surf(gray);
      // The strongest response in the image is the blob (overlapping octaves may report it
      // more than once, at nearly the same place and scale).
      ASSERT_FALSE(f.keypoints.empty()) << "sigma " << sigma;
      const cv::KeyPoint& kp =
          *std::max_element(f.keypoints.begin(), f.keypoints.end(),
                            [](const cv::KeyPoint& a, const cv::KeyPoint& b) { return a.response < b.response; });
      const double s = 1.2 * kp.size / 9.0;
      const double error_px = std::hypot(kp.pt.x - cx, kp.pt.y - cy);
      std::printf(
          "blob sigma %5.1f polarity %+d: s %6.3f  s/sigma %.3f  position error %.3f px  "
          "octave %d  class_id %+d\n",
          sigma, polarity, s, s / sigma, error_px, kp.octave, kp.class_id);
      // Sampling steps grow to 8 px in the third octave; 1 px there is 1/8 of a sample.
      EXPECT_LT(error_px, 1.0) << "sigma " << sigma;
      // Bright blob: Dxx + Dyy < 0 at its centre.
      EXPECT_EQ(kp.class_id, polarity > 0 ? -1 : +1) << "sigma " << sigma;
      ratios.push_back(s / sigma);
    }
  }
  const double mean = std::accumulate(ratios.begin(), ratios.end(), 0.0) / ratios.size();
  for (double r : ratios) EXPECT_NEAR(r / mean, 1.0, 0.15) << "s/sigma " << r << " mean " << mean;
  // And the absolute calibration stays where the paper's s = 1.2 L / 9 puts it.
  EXPECT_GT(mean, 0.6);
  EXPECT_LT(mean, 0.9);
}

// A disc of radius r is a blob of scale proportional to r as well.
TEST(Surf, ScaleFollowsDiscRadius) {
  const double radii[] = {5.0, 8.0, 12.0, 18.0};
  std::vector<double> ratios;
  for (double radius : radii) {
    const int side = 200;
    cv::Mat image(side, side, CV_8UC1, cv::Scalar(50));
    // Anti-aliased disc, drawn at 1/16 px precision.
    cv::circle(image, cv::Point(side * 8 + 5, side * 8 - 3), static_cast<int>(radius * 16), cv::Scalar(200), cv::FILLED,
               cv::LINE_AA, 4);
    const double cx = (side * 8 + 5) / 16.0, cy = (side * 8 - 3) / 16.0;
    const Features f = Surf(image);
    ASSERT_FALSE(f.keypoints.empty());
    const cv::KeyPoint& kp =
        *std::max_element(f.keypoints.begin(), f.keypoints.end(),
                          [](const cv::KeyPoint& a, const cv::KeyPoint& b) { return a.response < b.response; });
    const double s = 1.2 * kp.size / 9.0;
    std::printf("disc r %5.1f: s %6.3f  s/r %.3f  position error %.3f px\n", radius, s, s / radius,
                std::hypot(kp.pt.x - cx, kp.pt.y - cy));
    EXPECT_LT(std::hypot(kp.pt.x - cx, kp.pt.y - cy), 1.0);
    ratios.push_back(s / radius);
  }
  const double mean = std::accumulate(ratios.begin(), ratios.end(), 0.0) / ratios.size();
  for (double r : ratios) EXPECT_NEAR(r / mean, 1.0, 0.15) << "s/r " << r << " mean " << mean;
}

// ---------------------------------------------------------------------------------------------
// A deterministic texture: random anti-aliased ellipses and triangles, slightly blurred.
cv::Mat SyntheticTexture(int width, int height, std::uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat image(height, width, CV_8UC1, cv::Scalar(128));
  for (int n = 0; n < 400; ++n) {
    const cv::Point centre(rng.uniform(0, width), rng.uniform(0, height));
    const int value = rng.uniform(20, 236);
    if (rng.uniform(0, 2) == 0) {
      const cv::Size axes(rng.uniform(3, 25), rng.uniform(3, 25));
      cv::ellipse(image, centre, axes, rng.uniform(0.0, 180.0), 0, 360, cv::Scalar(value), cv::FILLED, cv::LINE_AA);
    } else {
      std::vector<cv::Point> triangle;
      for (int k = 0; k < 3; ++k) {
        triangle.emplace_back(centre.x + rng.uniform(-25, 26), centre.y + rng.uniform(-25, 26));
      }
      cv::fillConvexPoly(image, triangle, cv::Scalar(value), cv::LINE_AA);
    }
  }
  cv::GaussianBlur(image, image, cv::Size(0, 0), 1.0);
  return image;
}

// Rotation: orientations turn with the image, and matching + RANSAC recover the rotation.
TEST(Surf, RotationCovariantOnSyntheticTexture) {
  const cv::Mat a = SyntheticTexture(640, 480, 7);
  const cv::Point2f centre((a.cols - 1) / 2.0f, (a.rows - 1) / 2.0f);
  const Features fa = Surf(a);
  ASSERT_GT(fa.keypoints.size(), 200u);
  for (double angle : {10.0, 30.0, 45.0, 60.0, 90.0, 135.0}) {
    const Rotated b = Rotate(a, centre, angle);
    const Features fb = Surf(b.image, b.mask);
    const std::vector<cv::DMatch> matches = Match(fa, fb);
    std::vector<uchar> inliers;
    const double rotation_deg = FitRotationDeg(fa, fb, matches, &inliers);
    // getRotationMatrix2D turns counter-clockwise on screen: in y-down coordinates that is -angle.
    const double error_deg = Wrap180(rotation_deg + angle);
    std::vector<double> orientation_error_deg;
    int correct = 0;
    for (std::size_t k = 0; k < matches.size(); ++k) {
      const cv::KeyPoint& ka = fa.keypoints[matches[k].queryIdx];
      const cv::KeyPoint& kb = fb.keypoints[matches[k].trainIdx];
      const cv::Point2f expected = Map(b.m_b_from_a, ka.pt);
      if (std::hypot(kb.pt.x - expected.x, kb.pt.y - expected.y) > 2.0) continue;
      ++correct;
      orientation_error_deg.push_back(std::abs(Wrap180(kb.angle - ka.angle + angle)));
    }
    const double median_orientation_error = Median(orientation_error_deg);
    std::printf(
        "texture rot %5.1f: kp %zu/%zu matches %zu correct %d inliers %d  rotation error "
        "%+.4f deg  median orientation error %.2f deg\n",
        angle, fa.keypoints.size(), fb.keypoints.size(), matches.size(), correct, cv::countNonZero(inliers), error_deg,
        median_orientation_error);
    EXPECT_LT(std::abs(error_deg), 0.1) << "angle " << angle;
    EXPECT_GT(correct, 100) << "angle " << angle;
    // Measured 2.2-3.5 deg: box Haar wavelets on an axis-aligned sample grid are not exactly
    // rotation covariant (SIFT's gradient histogram gets 0.6-1.3 deg on the Kinect frame). A
    // wrong sign convention would give 2 x angle, a broken estimate about 90 deg.
    EXPECT_LT(median_orientation_error, 5.0) << "angle " << angle;
    // At 90 deg about the centre of an even-sized image, pixels map onto pixels and the grid
    // and wavelets are symmetric: only the detector's sampling grid (offset by one pixel) differs.
    if (angle == 90.0) {
      EXPECT_LT(median_orientation_error, 1.5);
    }
  }
}

// Upright and extended variants: shapes, unit norm, angle 0 for U-SURF.
TEST(Surf, VariantsAndOutputs) {
  const cv::Mat a = SyntheticTexture(320, 240, 3);
  for (bool extended : {false, true}) {
    for (bool upright : {false, true}) {
      SurfOptions options;
      options.extended = extended;
      options.upright = upright;
      const Features f = Surf(a, cv::Mat(), options);
      ASSERT_GT(f.keypoints.size(), 20u);
      ASSERT_EQ(f.descriptors.rows, static_cast<int>(f.keypoints.size()));
      ASSERT_EQ(f.descriptors.cols, extended ? 128 : 64);
      ASSERT_EQ(f.descriptors.type(), CV_32F);
      for (int i = 0; i < f.descriptors.rows; ++i) {
        EXPECT_NEAR(cv::norm(f.descriptors.row(i)), 1.0, 1e-5);
      }
      for (const cv::KeyPoint& kp : f.keypoints) {
        EXPECT_TRUE(kp.class_id == 1 || kp.class_id == -1);
        EXPECT_GE(kp.angle, 0.0f);
        EXPECT_LT(kp.angle, 360.0f);
        if (upright) {
          EXPECT_EQ(kp.angle, 0.0f);
        }
        EXPECT_GT(kp.response, options.hessian_threshold);
        EXPECT_GE(kp.size, 9.0f);
      }
    }
  }
  // U-SURF matches an unrotated copy with small brightness changes exactly in place.
  SurfOptions upright;
  upright.upright = true;
  cv::Mat brighter;
  a.convertTo(brighter, CV_8U, 1.1, 5.0);
  const Features f1 = Surf(a, cv::Mat(), upright), f2 = Surf(brighter, cv::Mat(), upright);
  const std::vector<cv::DMatch> matches = Match(f1, f2);
  int correct = 0;
  for (const cv::DMatch& m : matches) {
    const cv::Point2f d = f1.keypoints[m.queryIdx].pt - f2.keypoints[m.trainIdx].pt;
    correct += std::hypot(d.x, d.y) < 1.0;
  }
  EXPECT_GT(correct, 0.9 * matches.size());
}

// The evaluator promises bit-identical results for any thread count: no hidden state.
TEST(Surf, Deterministic) {
  const cv::Mat a = SyntheticTexture(320, 240, 11);
  const Features f1 = Surf(a), f2 = Surf(a);
  ASSERT_EQ(f1.keypoints.size(), f2.keypoints.size());
  for (std::size_t i = 0; i < f1.keypoints.size(); ++i) {
    EXPECT_EQ(f1.keypoints[i].pt, f2.keypoints[i].pt);
    EXPECT_EQ(f1.keypoints[i].angle, f2.keypoints[i].angle);
  }
  EXPECT_EQ(cv::norm(f1.descriptors, f2.descriptors, cv::NORM_INF), 0.0);
}

TEST(Surf, MaxFeaturesKeepsTheStrongest) {
  const cv::Mat a = SyntheticTexture(320, 240, 5);
  const Features all = Surf(a);
  SurfOptions options;
  options.max_features = 25;
  const Features some = Surf(a, cv::Mat(), options);
  ASSERT_GT(all.keypoints.size(), 25u);
  ASSERT_EQ(some.keypoints.size(), 25u);
  std::vector<float> responses;
  for (const cv::KeyPoint& kp : all.keypoints) responses.push_back(kp.response);
  std::sort(responses.rbegin(), responses.rend());
  for (const cv::KeyPoint& kp : some.keypoints) EXPECT_GE(kp.response, responses[24]);
}

// Keypoints appear only where the whole Hessian filter lies in the mask's valid area.
TEST(Surf, MaskLimitsKeypoints) {
  const cv::Mat a = SyntheticTexture(320, 240, 9);
  cv::Mat mask(a.size(), CV_8UC1, cv::Scalar(0));
  mask(cv::Rect(0, 0, 160, 240)).setTo(1);  // any non-zero value is valid
  const Features all = Surf(a), left = Surf(a, mask);
  ASSERT_GT(left.keypoints.size(), 10u);
  EXPECT_LT(left.keypoints.size(), all.keypoints.size());
  for (const cv::KeyPoint& kp : left.keypoints) {
    EXPECT_LE(kp.pt.x + kp.size / 2, 161.0f);  // support rounded to whole pixels
  }
  // Inside the valid area, away from its edge, the masked run finds the same keypoints.
  int inner = 0, found = 0;
  for (const cv::KeyPoint& kp : all.keypoints) {
    if (kp.pt.x + kp.size > 150) continue;
    ++inner;
    for (const cv::KeyPoint& kl : left.keypoints) {
      if (std::hypot(kp.pt.x - kl.pt.x, kp.pt.y - kl.pt.y) < 1e-3) {
        ++found;
        break;
      }
    }
  }
  EXPECT_EQ(found, inner);
}

TEST(Surf, RejectsBadInput) {
  const cv::Mat gray(100, 100, CV_8UC1, cv::Scalar(0));
  std::vector<cv::KeyPoint> kp;
  cv::Mat d;
  EXPECT_THROW(DetectAndComputeSurf(cv::Mat(100, 100, CV_8UC3), cv::Mat(), {}, &kp, &d), Error);
  EXPECT_THROW(DetectAndComputeSurf(cv::Mat(), cv::Mat(), {}, &kp, &d), Error);
  EXPECT_THROW(DetectAndComputeSurf(gray, cv::Mat(50, 50, CV_8UC1), {}, &kp, &d), Error);
  EXPECT_THROW(DetectAndComputeSurf(gray, cv::Mat(), {}, nullptr, &d), Error);
  SurfOptions bad;
  bad.intervals = 2;
  try {
    bad.Check();
    ADD_FAILURE() << "intervals = 2 accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("intervals"), std::string::npos) << e.what();
  }
  bad = SurfOptions();
  bad.hessian_threshold = -1;
  EXPECT_THROW(bad.Check(), Error);
  bad = SurfOptions();
  bad.max_features = -3;
  EXPECT_THROW(bad.Check(), Error);
  // A flat image has no keypoints and a 0 x 64 descriptor matrix.
  DetectAndComputeSurf(gray, cv::Mat(), {}, &kp, &d);
  EXPECT_TRUE(kp.empty());
  EXPECT_EQ(d.cols, 64);
  EXPECT_EQ(d.rows, 0);
}

// ---------------------------------------------------------------------------------------------
// Real data: grabber frame 1 rotated about the principal point.
struct RealFigures {
  std::size_t keypoints_a = 0, keypoints_b = 0;
  int countable = 0, repeated = 0;
  std::size_t matches = 0;
  int correct = 0;
  double median_orientation_error_deg = std::numeric_limits<double>::quiet_NaN();
  double rotation_error_deg = std::numeric_limits<double>::quiet_NaN();
  double repeatability() const { return countable ? static_cast<double>(repeated) / countable : 0; }
  double precision() const { return matches ? static_cast<double>(correct) / matches : 0; }
};

// Repeatability: of A's keypoints whose image under the known rotation lies in B's valid area
// (farther than 0.75 size + 2 px from its edge, so that the keypoint's support is inside), the
// fraction with a B keypoint within 2 px and a size ratio below 1.5. Matching: cross-checked L2
// matches whose B keypoint is within 2 px of the mapped A keypoint are correct.
RealFigures Evaluate(const Features& fa, const Features& fb, const Rotated& b, double angle) {
  RealFigures r;
  r.keypoints_a = fa.keypoints.size();
  r.keypoints_b = fb.keypoints.size();
  cv::Mat distance_to_invalid;
  cv::distanceTransform(b.mask, distance_to_invalid, cv::DIST_L2, 3);
  for (const cv::KeyPoint& ka : fa.keypoints) {
    const cv::Point2f p = Map(b.m_b_from_a, ka.pt);
    const int u = static_cast<int>(std::lround(p.x)), v = static_cast<int>(std::lround(p.y));
    if (u < 0 || v < 0 || u >= b.mask.cols || v >= b.mask.rows) continue;
    if (distance_to_invalid.at<float>(v, u) <= 0.75f * ka.size + 2.0f) continue;
    ++r.countable;
    for (const cv::KeyPoint& kb : fb.keypoints) {
      const double ratio = std::max(ka.size, kb.size) / std::min(ka.size, kb.size);
      if (std::hypot(kb.pt.x - p.x, kb.pt.y - p.y) <= 2.0 && ratio < 1.5) {
        ++r.repeated;
        break;
      }
    }
  }
  const std::vector<cv::DMatch> matches = Match(fa, fb);
  r.matches = matches.size();
  std::vector<double> orientation_error_deg;
  for (const cv::DMatch& m : matches) {
    const cv::KeyPoint& ka = fa.keypoints[m.queryIdx];
    const cv::KeyPoint& kb = fb.keypoints[m.trainIdx];
    const cv::Point2f p = Map(b.m_b_from_a, ka.pt);
    if (std::hypot(kb.pt.x - p.x, kb.pt.y - p.y) > 2.0) continue;
    ++r.correct;
    // Both OpenCV's SIFT and our SURF report angles that change by -angle.
    orientation_error_deg.push_back(std::abs(Wrap180(kb.angle - ka.angle + angle)));
  }
  r.median_orientation_error_deg = Median(orientation_error_deg);
  std::vector<uchar> inliers;
  r.rotation_error_deg = Wrap180(FitRotationDeg(fa, fb, matches, &inliers) + angle);
  return r;
}

TEST(Surf, RepeatabilityAndMatchingOnKinectFrameBesideSift) {
  const Frame frame = LoadPcd(test::GrabberPcd(1));
  cv::Mat rgb(frame.height, frame.width, CV_8UC3, const_cast<std::uint8_t*>(frame.rgb.data()));
  cv::Mat gray;
  cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
  const cv::Point2f centre(static_cast<float>(frame.intrinsics.cx), static_cast<float>(frame.intrinsics.cy));

  // Detector cost on a 640 x 480 frame, as CPU time of this thread (robust to a busy machine).
  std::vector<double> cpu_ms;
  Features surf_a;
  for (int rep = 0; rep < 5; ++rep) {
    timespec t0, t1;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t0);
    surf_a = Surf(gray);
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t1);
    cpu_ms.push_back((t1.tv_sec - t0.tv_sec) * 1e3 + (t1.tv_nsec - t0.tv_nsec) * 1e-6);
  }
  std::printf("SURF on %dx%d: %zu keypoints, median %.1f ms CPU (single thread)\n", gray.cols, gray.rows,
              surf_a.keypoints.size(), Median(cpu_ms));
  EXPECT_LT(Median(cpu_ms), 100.0);
  const Features sift_a = Sift(gray);

  std::printf(
      "angle | SURF kpA kpB  repeat matches correct precision ori.err rot.err | "
      "SIFT kpA kpB  repeat matches correct precision ori.err rot.err\n");
  for (double angle : {0.0, 15.0, 30.0, 45.0, 60.0}) {
    const Rotated b = Rotate(gray, centre, angle);
    const RealFigures surf = Evaluate(surf_a, Surf(b.image, b.mask), b, angle);
    const RealFigures sift = Evaluate(sift_a, Sift(b.image, b.mask), b, angle);
    std::printf(
        "%5.0f |      %4zu %4zu  %.3f  %4zu    %4d    %.3f  %5.2f %+.4f |      %4zu %4zu  "
        "%.3f  %4zu    %4d    %.3f  %5.2f %+.4f\n",
        angle, surf.keypoints_a, surf.keypoints_b, surf.repeatability(), surf.matches, surf.correct, surf.precision(),
        surf.median_orientation_error_deg, surf.rotation_error_deg, sift.keypoints_a, sift.keypoints_b,
        sift.repeatability(), sift.matches, sift.correct, sift.precision(), sift.median_orientation_error_deg,
        sift.rotation_error_deg);
    if (angle == 0.0) {
      // The same image: every keypoint is found again and matched to itself.
      EXPECT_GT(surf.repeatability(), 0.99);
      EXPECT_GT(surf.precision(), 0.99);
    }
    // Measured with the paper's defaults: repeatability 0.48-0.51 at 15-60 deg (SIFT 0.69-0.75),
    // 140-170 correct matches, rotation error below 0.03 deg. The repeatability is lost at the
    // 2 px tolerance in the coarse octaves (sampling steps 8 and 16 px: about 0.1 repeatable
    // there, 0.57 in the first octave); 0.4 leaves room for noise but not for a broken detector.
    EXPECT_GT(surf.repeatability(), 0.4) << "angle " << angle;
    EXPECT_GT(surf.correct, 80) << "angle " << angle;
    EXPECT_LT(std::abs(surf.rotation_error_deg), 0.1) << "angle " << angle;
    EXPECT_LT(surf.median_orientation_error_deg, 5.0) << "angle " << angle;
  }
}

}  // namespace
}  // namespace mdreg::eval
