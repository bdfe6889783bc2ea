// View samples: a frame seen from a new virtual camera pose (6-DoF), with occlusion, disocclusion
// and exact ground truth. Conventions and the rendering rule are in dataset/SCHEMA.md ("View
// samples"); in short:
//  - the pose moves the scene in the camera frame (x right, y down, z forward), as `rotate` does:
//    q = R (p - c) + c + t, with c = (0, 0, pivot_z_m) on the optical axis at the scene's median
//    depth and R = Ry(yaw) Rx(pitch) Rz(roll) (roll applied first, yaw last), each a right-handed
//    rotation about a camera axis: yaw about y (+z towards +x), pitch about x (+y towards +z), roll
//    about z (+x towards +y, the sense of `rotate`). The virtual camera is the inverse motion.
//  - the frame is a triangle mesh over its pixel grid, rasterised with a z-buffer (nearest wins);
//    each covered pixel stores the exact moved point and colour of one source pixel.
#pragma once
#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "mdreg/frame.hpp"
#include "mdreg/noise.hpp"

namespace mdreg {

// A view pose; values sit on the sample name's grid (0.1 deg, 1 mm) so that names are unique.
struct ViewPose {
  double yaw_deg = 0, pitch_deg = 0, roll_deg = 0;  // deg
  double tx_m = 0, ty_m = 0, tz_m = 0;              // m
  bool operator==(const ViewPose& o) const;
};
inline constexpr double kViewAngleStepDeg = 0.1;
inline constexpr double kViewTranslationStepM = 0.001;

// "view_y+10.0_p-05.0_r+00.0_tx+0.000_ty+0.000_tz+0.200"; one name per pose on the grid.
std::string ViewSampleName(const ViewPose& pose);
// Throws mdreg::Error (naming `where`) unless finite, on the grid, |yaw|, |pitch| <= 90,
// |roll| <= 180, |t| components <= 10 m.
void CheckViewPose(const ViewPose& pose, const std::string& where);
// Strict "yaw,pitch,roll,tx,ty,tz" (deg, deg, deg, m, m, m).
ViewPose ParseViewPose(const std::string& text);
// The most poses one `view` run plans (grid product + explicit + random; dataset/SCHEMA.md "Input
// limits"): checked before any pose is made, so a huge count costs nothing.
inline constexpr std::size_t kMaxViewPoses = 100000;

// Strict list "a,b,c" whose items are numbers or inclusive ranges MIN:MAX:STEP; at most
// kMaxViewPoses values.
std::vector<double> ParseValueList(const std::string& text, const std::string& flag);

Eigen::Matrix3d ViewRotation(const ViewPose& pose);  // Ry(yaw) Rx(pitch) Rz(roll)
// The scene motion of the pose about the pivot (0, 0, pivot_z_m): [R, c + t - R c].
Eigen::Matrix4d ViewTransform(const ViewPose& pose, double pivot_z_m);
// Median z of the valid points (m); throws if there is none.
double MedianDepth(const Frame& frame);

// Which poses a `view` run makes: a grid (product of the lists; a list left empty is {0} when
// any list is given), explicit poses, and seeded random poses.
struct ViewPosesOptions {
  std::vector<double> yaw_deg, pitch_deg, roll_deg, tx_m, ty_m, tz_m;
  std::vector<ViewPose> poses;
  int random_count = 0;
  double max_angle_deg = 30;       // random: rotation magnitude of R at most this (deg)
  double max_translation_m = 0.2;  // random: |t| at most this (m)
  std::uint64_t random_seed = 1;   // random: std::mt19937_64 seed
  // Drawing many random poses can take a while: asked every kViewPlanPollAttempts draws whether
  // to go on; false stops the planning, which then returns no pose.
  std::function<bool()> keep_going;
  // The poses asked for: the grid's product (saturated past kMaxViewPoses), --pose and --random.
  std::size_t Count() const;
  void Check() const;  // throws naming the bad option; also when Count() > kMaxViewPoses
};
inline constexpr long kViewPlanPollAttempts = 4096;
struct PlannedPose {
  ViewPose pose;
  std::string source;             // "grid" | "pose" | "random"
  std::uint64_t random_seed = 0;  // the --seed of a random pose
};
// Grid first (yaw outermost, tz innermost), then explicit poses, then random ones. Throws if there
// is no pose or a pose repeats; empty only when keep_going said stop.
std::vector<PlannedPose> PlanViewPoses(const ViewPosesOptions& options);

struct RenderViewOptions {
  // Neighbouring source pixels are one surface when their depths differ by at most this x z.
  double max_edge_jump = 0.03;
  // A triangle longer than this in the view (px) is not drawn: a depth edge the jump test missed.
  // It bounds how far a pixel's stored point projects from the pixel centre (max_triangle_px /
  // sqrt(3)). Measured on the milk frame at yaw 30, pitch -20, tz -0.2: 3 px leaves 4179 pinholes
  // (empty pixels with >= 6 of 8 neighbours drawn), 5 px 516, 8 px 100, unlimited 56 (A's own holes).
  double max_triangle_px = 8.0;
  // Points nearer than this to the virtual camera (or behind it) are not drawn (m).
  double near_m = 0.1;
  void Check() const;
};

struct RenderedView {
  Frame frame;                           // moved points, NaN where nothing is seen
  std::vector<std::uint8_t> image_mask;  // 1 where a point was drawn
  std::vector<float> depth;              // the z-buffer (surface depth at pixel centres), +inf empty
  std::vector<std::int32_t> source;      // index of the source pixel each pixel holds, -1 empty
  std::size_t triangles = 0;             // drawn: one surface, front-facing, at most max_triangle_px long
  std::size_t isolated_points = 0;       // points in no triangle, splatted to their nearest pixel
  double seconds = 0;
};

// Renders `frame` (intrinsics K) moved by T_view_from_frame into a camera with the same K.
RenderedView RenderView(const Frame& frame, const Eigen::Matrix4d& T_view_from_frame, const RenderViewOptions& options);

// Fraction of a's valid pixels visible in the view: the moved point lands in the image on the
// drawn surface (|z - depth| <= max_edge_jump x depth at its nearest pixel).
double ViewOverlap(const Frame& a, const Eigen::Matrix4d& T_view_from_a, const RenderedView& view,
                   const RenderViewOptions& options);

// One view sample of a scene (schema: dataset/SCHEMA.md, "View samples"). A synthesized B was made
// from A, so A itself is rendered (moved by T_view) and, with add_noise, one Kinect observation's
// noise is synthesised in the virtual view at the new depths (seed SeedFor(noise.random_seed,
// "scene/name")). A captured B is a real observation: B is rendered (moved by T_view) with its own
// sensor noise and nothing is added. T_sample_from_a = T_view * T_b_from_a either way.
struct SceneRecord;
struct SampleRecord;
struct ViewSampleOptions {
  RenderViewOptions render;
  bool add_noise = true;
  KinectNoiseOptions noise;
  void Check() const;
};
SampleRecord MakeViewSample(const SceneRecord& scene, const PlannedPose& pose, double pivot_z_m,
                            const ViewSampleOptions& options);

// A deterministic 64-bit seed from a base seed and a name (FNV-1a, then splitmix64).
std::uint64_t SeedFor(std::uint64_t base, const std::string& name);

}  // namespace mdreg
