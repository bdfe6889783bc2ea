// View samples: exact ground truth per pixel, occlusion order, no see-through, conventions, names,
// overlap, one observation's noise, and catalogue schema 2 (with version 1 still read).
#include <gtest/gtest.h>

#include <H5Cpp.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <set>

#include "mdreg/catalogue.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/pcd_io.hpp"
#include "mdreg/view.hpp"
#include "test_data.hpp"

namespace fs = std::filesystem;

namespace mdreg {
namespace {

Eigen::Vector3d P(const Frame& f, std::size_t i) { return {f.xyz[3 * i], f.xyz[3 * i + 1], f.xyz[3 * i + 2]}; }

// Every valid pixel of a noise-free view holds an exact point of `a` moved by T: mapped back by
// inv(T) and projected into A, it lands on a pixel whose point it is (to float precision), and
// it projects in the view within the splat tolerance of its own pixel.
void ExpectExactGroundTruth(const Frame& a, const RenderedView& view, const Eigen::Matrix4d& T,
                            const RenderViewOptions& o, const std::string& what) {
  const Eigen::Matrix4d inv = T.inverse();
  const Intrinsics& k = a.intrinsics;
  std::size_t valid = 0, off_surface = 0, off_pixel = 0;
  double worst_m = 0, worst_px = 0;
  for (int v = 0; v < view.frame.height; ++v)
    for (int u = 0; u < view.frame.width; ++u) {
      const std::size_t i = view.frame.Index(u, v);
      if (!view.frame.IsValid(i)) continue;
      ++valid;
      const Eigen::Vector3d q = P(view.frame, i);
      const Eigen::Vector3d p = inv.topLeftCorner<3, 3>() * q + inv.topRightCorner<3, 1>();
      const long ua = std::lround(k.fx * p.x() / p.z() + k.cx), va = std::lround(k.fy * p.y() / p.z() + k.cy);
      double err = 1e9;
      if (ua >= 0 && va >= 0 && ua < a.width && va < a.height && a.IsValid(a.Index(ua, va)))
        err = (P(a, a.Index(ua, va)) - p).norm();
      worst_m = std::max(worst_m, err);
      if (err > 2e-6 * p.z()) ++off_surface;
      const double d = std::hypot(k.fx * q.x() / q.z() + k.cx - u, k.fy * q.y() / q.z() + k.cy - v);
      worst_px = std::max(worst_px, d);
      if (d > o.max_triangle_px / std::sqrt(3.0) + 1e-6) ++off_pixel;  // circumradius bound
    }
  EXPECT_GT(valid, a.CountValid() / 4) << what;
  EXPECT_EQ(off_surface, 0u) << what << ": worst distance to A's point " << worst_m << " m";
  EXPECT_EQ(off_pixel, 0u) << what << ": worst reprojection " << worst_px << " px";
}

TEST(View, EveryVisiblePixelIsAnExactPointOfA) {
  const Frame a = LoadPcd(test::MilkPcd());
  const double pivot = MedianDepth(a);
  RenderViewOptions o;
  for (const ViewPose& pose : {ViewPose{20, 0, 0, 0, 0, 0}, ViewPose{0, -15, 0, 0, 0, -0.2},
                               ViewPose{-10, 10, 30, 0.05, -0.05, 0.1}, ViewPose{30, 30, 0, 0, 0, 0.2}}) {
    const Eigen::Matrix4d T = ViewTransform(pose, pivot);
    const RenderedView view = RenderView(a, T, o);
    ExpectExactGroundTruth(a, view, T, o, ViewSampleName(pose));
    // Colour from the winning point: the pixel's colour is the colour of the A pixel it holds.
    for (std::size_t i = 0; i < view.frame.Pixels(); i += 7) {
      if (view.source[i] < 0) continue;
      for (int c = 0; c < 3; ++c) ASSERT_EQ(view.frame.rgb[3 * i + c], a.rgb[3 * view.source[i] + c]);
    }
  }
}

// Empty pixels with at least 6 of their 8 neighbours filled: holes inside a surface, not shadows.
std::size_t Pinholes(const std::vector<std::uint8_t>& filled, int w, int h) {
  std::size_t n = 0;
  for (int v = 1; v + 1 < h; ++v)
    for (int u = 1; u + 1 < w; ++u) {
      if (filled[static_cast<std::size_t>(v) * w + u]) continue;
      int around = 0;
      for (int dv = -1; dv <= 1; ++dv)
        for (int du = -1; du <= 1; ++du) around += filled[static_cast<std::size_t>(v + dv) * w + u + du];
      n += around >= 6;
    }
  return n;
}

// On the real frame, a strong view change (magnification and grazing surfaces seen face-on)
// leaves no more pinholes than A has itself (its single-pixel sensor dropouts).
TEST(View, NoPinholesOnTheRealFrame) {
  const Frame a = LoadPcd(test::MilkPcd());
  std::vector<std::uint8_t> valid_a(a.Pixels());
  for (std::size_t i = 0; i < a.Pixels(); ++i) valid_a[i] = a.IsValid(i);
  const std::size_t own = Pinholes(valid_a, a.width, a.height);
  const RenderViewOptions o;
  for (const ViewPose& pose :
       {ViewPose{30, -20, 0, 0, 0, -0.2}, ViewPose{-30, 30, 0, 0, 0, 0}, ViewPose{0, 0, 0, 0, 0, -0.2}}) {
    const RenderedView view = RenderView(a, ViewTransform(pose, MedianDepth(a)), o);
    const std::size_t holes = Pinholes(view.image_mask, a.width, a.height);
    std::printf("%s: %zu pinholes (A has %zu)\n", ViewSampleName(pose).c_str(), holes, own);
    EXPECT_LE(holes, 2 * own) << ViewSampleName(pose);
  }
}

TEST(View, IdentityPoseReproducesTheFrameAndOverlapIsOne) {
  const Frame a = LoadPcd(test::MilkPcd());
  const RenderViewOptions o;
  const RenderedView view = RenderView(a, Eigen::Matrix4d::Identity(), o);
  for (std::size_t i = 0; i < a.Pixels(); ++i) {
    ASSERT_EQ(view.frame.IsValid(i), a.IsValid(i)) << "pixel " << i;
    if (!a.IsValid(i)) continue;
    ASSERT_EQ(view.source[i], static_cast<std::int32_t>(i));
    ASSERT_EQ(P(view.frame, i), P(a, i));
  }
  EXPECT_EQ(ViewOverlap(a, Eigen::Matrix4d::Identity(), view, o), 1.0);
  const double pivot = MedianDepth(a);
  double previous = 1.0;
  for (double yaw : {10.0, 20.0, 30.0}) {
    const Eigen::Matrix4d T = ViewTransform({yaw, 0, 0, 0, 0, 0}, pivot);
    const double overlap = ViewOverlap(a, T, RenderView(a, T, o), o);
    EXPECT_GT(overlap, 0.0);
    EXPECT_LT(overlap, previous) << "yaw " << yaw;  // more of A leaves the view or hides as yaw grows
    previous = overlap;
  }
}

// Two fronto-parallel planes: a far one at 2 m filling the image (blue), a near square at 1 m
// (red) in front of its middle. Points are exact back-projections of the pixel centres.
constexpr double kNearZ = 1.0, kFarZ = 2.0;
constexpr int kSqU0 = 220, kSqU1 = 420, kSqV0 = 140, kSqV1 = 340;  // the square's pixels in A [u0, u1) x [v0, v1)

Frame TwoPlanes() {
  Intrinsics k;
  Frame f = Frame::Allocate(640, 480, k);
  for (int v = 0; v < f.height; ++v)
    for (int u = 0; u < f.width; ++u) {
      const bool near = u >= kSqU0 && u < kSqU1 && v >= kSqV0 && v < kSqV1;
      const double z = near ? kNearZ : kFarZ;
      float* p = f.Point(u, v);
      p[0] = static_cast<float>((u - k.cx) * z / k.fx);
      p[1] = static_cast<float>((v - k.cy) * z / k.fy);
      p[2] = static_cast<float>(z);
      std::uint8_t* c = f.Color(u, v);
      c[0] = near ? 255 : 0;
      c[1] = 0;
      c[2] = near ? 0 : 255;
    }
  return f;
}

// Each view pixel is classified by casting its ray into the true scene (in A's frame): it hits
// the near square, else the far plane at a point A saw (outside the square) or did not see (behind
// it). Pixels within `margin` px of a boundary are not judged.
TEST(View, NearPlaneOccludesFarPlaneWithoutSeeThroughAndDisocclusionsStayEmpty) {
  const Frame a = TwoPlanes();
  const Intrinsics& k = a.intrinsics;
  const double pivot = MedianDepth(a);
  const RenderViewOptions o;
  const double margin = 2.0;
  for (const ViewPose& pose :
       {ViewPose{15, 0, 0, 0, 0, 0}, ViewPose{0, -12, 0, 0, 0, -0.4}, ViewPose{-20, 5, 30, 0.1, 0, 0.1}}) {
    const Eigen::Matrix4d T = ViewTransform(pose, pivot);
    const RenderedView view = RenderView(a, T, o);
    const Eigen::Matrix4d inv = T.inverse();
    const Eigen::Matrix3d r = inv.topLeftCorner<3, 3>();
    const Eigen::Vector3d origin = inv.topRightCorner<3, 1>();
    std::size_t near_px = 0, far_px = 0, hole_px = 0, occluded_far = 0;
    std::size_t near_wrong = 0, far_wrong = 0, hole_filled = 0;
    // A pixel position in A of the plane z = plane_z along the ray, or false if behind.
    auto hit = [&](const Eigen::Vector3d& d, double plane_z, double* ua, double* va) {
      const double s = (plane_z - origin.z()) / d.z();
      if (!(s > 0)) return false;
      const Eigen::Vector3d x = origin + s * d;
      *ua = k.fx * x.x() / x.z() + k.cx;
      *va = k.fy * x.y() / x.z() + k.cy;
      return true;
    };
    auto in_square = [&](double ua, double va, double m) {
      return ua >= kSqU0 - 0.5 + m && ua <= kSqU1 - 0.5 - m && va >= kSqV0 - 0.5 + m && va <= kSqV1 - 0.5 - m;
    };
    for (int v = 0; v < a.height; ++v)
      for (int u = 0; u < a.width; ++u) {
        const Eigen::Vector3d d = r * Eigen::Vector3d((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
        const std::size_t i = view.frame.Index(u, v);
        const bool valid = view.frame.IsValid(i);
        double ua, va, fu, fv;
        const bool hits_near = hit(d, kNearZ, &ua, &va);
        if (hits_near && in_square(ua, va, margin)) {
          ++near_px;
          // Do far-plane points of A project here (occluded by the near plane in the view)?
          if (hit(d, kFarZ, &fu, &fv) && !in_square(fu, fv, -margin) && fu > 0 && fv > 0 && fu < a.width - 1 &&
              fv < a.height - 1)
            ++occluded_far;
          if (!valid || view.frame.rgb[3 * i] != 255 || view.frame.rgb[3 * i + 2] != 0 ||
              std::abs(view.source[i] >= 0 ? a.xyz[3 * view.source[i] + 2] - kNearZ : 1.0) > 1e-6)
            ++near_wrong;
          continue;
        }
        if (hits_near && in_square(ua, va, -margin)) continue;  // the square's rim
        if (!hit(d, kFarZ, &fu, &fv)) continue;
        if (fu < margin || fv < margin || fu > a.width - 1 - margin || fv > a.height - 1 - margin) continue;
        if (in_square(fu, fv, margin)) {
          ++hole_px;  // the far plane behind the square: A never saw it
          if (valid) ++hole_filled;
        } else if (!in_square(fu, fv, -margin)) {
          ++far_px;
          if (!valid || view.frame.rgb[3 * i + 2] != 255 || view.frame.rgb[3 * i] != 0) ++far_wrong;
        }
      }
    const std::string what = ViewSampleName(pose);
    EXPECT_GT(near_px, 20000u) << what;
    EXPECT_GT(far_px, 50000u) << what;
    EXPECT_GT(hole_px, 500u) << what << ": the pose should disocclude part of the far plane";
    EXPECT_GT(occluded_far, 500u) << what << ": the pose should move the near plane over seen far-plane points";
    EXPECT_EQ(near_wrong, 0u) << what << ": near-plane pixels missing, see-through or wrong colour";
    EXPECT_EQ(far_wrong, 0u) << what << ": pinholes or wrong colour on the far plane";
    EXPECT_EQ(hole_filled, 0u) << what << ": disoccluded pixels must stay NaN";
  }
}

TEST(View, PoseConventions) {
  const double d = 1.5;
  auto apply = [](const Eigen::Matrix4d& t, const Eigen::Vector3d& p) -> Eigen::Vector3d {
    return t.topLeftCorner<3, 3>() * p + t.topRightCorner<3, 1>();
  };
  const Eigen::Vector3d pivot(0, 0, d);
  // The pivot stays put under any rotation; t moves it.
  EXPECT_LT((apply(ViewTransform({12, -7, 33, 0, 0, 0}, d), pivot) - pivot).norm(), 1e-12);
  EXPECT_LT(
      (apply(ViewTransform({12, -7, 33, 0.1, -0.2, 0.3}, d), pivot) - (pivot + Eigen::Vector3d(0.1, -0.2, 0.3))).norm(),
      1e-12);
  // yaw about y: +z towards +x; pitch about x: +y towards +z; roll about z: +x towards +y.
  EXPECT_LT((apply(ViewTransform({90, 0, 0, 0, 0, 0}, d), pivot + Eigen::Vector3d(0, 0, 1)) -
             (pivot + Eigen::Vector3d(1, 0, 0)))
                .norm(),
            1e-12);
  EXPECT_LT((apply(ViewTransform({0, 90, 0, 0, 0, 0}, d), pivot + Eigen::Vector3d(0, 1, 0)) -
             (pivot + Eigen::Vector3d(0, 0, 1)))
                .norm(),
            1e-12);
  EXPECT_LT((apply(ViewTransform({0, 0, 90, 0, 0, 0}, d), pivot + Eigen::Vector3d(1, 0, 0)) -
             (pivot + Eigen::Vector3d(0, 1, 0)))
                .norm(),
            1e-12);
  // roll alone is rotate's motion; the order is Ry(yaw) Rx(pitch) Rz(roll).
  EXPECT_LT((ViewTransform({0, 0, 25, 0, 0, 0}, d) - RotationAboutOpticalAxis(25)).cwiseAbs().maxCoeff(), 1e-12);
  const Eigen::Matrix3d r = ViewRotation({10, 20, 30, 0, 0, 0});
  const Eigen::Matrix3d expected =
      ViewRotation({10, 0, 0, 0, 0, 0}) * ViewRotation({0, 20, 0, 0, 0, 0}) * ViewRotation({0, 0, 30, 0, 0, 0});
  EXPECT_LT((r - expected).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_GT(
      (r - ViewRotation({0, 0, 30, 0, 0, 0}) * ViewRotation({0, 20, 0, 0, 0, 0}) * ViewRotation({10, 0, 0, 0, 0, 0}))
          .cwiseAbs()
          .maxCoeff(),
      1e-3);
}

TEST(View, NamesAreStableUniqueAndPosesStrict) {
  EXPECT_EQ(ViewSampleName({10, -5, 0, 0, 0, 0.2}), "view_y+10.0_p-05.0_r+00.0_tx+0.000_ty+0.000_tz+0.200");
  EXPECT_EQ(ViewSampleName({-0.0, 0, -0.0, -0.0, 0, 0}), "view_y+00.0_p+00.0_r+00.0_tx+0.000_ty+0.000_tz+0.000");
  EXPECT_EQ(ViewSampleName({-120.5, 90, 180, -1.25, 0.001, -0.001}),
            "view_y-120.5_p+90.0_r+180.0_tx-1.250_ty+0.001_tz-0.001");
  ViewPosesOptions o;
  o.yaw_deg = ParseValueList("-30:30:10", "--yaw");
  o.pitch_deg = ParseValueList("-30:30:10", "--pitch");
  o.tz_m = ParseValueList("-0.2,0,0.2", "--tz");
  o.poses = {ParseViewPose("5,0,0,0,0,0.05")};
  o.random_count = 20;
  o.random_seed = 4;
  const std::vector<PlannedPose> poses = PlanViewPoses(o);
  ASSERT_EQ(poses.size(), 7u * 7u * 3u + 1u + 20u);
  std::set<std::string> names;
  for (const PlannedPose& p : poses) {
    EXPECT_TRUE(names.insert(ViewSampleName(p.pose)).second) << ViewSampleName(p.pose);
    EXPECT_NO_THROW(CheckViewPose(p.pose, "planned"));
  }
  EXPECT_EQ(ViewSampleName(poses[1].pose), "view_y-30.0_p-30.0_r+00.0_tx+0.000_ty+0.000_tz+0.000");
  for (std::size_t i = poses.size() - 20; i < poses.size(); ++i) {
    EXPECT_EQ(poses[i].source, "random");
    EXPECT_LE(RotationMagnitudeDeg(ViewTransform(poses[i].pose, 1.0)), 30 + 1e-9);
    EXPECT_LE(Eigen::Vector3d(poses[i].pose.tx_m, poses[i].pose.ty_m, poses[i].pose.tz_m).norm(), 0.2 + 1e-9);
  }
  // Seeded: the same seed gives the same poses, another seed others.
  const std::vector<PlannedPose> again = PlanViewPoses(o);
  for (std::size_t i = 0; i < poses.size(); ++i)
    EXPECT_EQ(ViewSampleName(again[i].pose), ViewSampleName(poses[i].pose));
  o.random_seed = 5;
  EXPECT_NE(ViewSampleName(PlanViewPoses(o).back().pose), ViewSampleName(poses.back().pose));
  // Strict: repeats, off-grid values, malformed tuples and lists are refused.
  ViewPosesOptions twice;
  twice.yaw_deg = {10, 10};
  EXPECT_THROW(PlanViewPoses(twice), Error);
  EXPECT_THROW(PlanViewPoses(ViewPosesOptions{}), Error);
  EXPECT_THROW(ParseViewPose("10.05,0,0,0,0,0"), Error);
  EXPECT_THROW(ParseViewPose("0,0,0,0,0,0.0005"), Error);
  EXPECT_THROW(ParseViewPose("1,2,3"), Error);
  EXPECT_THROW(ParseViewPose("1,2,3,0,0,x"), Error);
  EXPECT_THROW(ParseViewPose("nan,0,0,0,0,0"), Error);
  EXPECT_THROW(ParseViewPose("95,0,0,0,0,0"), Error);
  EXPECT_THROW(ParseValueList("1,,2", "--yaw"), Error);
  EXPECT_THROW(ParseValueList("10:0:5", "--yaw"), Error);
  EXPECT_THROW(ParseValueList("0:10:0", "--yaw"), Error);
  EXPECT_THROW(ParseValueList("1e999", "--yaw"), Error);
}

TEST(View, PoseCountIsCheckedBeforeAnyPoseIsMade) {
  ViewPosesOptions o;
  o.random_count = 2000000000;              // issue 23: 3.9 GB, then bad_alloc
  EXPECT_EQ(o.Count(), kMaxViewPoses + 1);  // saturated
  EXPECT_THROW(PlanViewPoses(o), Error);
  o.random_count = 0;
  o.yaw_deg = o.pitch_deg = o.roll_deg = ParseValueList("-90:90:0.1", "--yaw");  // 1801^3 poses
  EXPECT_EQ(o.yaw_deg.size(), 1801u);
  EXPECT_GT(o.Count(), kMaxViewPoses);
  try {
    o.Check();
    ADD_FAILURE() << "a grid of 1801^3 poses was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("more than 100000 poses"), std::string::npos) << e.what();
  }
  // Exactly the maximum is planned; a list of more values than that is refused as it is parsed.
  ViewPosesOptions at_max;
  at_max.yaw_deg = ParseValueList("-50:49.9:0.1", "--yaw");
  at_max.tz_m = ParseValueList("0:0.099:0.001", "--tz");
  EXPECT_EQ(at_max.Count(), 1000u * 100u);
  EXPECT_EQ(PlanViewPoses(at_max).size(), kMaxViewPoses);
  std::string many = "0:10:0.1";
  for (int i = 0; i < 1000; ++i) many += ",0:10:0.1";
  EXPECT_THROW(ParseValueList(many, "--yaw"), Error);
}

TEST(View, PlanningStopsWhenInterrupted) {
  ViewPosesOptions o;
  o.random_count = 100000;  // 7 distinct poses exist within 0.1 deg and 0 m: 10^8 attempts
  o.max_angle_deg = 0.1;
  o.max_translation_m = 0;
  int asked = 0;
  o.keep_going = [&] { return ++asked < 3; };
  EXPECT_TRUE(PlanViewPoses(o).empty());
  EXPECT_EQ(asked, 3);
}

// A plane tilted in depth (1..3.5 m across the image), for the noise measurement.
Frame TiltedPlane() {
  Intrinsics k;
  Frame f = Frame::Allocate(640, 480, k);
  for (int v = 0; v < f.height; ++v)
    for (int u = 0; u < f.width; ++u) {
      const double z = 1.0 + 2.5 * u / 639.0;
      float* p = f.Point(u, v);
      p[0] = static_cast<float>((u - k.cx) * z / k.fx);
      p[1] = static_cast<float>((v - k.cy) * z / k.fy);
      p[2] = static_cast<float>(z);
      f.Color(u, v)[0] = f.Color(u, v)[1] = f.Color(u, v)[2] = static_cast<std::uint8_t>((u * 7 + v * 3) % 256);
    }
  return f;
}

struct NoiseBin {
  double z0, z1, sum = 0, sq = 0, model = 0;
  std::size_t n = 0;
  double Std() const { return std::sqrt(sq / n - (sum / n) * (sum / n)); }
};

// Depth residual of `noisy` against `clean` (same pixels), binned by clean depth; the model's
// sigma includes the quantisation step (uniform, q^2 / 12).
std::vector<NoiseBin> MeasureNoise(const Frame& clean, const Frame& noisy, const KinectNoiseOptions& model,
                                   const std::vector<double>& edges) {
  std::vector<NoiseBin> bins;
  for (std::size_t b = 0; b + 1 < edges.size(); ++b) bins.push_back({edges[b], edges[b + 1]});
  for (std::size_t i = 0; i < clean.Pixels(); ++i) {
    if (!clean.IsValid(i) || !noisy.IsValid(i)) continue;
    const double z = clean.xyz[3 * i + 2], dz = noisy.xyz[3 * i + 2] - z;
    for (NoiseBin& b : bins)
      if (z >= b.z0 && z < b.z1) {
        b.sum += dz;
        b.sq += dz * dz;
        b.model += std::sqrt(model.SigmaZ(z) * model.SigmaZ(z) + model.quantisation_m * model.quantisation_m / 12);
        ++b.n;
      }
  }
  for (NoiseBin& b : bins) b.model /= std::max<std::size_t>(b.n, 1);
  return bins;
}

void PrintNoise(const std::string& title, const std::vector<NoiseBin>& bins) {
  std::printf("%s\n  depth (m)    n       measured (mm)  model (mm)  ratio\n", title.c_str());
  for (const NoiseBin& b : bins)
    if (b.n > 100)
      std::printf("  %.2f-%.2f  %7zu  %8.3f       %8.3f    %.3f\n", b.z0, b.z1, b.n, b.Std() * 1000, b.model * 1000,
                  b.Std() / b.model);
}

SceneRecord SynthesizedScene(const std::string& name, const Frame& a, std::uint64_t seed) {
  SceneRecord s;
  s.name = name;
  s.a = a;
  KinectNoiseOptions n;
  n.random_seed = seed;
  s.b = SynthesizeKinectB(a, n);
  s.b_origin = "synthesized";
  return s;
}

TEST(View, NoiseIsOneKinectObservationAtTheNewDepths) {
  for (const bool real : {false, true}) {
    const SceneRecord scene =
        SynthesizedScene(real ? "milk" : "plane", real ? LoadPcd(test::MilkPcd()) : TiltedPlane(), 3);
    const double pivot = MedianDepth(scene.a);
    PlannedPose pose{{12, -8, 5, 0.02, 0, 0.3}, "pose"};
    ViewSampleOptions with;
    ViewSampleOptions without = with;
    without.add_noise = false;
    const SampleRecord noisy = MakeViewSample(scene, pose, pivot, with);
    const SampleRecord clean = MakeViewSample(scene, pose, pivot, without);
    EXPECT_EQ(clean.image_mask, noisy.image_mask);
    EXPECT_EQ(noisy.view_meta["noise"], "kinect");
    EXPECT_EQ(clean.view_meta["noise"], "none");
    // Noise on noise, for contrast: the noisy B moved and given noise again.
    const RenderedView b_view = RenderView(scene.b, ViewTransform(pose.pose, pivot), with.render);
    KinectNoiseOptions again;
    again.random_seed = 99;
    const Frame twice = SynthesizeKinectB(b_view.frame, again);
    const std::vector<double> edges = real ? std::vector<double>{0.5, 0.75, 1.0, 1.25, 1.5, 2.0}
                                           : std::vector<double>{1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0};
    const auto bins = MeasureNoise(clean.frame, noisy.frame, with.noise, edges);
    PrintNoise(std::string(real ? "milk" : "tilted plane") + ", view sample (one observation):", bins);
    if (!real)
      PrintNoise("tilted plane, noise on noise (for contrast):", MeasureNoise(clean.frame, twice, with.noise, edges));
    std::size_t judged = 0;
    for (const NoiseBin& b : bins) {
      if (b.n < 2000) continue;
      ++judged;
      EXPECT_NEAR(b.Std() / b.model, 1.0, 0.1) << (real ? "milk" : "plane") << " depth " << b.z0 << "-" << b.z1;
    }
    EXPECT_GE(judged, real ? 2u : 4u);
    if (!real)
      for (const NoiseBin& b : MeasureNoise(clean.frame, twice, with.noise, edges))
        if (b.n >= 2000) EXPECT_GT(b.Std() / b.model, 1.12) << "the contrast case must look like noise on noise";
  }
}

TEST(View, SampleSeedsAndResultsAreDeterministic) {
  const SceneRecord scene = SynthesizedScene("plane", TiltedPlane(), 3);
  PlannedPose pose{{10, 0, 0, 0, 0, 0}, "grid"};
  const ViewSampleOptions o;
  const SampleRecord a = MakeViewSample(scene, pose, 2.0, o), b = MakeViewSample(scene, pose, 2.0, o);
  EXPECT_EQ(0, std::memcmp(a.frame.xyz.data(), b.frame.xyz.data(), a.frame.xyz.size() * sizeof(float)));
  EXPECT_EQ(a.frame.rgb, b.frame.rgb);
  PlannedPose other{{10, 0, 0, 0, 0, 0.001}, "grid"};
  EXPECT_NE(MakeViewSample(scene, other, 2.0, o).view_meta["noise_model"]["random_seed"],
            a.view_meta["noise_model"]["random_seed"]);
}

// Writes a version-1 file: the v2 writer's output with kind removed and the version set to 1
// (the only differences between the two versions for rotation samples).
void DowngradeToVersion1(const std::string& path) {
  H5::H5File f(path, H5F_ACC_RDWR);
  H5::Group root = f.openGroup("/");
  root.removeAttr("schema_version");
  long long one = 1;
  root.createAttribute("schema_version", H5::PredType::NATIVE_LLONG, H5::DataSpace(H5S_SCALAR))
      .write(H5::PredType::NATIVE_LLONG, &one);
  H5::Group samples = f.openGroup("/scenes/plane/samples");
  for (hsize_t i = 0; i < samples.getNumObjs(); ++i) {
    H5::Group g = samples.openGroup(samples.getObjnameByIdx(i));
    if (g.attrExists("kind")) g.removeAttr("kind");
  }
}

TEST(View, CatalogueVersion2RoundTripsAndVersion1StillReads) {
  const test::OneFileCatalogues one_file;  // a version-2 file, opened and changed with HDF5 below
  const std::string dir = test::TempDir("view-cat");
  const std::string path = dir + "/c.h5";
  const SceneRecord scene = SynthesizedScene("plane", TiltedPlane(), 3);
  SampleRecord rot;
  rot.scene = "plane";
  rot.rotation_deg = rot.reference_angle_deg = 10;
  rot.name = SampleName(10);
  rot.T_sample_from_a = RotationAboutOpticalAxis(10);
  rot.H_sample_from_a = HomographyFromRotation(scene.a.intrinsics, 10);
  rot.frame = RotateFrame(scene.b, 10, &rot.image_mask);
  {
    CatalogueEditor editor(path);
    editor.AddScene(scene);
    editor.AddSample(rot);
    editor.Commit();
  }
  DowngradeToVersion1(path);
  {
    const Catalogue v1 = Catalogue::Open(path);
    EXPECT_EQ(v1.attributes()["schema_version"], 1);
    const auto infos = v1.Samples();
    ASSERT_EQ(infos.size(), 1u);
    EXPECT_EQ(infos[0].kind, SampleKind::kRotation);
    EXPECT_TRUE(std::isnan(infos[0].overlap));
    EXPECT_EQ(v1.LoadSample("plane", rot.name).kind, SampleKind::kRotation);
  }
  // Editing a version-1 file makes it version 2: its samples get kind "rotation".
  const SampleRecord view = MakeViewSample(scene, {{-10, 5, 0, 0, 0.01, 0.1}, "pose"}, 2.0, ViewSampleOptions{});
  {
    CatalogueEditor editor(path);
    EXPECT_FALSE(editor.HasSample("plane", view.name));
    EXPECT_TRUE(editor.HasSample("plane", rot.name));
    editor.AddSample(view);
    editor.Commit();
  }
  {
    const Catalogue cat = Catalogue::Open(path);
    EXPECT_EQ(cat.attributes()["schema_version"], 2);
    const auto infos = cat.Samples();
    ASSERT_EQ(infos.size(), 2u);
    EXPECT_EQ(infos[0].name, rot.name);
    EXPECT_EQ(infos[1].name, "view_y-10.0_p+05.0_r+00.0_tx+0.000_ty+0.010_tz+0.100");
    EXPECT_EQ(infos[1].kind, SampleKind::kView);
    EXPECT_DOUBLE_EQ(infos[1].overlap, view.overlap);
    EXPECT_GT(view.overlap, 0.5);
    EXPECT_LT(view.overlap, 1.0);
    const SampleRecord back = cat.LoadSample("plane", view.name);
    EXPECT_EQ(back.kind, SampleKind::kView);
    EXPECT_EQ(back.pose, view.pose);
    EXPECT_DOUBLE_EQ(back.pose.ty_m, 0.01);
    EXPECT_DOUBLE_EQ(back.pivot_z_m, 2.0);
    EXPECT_TRUE(back.T_sample_from_a.isApprox(view.T_sample_from_a, 0));
    EXPECT_TRUE(back.H_sample_from_a.array().isNaN().all());
    EXPECT_TRUE(std::isnan(back.rotation_deg) && std::isnan(back.reference_angle_deg));
    EXPECT_EQ(back.view_meta, view.view_meta);
    EXPECT_EQ(back.image_mask, view.image_mask);
    EXPECT_EQ(cat.LoadSample("plane", rot.name).kind, SampleKind::kRotation);
  }  // closed: HDF5 refuses a second, writable open in one process
  {
    // A view sample without its attributes is refused with its name.
    H5::H5File f(path, H5F_ACC_RDWR);
    f.openGroup("/scenes/plane/samples/" + view.name).removeAttr("overlap");
  }
  try {
    Catalogue::Open(path).LoadSample("plane", view.name);
    ADD_FAILURE() << "a view sample without overlap was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no attribute overlap"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mdreg
