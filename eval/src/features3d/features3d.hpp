// The 3D half of the evaluator: FPFH, SHOT352 and SHOT1344 (PCL) on one shared keypoint set,
// reciprocal L2 matching with best-K, the MD3dR / MD3dUR input sets, and a seeded RANSAC rigid fit
// whose rotation about the optical axis is read as atan2(R10, R00).
//
// Parameters are depth-adaptive by default: voxel leaf, radii and the RANSAC threshold follow the
// model scene's depth and the Kinect noise model, and the cost is capped (points, keypoints,
// correspondences, iterations), so a far scene costs no more than a near one. The 2014 report's
// fixed values are the "report" profile. PCL types stay in the .cpp files.
//
// Every function is deterministic (same inputs, same bits) and may be called concurrently.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "estimate.hpp"
#include "mdreg/descriptor.hpp"
#include "mdreg/frame.hpp"
#include "mdreg/icp.hpp"
#include "mdreg/metadata.hpp"
#include "options.hpp"

namespace mdreg::eval {

// adaptive: the options scaled to the model scene (DeriveParameters3D); report: as they are.
enum class Profile3D { kAdaptive, kReport };
// The one keypoint detector of all 3D descriptors: SIFT on intensity, a uniform grid, or ISS.
enum class Keypoints3D { kSift, kUniform, kIss };
template <>
struct EnumNames<Profile3D> {
  static constexpr const char* kNames[] = {"adaptive", "report"};
};
template <>
struct EnumNames<Keypoints3D> {
  static constexpr const char* kNames[] = {"sift", "uniform", "iss"};
};

struct Features3DOptions {
  // adaptive: the values below scaled to the model scene (DeriveParameters3D);
  // report: the values below as they are (the 2014 run).
  Profile3D profile = Profile3D::kAdaptive;
  double leaf_size_m = 0.01;         // voxel grid
  double normal_radius_m = 0.05;     // normals (FPFH is very sensitive to it)
  double descriptor_radius_m = 0.1;  // SHOT's support; FPFH's radius is its own (features3d.fpfh)
  double reference_depth_m = 1.0;    // adaptive: the report's values hold at this median depth
  // adaptive: the leaf is at least noise_leaf_sigmas * sigma_z(median depth) ...
  double noise_leaf_sigmas = 3.0;
  // ... and grown until the model cloud has at most this many points (cost cap: ~0.5-0.7 s CPU
  // per sample for the whole 3D side at 10000; 20000 doubles it for ~0.02 deg of accuracy)
  std::size_t max_points = 10000;
  double max_depth_m = 8.0;                    // points beyond are dropped
  Keypoints3D keypoints = Keypoints3D::kSift;  // one set for every 3D descriptor
  double sift_min_scale_m = 0.005;             // report profile; adaptive: leaf / 2
  int sift_octaves = 10;
  int sift_scales_per_octave = 8;
  double sift_min_contrast = 1.5;    // on intensity 0..255
  double uniform_radius_m = 0.02;    // uniform / iss spacing (adaptive: scaled like the leaf)
  std::size_t max_keypoints = 1500;  // cost cap: an evenly spread deterministic subset is kept
  // sift finds nothing on a textureless surface although its geometry is there: below this many
  // intensity keypoints the frame falls back to uniform keypoints (recorded in Prepared3DInfo).
  std::size_t min_keypoints = 30;
  void Check() const;  // throws mdreg::Error naming the bad field
  Json ToJson() const { return FieldsToJson(*this); }
  template <class Self, class Visitor>  // each field once (options.hpp)
  static void VisitFields(Self& s, Visitor&& v) {
    v("profile", s.profile);
    v("leaf_size_m", s.leaf_size_m);
    v("normal_radius_m", s.normal_radius_m);
    v("descriptor_radius_m", s.descriptor_radius_m);
    v("reference_depth_m", s.reference_depth_m);
    v("noise_leaf_sigmas", s.noise_leaf_sigmas);
    v("max_points", s.max_points);
    v("max_depth_m", s.max_depth_m);
    v("keypoints", s.keypoints);
    v("sift_min_scale_m", s.sift_min_scale_m);
    v("sift_octaves", s.sift_octaves);
    v("sift_scales_per_octave", s.sift_scales_per_octave);
    v("sift_min_contrast", s.sift_min_contrast);
    v("uniform_radius_m", s.uniform_radius_m);
    v("max_keypoints", s.max_keypoints);
    v("min_keypoints", s.min_keypoints);
  }
};

struct Ransac3DOptions {
  double threshold_m = 0.01;  // inlier distance; adaptive profile: derived (Derived3D)
  int max_iterations = 10000;
  double confidence = 0.999;  // adaptive stop: enough samples to hit an all-inlier triple
  std::uint64_t random_seed = 1;
  int refit_rounds = 3;  // least-squares refit on the inliers / re-classify rounds
  // Optional point-to-plane ICP of the model frame onto the sample frame from the RANSAC result
  // (mdreg::PointToPlaneIcp, organized frames). Its association radii are raised to at least
  // 2 leaf (fine) and 2x that (coarse) on far, noisy scenes. Accepted when it converges with
  // fitness >= 0.3; details["icp"] records it either way.
  bool refine_icp = false;
  IcpOptions icp = DefaultIcp();
  void Check() const;
  Json ToJson() const { return FieldsToJson(*this); }
  static IcpOptions DefaultIcp();  // pixel_step 4: 0.07 s per pair, accuracy as step 2
  // random_seed is not a configuration field: the evaluator derives it per sample and measure.
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("threshold_m", s.threshold_m);
    v("max_iterations", s.max_iterations);
    v("confidence", s.confidence);
    v("refit_rounds", s.refit_rounds);
    v("refine_icp", s.refine_icp);
    v("icp", s.icp);
  }
};

