// Registering two RGB-D frames: every selected measure's estimate of the motion from A to B and
// the fused one (MDv+), with no ground truth anywhere. Scoring against a ground truth is its own
// step (mdreg/score.hpp); mdreg-eval is Register then Score.
//
//   mdreg::Registration r = mdreg::Register(a, b);           // every measure, MDv+'s pose
//   if (r.ok) use(r.T_b_from_a);  else std::cerr << r.reason;
//
// One frame against many (a sequence, a sweep): prepare A once.
//   mdreg::Registrar reg(options);
//   mdreg::PreparedModel model = reg.PrepareModel(a);
//   for (const Frame& b : frames) reg.Register(model, b);
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "mdreg/eval.hpp"
#include "mdreg/frame.hpp"
#include "mdreg/measures.hpp"
#include "mdreg/metadata.hpp"

namespace mdreg {

// What the motion is known to be. kSixDof for any two frames; kInPlane when B is A's image turned
// about the optical axis (the catalogue's rotation samples): the 2D measures then fit a
// homography, and the votes run on the in-plane angle (the 2014 report's model).
enum class MotionModel { kSixDof, kInPlane };

// Per pair: what the evaluator varies from sample to sample.
struct PairOptions {
  // Every random choice of this pair derives its seed from (run.random_seed, seed_key, measure):
  // mdreg-eval uses the sample id ("scene/sample"), so registering a catalogue sample with that
  // key repeats mdreg-eval's estimate to the bit.
  std::string seed_key = "register";
  MotionModel motion = MotionModel::kSixDof;
  // B's pixels that hold data (non-zero), height x width; empty: every pixel.
  std::vector<std::uint8_t> image_mask;
  // Also keep every mutual 3D match of each 3D descriptor (no ratio test, no best-K), which the
  // 3dmatch protocol's inlier ratio is computed over; it costs a second 3D matching, and should
  // that matching fail, the measure fails with its reason (as mdreg-eval's rows always have).
  bool mutual_matches_3d = false;
  // Also keep every mutual nearest neighbour of all keypoints of each 2D descriptor (the hpatches
  // protocol's matches); found in the same pass as the measure's own matches.
  bool mutual_matches_2d = false;
};

struct RegisterOptions {
  EvalConfig config = EvalConfig::Defaults();  // run.measures selects the measures
  // Worker threads (1..kMaxThreads); the result does not depend on it.
  int threads = 1;
  // Whose estimate is the registration's pose: a selected measure's name; empty: MDv+ when it is
  // selected, otherwise the last selected measure.
  std::string pose_from;
  PairOptions pair;
  // Refuse a frame whose points are the exact back-projection (fit residual < 0.05 px) of other
  // intrinsics than its own (more than 0.25 px apart): a PCD read with the Kinect default instead of
  // its camera's, say. mdreg-eval turns it off: a catalogue's intrinsics are checked at ingest.
  bool check_intrinsics = true;
};

constexpr double kNoValue = std::numeric_limits<double>::quiet_NaN();

// One measure's estimate: what it was given, what it kept, its iterations, its time, and its
// pose or why it has none.
struct MeasureEstimate {
  int measure_id = -1;
  std::string measure;  // SIFT ... MDv+, plugins by their names
  Modality modality = Modality::k2D;
  // The measure's headline exists: its pose (kSixDof), its in-plane angle (kInPlane).
  bool ok = false;
  std::string reason;  // why not, when !ok
  bool has_pose = false;
  Eigen::Matrix4d T_b_from_a = Eigen::Matrix4d::Constant(kNoValue);  // NaN without a pose
  Eigen::Matrix3d H_b_from_a = Eigen::Matrix3d::Constant(kNoValue);  // 2D measures, kInPlane only
  double rotation_deg = kNoValue;  // about the optical axis (the headline of kInPlane), NaN when !ok
  std::size_t keypoints_a = 0, keypoints_b = 0;
  std::size_t correspondences = 0;  // given to the estimator
  std::size_t inliers = 0;          // kept by it
  double inlier_rate = 0;
  int iterations = 0;
  double seconds = 0;
  double residual_rms = kNoValue;   // over the inliers: px (2D), m (3D)
  double inlier_spread = kNoValue;  // the inliers' RMS distance from their centroid (same unit)
  std::uint64_t random_seed = 0;    // this measure's derived seed
  // The matches the estimate was fitted from, as geometry, for scoring them against a ground
  // truth: 2D measures their pixels in A and B, 3D measures their keypoints' positions (m).
  std::vector<Eigen::Vector2f> match_px_a, match_px_b;
  std::vector<Eigen::Vector3f> match_m_a, match_m_b;
  // 3D descriptors with PairOptions::mutual_matches_3d: every mutual match (has_mutual_matches).
  bool has_mutual_matches = false;
  std::vector<Eigen::Vector3f> mutual_m_a, mutual_m_b;
  // 2D descriptors with PairOptions::mutual_matches_2d: every mutual nearest neighbour's pixels.
  bool has_mutual_matches_2d = false;
  std::vector<Eigen::Vector2f> mutual_px_a, mutual_px_b;
  Json details = Json::object();  // provenance: derived parameters, clusters, weights, timings
};

struct Registration {
  bool ok = false;
  std::string reason;
  std::string pose_from;                                             // the measure the pose is from
  Eigen::Matrix4d T_b_from_a = Eigen::Matrix4d::Constant(kNoValue);  // NaN when !ok
  std::vector<MeasureEstimate> measures;                             // the selected ones, in id order
  std::string seed_key;
  std::uint64_t random_seed = 0;  // run.random_seed
  MotionModel motion = MotionModel::kSixDof;
  Json provenance = Json::object();  // {config, plugins, seed_key, random_seed, motion, pose_from}
  double seconds = 0;                // wall time, A's preparation included when Register(a, b)
  // nullptr when `name` is not among the measures.
  const MeasureEstimate* Find(const std::string& name) const;
};

// Frame A's side, computed once: its 2D features and prepared cloud for every descriptor the
// registrar runs. Only the Registrar that made it can use it.
class PreparedModel {
 public:
  const Frame& frame() const;
  double seconds() const;  // the preparation's wall time
  struct Impl;             // eval/src/driver/register.cpp
  std::shared_ptr<const Impl> impl;
};

class Registrar {
 public:
  // Throws mdreg::Error for a bad configuration, thread count or pose_from.
  explicit Registrar(const RegisterOptions& options);
  ~Registrar();
  Registrar(const Registrar&) = delete;
  Registrar& operator=(const Registrar&) = delete;
  PreparedModel PrepareModel(const Frame& a) const;
  Registration Register(const PreparedModel& model, const Frame& b) const;  // options.pair
  Registration Register(const PreparedModel& model, const Frame& b, const PairOptions& pair) const;
  // The measures it reports, in id order.
  std::vector<std::string> Measures() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// One pair, A's side included. A and B may have different intrinsics (each projects with its own).
Registration Register(const Frame& a, const Frame& b, const RegisterOptions& options = {});

const char* ToString(MotionModel motion);  // "6dof" | "in-plane"

// The whole registration as JSON (`mdreg-eval register --json`, Registration.to_json in Python):
// numbers round-trip exactly, NaN is null, matrices are row-major nested lists; the matches'
// geometry is given by its counts only.
Json ToJson(const Registration& registration);

}  // namespace mdreg
