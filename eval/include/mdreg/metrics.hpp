// The registration metrics and the field's evaluation protocols (eval/METRICS.md, metrics_version
// kVersion). Public and self-contained (Eigen and the standard library): mdreg-eval, the Python
// batch and score, and the peers harness (through mdreg.metrics) all score with these.
// Every function is pure and deterministic. Angles in degrees, lengths in metres.
#pragma once
#include <Eigen/Core>
#include <limits>
#include <string>
#include <vector>

namespace mdreg::metrics {

inline constexpr int kVersion = 2;  // stored as metrics_version with every result

// ---- Per pair: the errors each protocol is built on --------------------------------------------

// Geodesic rotation error: the angle of R_est^T R_gt, in [0, 180]; the cosine is clamped to
// [-1, 1] so that rounding never gives NaN. NaN for a non-finite matrix.
double RotationErrorDeg(const Eigen::Matrix3d& R_est, const Eigen::Matrix3d& R_gt);
// |t_est - t_gt|.
double TranslationErrorM(const Eigen::Vector3d& t_est, const Eigen::Vector3d& t_gt);
// sqrt(mean over points p of |T_est p - T_gt p|^2): the exact RMSE of the points (A's valid points,
// in A's frame) under the estimate against the ground truth. NaN for no point.
double PointRmseM(const std::vector<Eigen::Vector3d>& points, const Eigen::Matrix4d& T_est,
                  const Eigen::Matrix4d& T_gt);

// auc (SuperGlue): max(angle_R, angle_t), angle_t the angle between the translations folded to
// min(a, 180 - a). NaN when either translation is zero (the reference's division by zero).
double SuperGluePoseErrorDeg(const Eigen::Matrix4d& T_est, const Eigen::Matrix4d& T_gt);
// imc (Image Matching Challenge): max(err_q, err_t) as evaluate_R_t computes them, its epsilon
// 1e-15 included: err_q from the quaternions' dot product, err_t the angle between the
// translation directions (sign-free).
double ImcPoseErrorDeg(const Eigen::Matrix4d& T_est, const Eigen::Matrix4d& T_gt);

// 3dmatch: the information matrix of a set of ground-truth correspondences q (target frame):
// sum over q of G^T G, G = [I | -[q]x] (the toolbox's getGtInfoLog.m).
using Matrix6d = Eigen::Matrix<double, 6, 6>;
// How the toolbox forms its correspondences (getGtInfoLog.m): both clouds averaged on a 1 cm grid,
// source points within 6 mm of the target kept, at most 5000 drawn at random.
inline constexpr double kInfoGridM = 0.01;
inline constexpr double kInfoCorrespondenceM = 0.006;
inline constexpr std::size_t kInfoMaxCorrespondences = 5000;
Matrix6d InformationMatrix(const std::vector<Eigen::Vector3d>& correspondences);
// The toolbox's transformation error (an approximate squared RMSE of the correspondences, m^2):
// e = [t; q_xyz] of inv(T_gt) T_est (q with w >= 0), e^T info e / info(0, 0). NaN without a pose.
double InformationErrorM2(const Eigen::Matrix4d& T_est, const Eigen::Matrix4d& T_gt, const Matrix6d& info);
// 3dmatch: the inlier ratio of a pair's matches, the fraction of distances |T_gt a - b| below
// tau1_m (strict, as Predator's (dist < 0.1).mean()). NaN for no match.
inline constexpr double kInlierDistanceM = 0.1;  // tau1
inline constexpr double kFmrInlierRatio = 0.05;  // tau2: FMR counts IR > tau2
double InlierRatio(const std::vector<double>& distances_m, double tau1_m = kInlierDistanceM);
// 3dmatch's grid of tau1 (Predator's fmr_wrt_distance): tau1 = k / 100.0 m for k = 1 .. 20, the
// doubles its `/= 100.0` gives. A pair's InlierRatio at each of them; zeros for no match (the
// evaluator's rule for ir_mutual). Element 9 (tau1 = 0.1 m) is the pair's ir_mutual.
inline constexpr int kTau1GridCm = 20;
inline double Tau1GridM(int cm) { return cm / 100.0; }
std::vector<double> InlierRatioTau1Grid(const std::vector<double>& distances_m);

// ---- Aggregates ----------------------------------------------------------------------------------

// SuperGlue's pose_auc: the area under the recall curve of the errors up to each threshold,
// normalised by it. A failure is +inf (NaN counts as +inf). Empty errors: NaN for every threshold.
std::vector<double> PoseAuc(const std::vector<double>& errors_deg, const std::vector<double>& thresholds_deg);
// IMC's cumulative accuracy over integer thresholds 1..max_threshold_deg (np.histogram's bins
// [0, 1), [1, 2), ..., [n - 1, n]: strict below each threshold but the last, which is inclusive).
// A failure (NaN) is wrong everywhere. Empty errors: zeros, as IMC's `[0] * 10`.
std::vector<double> ImcAccuracy(const std::vector<double>& errors_deg, int max_threshold_deg);
// The fraction of values <= threshold (NaN counts as above). NaN for no value.
double FractionWithin(const std::vector<double>& values, double threshold);
// The fraction of values < threshold (strict; NaN counts as above). NaN for no value.
double FractionBelow(const std::vector<double>& values, double threshold);
// The fraction of pairs with rre <= max_rre_deg and rte <= max_rte_m (NaN: not registered).
double RegistrationRecall(const std::vector<double>& rre_deg, const std::vector<double>& rte_m, double max_rre_deg,
                          double max_rte_m);
// mdreg's rotation-only accuracy: the mean over t = 1..10 deg of FractionWithin(rre_deg, t).
double RotationAccuracy10Deg(const std::vector<double>& rre_deg);
// hpatches (D2-Net): the fraction of one pair's matches within each threshold (<=); a pair with no
// match counts as 0 at every threshold (the notebook's dist = [inf]).
std::vector<double> MatchAccuracy(const std::vector<double>& errors_px, const std::vector<double>& thresholds_px);
// mdreg's best-K check of a 2D measure's matches (the mdreg protocol's mma_bestk_*): 1, 3, 5, 10 px.
inline const std::vector<double> kBestkThresholdsPx = {1, 3, 5, 10};
// The notebook's thresholds: 1, 2, ..., 10 px.
inline const std::vector<double> kHpatchesThresholdsPx = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10};

