// The synthesized noise matches the Kinect v1 model it claims.
#include <gtest/gtest.h>

#include <cmath>

#include "mdreg/error.hpp"
#include "mdreg/noise.hpp"

namespace mdreg {
namespace {

Frame Plane(double z) {
  Intrinsics k;
  Frame f = Frame::Allocate(640, 480, k);
  for (int v = 0; v < f.height; ++v)
    for (int u = 0; u < f.width; ++u) {
      float* p = f.Point(u, v);
      p[0] = static_cast<float>((u - k.cx) * z / k.fx);
      p[1] = static_cast<float>((v - k.cy) * z / k.fy);
      p[2] = static_cast<float>(z);
      f.Color(u, v)[0] = f.Color(u, v)[1] = f.Color(u, v)[2] = static_cast<std::uint8_t>((u * 7 + v * 3) % 256);
    }
  return f;
}

double MeasuredSigma(const Frame& a, const Frame& b) {
  double sum = 0, sq = 0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < a.Pixels(); ++i) {
    if (!a.IsValid(i) || !b.IsValid(i)) continue;
    const double d = b.xyz[3 * i + 2] - a.xyz[3 * i + 2];
    sum += d;
    sq += d * d;
    ++n;
  }
  const double mean = sum / n;
  return std::sqrt(sq / n - mean * mean);
}

TEST(Noise, AxialSigmaMatchesTheModelAt1And2Metres) {
  KinectNoiseOptions o;
  o.random_seed = 7;
  for (double z : {1.0, 2.0}) {
    const Frame a = Plane(z);
    const Frame b = SynthesizeKinectB(a, o);
    const double expected = o.SigmaZ(z);
    const double measured = MeasuredSigma(a, b);
    EXPECT_NEAR(measured, expected, 0.1 * expected) << "at " << z << " m";
  }
  EXPECT_NEAR(o.SigmaZ(1.0), 0.0012 + 0.0019 * 0.36, 1e-12);
}

TEST(Noise, PointsStayOnTheirRaysAndDepthIsQuantised) {
  KinectNoiseOptions o;
  const Frame a = Plane(1.5);
  const Frame b = SynthesizeKinectB(a, o);
  for (std::size_t i = 0; i < a.Pixels(); i += 97) {
    if (!b.IsValid(i)) continue;
    const float* p = &a.xyz[3 * i];
    const float* q = &b.xyz[3 * i];
    EXPECT_NEAR(q[0] / q[2], p[0] / p[2], 1e-6);
    EXPECT_NEAR(q[1] / q[2], p[1] / p[2], 1e-6);
    EXPECT_NEAR(q[2] * 1000.0, std::round(q[2] * 1000.0), 1e-3);
  }
}

TEST(Noise, DropsPixelsAtDepthDiscontinuities) {
  KinectNoiseOptions o;
  o.dropout_random = 0;
  o.dropout_at_edge = 1.0;
  Frame a = Plane(1.0);
  for (int v = 0; v < a.height; ++v)  // a step to 2 m in the right half
    for (int u = a.width / 2; u < a.width; ++u) {
      float* p = a.Point(u, v);
      p[0] *= 2;
      p[1] *= 2;
      p[2] *= 2;
    }
  NoiseReport r;
  const Frame b = SynthesizeKinectB(a, o, &r);
  EXPECT_EQ(r.dropped_random, 0u);
  EXPECT_EQ(r.dropped_edge, 2u * a.height);  // both columns of the step, no more
  EXPECT_FALSE(b.IsValid(b.Index(a.width / 2, 100)));
  EXPECT_FALSE(b.IsValid(b.Index(a.width / 2 - 1, 100)));
  EXPECT_TRUE(b.IsValid(b.Index(a.width / 2 - 3, 100)));
}

TEST(Noise, ImageNoiseIsPresentAndSeeded) {
  KinectNoiseOptions o;
  const Frame a = Plane(1.0);
  NoiseReport r;
  const Frame b1 = SynthesizeKinectB(a, o, &r);
  const Frame b2 = SynthesizeKinectB(a, o);
  o.random_seed = 2;
  const Frame b3 = SynthesizeKinectB(a, o);
  EXPECT_NE(b1.rgb, a.rgb);
  EXPECT_GT(r.rgb_error_rms, 1.5);
  EXPECT_LT(r.rgb_error_rms, 10.0);
  EXPECT_EQ(b1.rgb, b2.rgb);
  EXPECT_EQ(0, std::memcmp(b1.xyz.data(), b2.xyz.data(), b1.xyz.size() * sizeof(float)));
  EXPECT_NE(b1.rgb, b3.rgb);
}

TEST(Noise, BadOptionsNameTheField) {
  KinectNoiseOptions o;
  o.dropout_random = 2;
  try {
    o.Check();
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("dropout_random"), std::string::npos);
  }
}

}  // namespace
}  // namespace mdreg