// The parameters in effect for one scene, recorded with every result.
struct Derived3D {
  std::string profile;
  double median_depth_m = 0;
  double sigma_z_m = 0;        // Kinect axial noise at the median depth
  double pixel_spacing_m = 0;  // lateral size of one pixel at the median depth
  double leaf_size_m = 0;
  double normal_radius_m = 0;
  double descriptor_radius_m = 0;  // SHOT352, SHOT1344; FPFH's radius is a factor of it (fpfh.cpp)
  double sift_min_scale_m = 0;
  double uniform_radius_m = 0;
  double ransac_threshold_m = 0;
  std::size_t model_points = 0;  // model cloud size after the voxel grid
  Json ToJson() const;
};

// From the model side (scene A): median valid depth, noise sigma_z(z) (KinectSigmaZ,
// mdreg/noise.hpp). adaptive: s = median / reference_depth; leaf = max(s * leaf_size_m,
// noise_leaf_sigmas * sigma_z), grown until the model cloud has <= max_points points; radii and
// minimum scales keep the report's ratios to the leaf; ransac threshold = leaf (the report's
// 0.01 m at 0.01 m leaf). report: the option values. Throws mdreg::Error on a frame with no
// valid depth.
Derived3D DeriveParameters3D(const Frame& model, const Features3DOptions& options, const Ransac3DOptions& ransac);

class Prepared3D;  // opaque: downsampled cloud + normals, keypoints, descriptors, a frame copy

struct Prepared3DInfo {
  std::size_t points = 0;  // after the voxel grid
  std::size_t keypoints = 0;
  std::vector<int> measures;                   // descriptor types computed
  std::vector<std::size_t> valid_descriptors;  // per measure: keypoints with a finite descriptor
  Json seconds = Json::object();               // downsample, normals, keypoints, per descriptor, total
  std::string reason;                          // non-empty when the frame gave nothing usable
  std::string keypoint_detector;               // the detector actually used (sift, uniform, iss; "" if none ran)
};

// One 3D descriptor as the pipeline runs it: its measure id, its name (for timings) and itself.
struct Descriptor3DSlot {
  int measure_id = -1;
  std::string name;
  std::shared_ptr<const Descriptor3D> descriptor;
};

// Voxel grid, normals, one shared keypoint set, then every descriptor in `descriptors` (in
// parallel with TBB; results do not depend on the thread count). A frame with no valid depth
// gives an empty Prepared3D (no keypoints, reason set), never an exception; bad options throw
// mdreg::Error. A descriptor that throws or returns a malformed array does not take the others
// down: its error is kept (DescriptorError) and matching it throws that message.
std::shared_ptr<const Prepared3D> Prepare3D(const Frame& frame, const Features3DOptions& options,
                                            const Derived3D& derived, const std::vector<Descriptor3DSlot>& descriptors);