// ---- Protocols -----------------------------------------------------------------------------------

// What a protocol sees of one pair (one sample and one measure); NaN where the pair has none.
inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
enum class Modality { kOther, k2D, k3D };  // of the measure: mdreg's fmr and mma are per modality
struct PairRecord {
  std::string scene;  // per-scene protocols average per scene first
  Modality modality = Modality::kOther;
  bool ok = false;        // the measure gave an estimate (a pose, or an angle)
  bool pose = false;      // the estimate is a 6-DoF pose
  double overlap = kNaN;  // fraction of A visible in the sample (IMC's covisibility)
  double rre_deg = kNaN, rte_m = kNaN, rmse_m = kNaN;
  double superglue_error_deg = kNaN;   // SuperGluePoseErrorDeg
  double imc_error_deg = kNaN;         // ImcPoseErrorDeg
  double info_error_m2 = kNaN;         // InformationErrorM2
  double ir_mutual = kNaN;             // InlierRatio over all mutual matches (3D measures)
  std::vector<double> ir_mutual_tau1;  // InlierRatioTau1Grid of the same matches (empty: none)
  // mdreg's ground-truth checks of the measure's best-K correspondences (eval/METRICS.md):
  double ir_gt = kNaN;
  std::vector<double> bestk_fraction_px;  // within 1, 3, 5, 10 px (2D; empty: no correspondence)
  // hpatches: the pair's MatchAccuracy over all mutual nearest neighbours at kHpatchesThresholdsPx
  // (2D descriptors; empty: the measure has no such matches, as MD2dR and the 3D measures).
  std::vector<double> mma_mutual_px;
};

struct Parameter {
  std::string name;  // with its unit: "thresholds_deg"
  std::vector<double> values;
};

struct Column {
  std::string name;  // the protocol's own column name, written as "<protocol>.<name>"
  double value;
};

// One evaluation protocol: its name, its reference and parameters (stored with the results) and
// the summary of a group of pairs (one sample kind, gt kind and measure) as its columns.
struct Protocol {
  std::string name;       // mdreg, auc, imc, 3dmatch, hpatches
  std::string reference;  // repository, commit, file and function (eval/METRICS.md)
  std::vector<Parameter> parameters;
  std::vector<std::string> columns;  // the names Summarize returns, in order
  bool per_scene = false;            // its reference averages per scene first (mdreg-eval prints each scene)
  std::vector<std::string> console;  // the columns mdreg-eval's console table shows (empty: all)
  std::vector<Column> (*summarize)(const std::vector<PairRecord>& pairs) = nullptr;
};

// Every protocol, in a fixed order (mdreg first).
const std::vector<Protocol>& Protocols();
// The protocol named; throws std::invalid_argument naming the known ones.
const Protocol& FindProtocol(const std::string& name);

}  // namespace mdreg::metrics