// "" when measure_id was computed without error on `prepared`.
std::string DescriptorError(const Prepared3D& prepared, int measure_id);
// The interface's view of a prepared cloud (valid while `prepared` lives).
::mdreg::Cloud3D CloudView(const Prepared3D& prepared, const Derived3D& derived);
Prepared3DInfo Info(const Prepared3D& prepared);
// Keypoint positions (m, camera frame), for tests and diagnostics.
std::vector<Eigen::Vector3f> KeypointPositions(const Prepared3D& prepared);

struct Match3DOptions {
  bool reciprocal = true;    // keep (i, j) only if each is the other's nearest neighbour
  double lowe_ratio = 0.0;   // keep if d1 < ratio * d2 (0: off; the sprint found 0.1 for 3D)
  std::size_t best_k = 140;  // keep the K smallest distances (0: all)
  // Uniqueness across descriptor types (the sprint's filter bank): the three 3D descriptors share
  // one keypoint set, so a model keypoint that two types match to different sample keypoints is
  // ambiguous; with this on, such correspondences are dropped from every set (UniquenessFilter3D).
  bool uniqueness = false;
  void Check() const;
  Json ToJson() const { return FieldsToJson(*this); }
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("reciprocal", s.reciprocal);
    v("lowe_ratio", s.lowe_ratio);
    v("best_k", s.best_k);
    v("uniqueness", s.uniqueness);
  }
};

// Drops, from every set, the correspondences whose model keypoint is matched to different sample
// keypoints by different sets (sets: one per descriptor type, on the same keypoints). Order and
// distances of what is kept are unchanged.
void UniquenessFilter3D(std::vector<std::vector<Correspondence>>* sets);

// Brute-force L2 between the keypoints of a and b that have a finite descriptor of measure_id;
// sorted by ascending distance (ties by a, then b), the best K kept. a indexes a's keypoints, b
// b's. Throws mdreg::Error if measure_id was not prepared on both sides.
std::vector<Correspondence> MatchFeatures3D(const Prepared3D& a, const Prepared3D& b, int measure_id,
                                            const Match3DOptions& options);

// MD3dR input: the 1st of every set, then the 2nd of every set, ...; a pair (a, b) already taken
// is skipped. Each set should already be sorted (MatchFeatures3D output).
std::vector<Correspondence> Interleave3D(const std::vector<std::vector<Correspondence>>& sets);
// MD3dUR input: the correspondences of x whose (a, b) also occurs in y, in x's order and with
// x's distance (distances of different descriptors do not compare); duplicates in x kept once.
std::vector<Correspondence> Intersect3D(const std::vector<Correspondence>& x, const std::vector<Correspondence>& y);

// PCL's console: errors only (on stderr) when quiet (e.g. no SHOT "local reference frame is not
// valid" per keypoint; the evaluator counts those keypoints in details instead), else warnings too.
void SetPclConsoleQuiet(bool quiet);

// Seeded RANSAC rigid fit over keypoint correspondences (own sampler, std::mt19937_64 seeded per
// call; PCL's SVD estimation for every model), least-squares refit on the inliers, optional ICP.
// Fills: ok/reason, T_sample_from_a, rotation_deg = atan2(R10, R00), keypoints_a/b,
// correspondences, inliers, inlier_rate, iterations, residual_rms (m), inlier_spread (m, RMS
// distance of the inlier model keypoints from their centroid), seconds, details (threshold,
// derived parameters, inlier indices, icp fitness/rmse). measure_id is left for the caller.
// Fewer than 3 usable correspondences, or no model with 3 inliers: ok = false with a reason.
Estimate EstimateRigid3D(const Prepared3D& a, const Prepared3D& b, const std::vector<Correspondence>& correspondences,
                         const Ransac3DOptions& options, const Derived3D& derived);

// The same fit on raw point pairs (model a[i] <-> sample b[i]): the core of EstimateRigid3D,
// exposed for tests and for a comparison with PCL's sample-consensus rejector.
Estimate EstimateRigidFromPairs(const std::vector<Eigen::Vector3f>& a, const std::vector<Eigen::Vector3f>& b,
                                double threshold_m, const Ransac3DOptions& options);

}  // namespace mdreg::eval
