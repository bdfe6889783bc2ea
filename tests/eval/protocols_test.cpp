// Conformance of the protocols (mdreg/metrics.hpp, eval/METRICS.md) with their reference code.
// The fixture (poses, failures, covisibility, correspondences) is made here from a seeded
// splitmix64; tests/eval/reference/fixture.py makes the same fixture with the same generator, and
// tests/eval/reference/run.sh feeds it to each reference outside the project (its files taken from
// git mirrors at the commits below; heavy imports the functions used never call, such as torch,
// cv2 and IMC's COLMAP submodule, replaced by empty modules; numpy 2.4.6, nibabel 5.5.0, GNU
// Octave 7.3.0). The numbers below are what the references printed:
//   auc:     magicleap/SuperGluePretrainedNetwork ddcf11f42e7e0732a0c4607648f9448ea8d73590,
//            models/utils.py compute_pose_error, pose_auc (np.trapz = np.trapezoid, numpy 2's
//            name); a failure err_t = err_R = inf and max(err_t, err_R) as match_pairs.py does
//            (run_superglue.py).
//   imc:     ubc-vision/image-matching-benchmark e3c1cbd6bf5cfea5f272e310e8b70a34ded572d5,
//            utils/eval_helper.py evaluate_R_t; utils/pack_helper.py compute_qt_auc per scene at
//            covisibility th 0.1 (its file loaders replaced by the fixture), then
//            average_stereo_over_scenes; a failure (pi, pi / 2) as eval_essential_matrix (run_imc.py).
//   3dmatch: andyzeng/3dmatch-toolbox f6496fd5aaa36c971de36b456843266e6d8a196a,
//            evaluation/geometric-registration/getGtInfoLog.m lines 75-81 (the covMat loop) run by
//            octave-cli on the fixture's points; prs-eth/OverlapPredator
//            8c78f125fc58d62ad7d149adf1fed43ed54937e4, lib/benchmark.py computeTransformationErr
//            and evaluate_registration per scene (a failure: no estimate in the log), then the
//            mean over scenes (run_predator.py); lib/benchmark_utils.py fmr_wrt_inlier_ratio and
//            scripts/evaluate_predator.py lines 110-113 for IR and FMR (run_predator_fmr.py); the
//            split by overlap (fixture.py splits_3dmatch: 3DMatch >= 0.3, as getGtInfoLog.m keeps
//            pairs, 3DLoMatch 0.1 <= overlap < 0.3, as Predator's configs/indoor/3DLoMatch.pkl holds
//            them) by the same functions on each split's pairs (run_predator.py, run_predator_fmr.py).
//   hpatches: mihaidusmanu/d2-net 0a3356c6991c634ef4cce3ea6e07115202fb99a1,
//            hpatches_sequences/HPatches-Sequences-Matching-Benchmark.ipynb mnn_matcher and the
//            per-pair lines of benchmark_features, executed as they stand on the fixture's pairs,
//            torch's four operations done by numpy (run_hpatches.py).
// Command: SG=... IMC=... PRED=... TB=... D2=... PYTHON=.venv/bin/python tests/eval/reference/run.sh
// Each test names the rule changes tried that make it fail (eval/METRICS.md, "Conformance").
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "features2d/features2d.hpp"
#include "mdreg/metrics.hpp"

namespace mdreg::metrics {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kTol = 1e-9;

// splitmix64 (Steele, Lea and Flood 2014): a stream that Python reproduces bit for bit.
class SplitMix64 {
 public:
  explicit SplitMix64(std::uint64_t seed) : s_(seed) {}
  std::uint64_t Next() {
    std::uint64_t z = (s_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double Uniform(double lo, double hi) {
    return lo + (hi - lo) * (static_cast<double>(Next() >> 11) * (1.0 / 9007199254740992.0));
  }

 private:
  std::uint64_t s_;
};

// Rodrigues' formula as the Python fixture writes it.
Eigen::Matrix3d Rot(Eigen::Vector3d axis, double deg) {
  axis /= axis.norm();
  const double a = deg * M_PI / 180.0;
  Eigen::Matrix3d K;
  K << 0, -axis.z(), axis.y(), axis.z(), 0, -axis.x(), -axis.y(), axis.x(), 0;
  return Eigen::Matrix3d::Identity() + std::sin(a) * K + (1 - std::cos(a)) * K * K;
}
Eigen::Matrix4d Pose(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = R;
  T.topRightCorner<3, 1>() = t;
  return T;
}

struct FixturePair {
  std::string scene;
  Eigen::Matrix4d T_gt, T_est;
  bool ok;
};
// 30 pairs in scenes s0, s1, s2 (14, 10, 6); every 7th from 3 failed. Draws in Python's order.
std::vector<FixturePair> PosePairs() {
  SplitMix64 g(24);
  std::vector<FixturePair> out;
  auto vec = [&](double lo, double hi) {
    const double x = g.Uniform(lo, hi), y = g.Uniform(lo, hi), z = g.Uniform(lo, hi);
    return Eigen::Vector3d(x, y, z);
  };
  for (int i = 0; i < 30; ++i) {
    const std::string scene = i < 14 ? "s0" : (i < 24 ? "s1" : "s2");
    const Eigen::Vector3d ax = vec(-1, 1);
    const double ang = g.Uniform(5, 40);
    const Eigen::Vector3d t = vec(-0.4, 0.4);
    const Eigen::Matrix4d T_gt = Pose(Rot(ax, ang), t);
    const Eigen::Vector3d ex = vec(-1, 1);
    const double u = g.Uniform(0, 1);
    const double eang = u * u * 12;
    Eigen::Vector3d et;
    for (int k = 0; k < 3; ++k) {
      const double a = g.Uniform(-1, 1);
      const double b = g.Uniform(0, 0.05);
      et[k] = a * b;
    }
    const Eigen::Matrix4d T_est = Pose(Rot(ex, eang) * T_gt.topLeftCorner<3, 3>(), t + et);
    out.push_back({scene, T_gt, T_est, i % 7 != 3});
  }
  return out;
}
std::vector<Eigen::Vector3d> Correspondences(int i, int n = 25) {
  SplitMix64 g(100 + i);
  std::vector<Eigen::Vector3d> q;
  for (int k = 0; k < n; ++k) {
    const double x = g.Uniform(-2.0, 2.0), y = g.Uniform(-1.5, 1.5), z = g.Uniform(1.0, 5.0);
    q.emplace_back(x, y, z);
  }
  return q;
}
// |T_gt a - b| of pair i's mutual matches (m): 40 draws from seed 200 + i; pair 5 has none.
std::vector<double> MatchDistances(int i, int n = 40) {
  if (i == 5) return {};
  SplitMix64 g(200 + i);
  const double scale = g.Uniform(0.1, 1.5);
  std::vector<double> d;
  for (int k = 0; k < n; ++k) d.push_back(g.Uniform(0.0, 1.0) * scale);
  return d;
}

// Pair i's overlap for 3dmatch's split (fixture.py overlap_3dmatch): the boundaries 0.3 and 0.1 on
// every 6th pair, else a draw in [0, 0.9) from seed 300 + i.
double Overlap3DMatch(int i) {
  if (i % 6 == 0) return 0.3;
  if (i % 6 == 1) return 0.1;
  SplitMix64 g(300 + i);
  return g.Uniform(0.0, 0.9);
}

// The fixture's pairs as protocol records: scene, ok and pose, RRE and RTE.
std::vector<PairRecord> Records(const std::vector<FixturePair>& pairs) {
  std::vector<PairRecord> records;
  for (const FixturePair& f : pairs) {
    PairRecord r;
    r.scene = f.scene;
    r.ok = r.pose = f.ok;
    r.rre_deg = RotationErrorDeg(f.T_est.topLeftCorner<3, 3>(), f.T_gt.topLeftCorner<3, 3>());
    r.rte_m = TranslationErrorM(f.T_est.topRightCorner<3, 1>(), f.T_gt.topRightCorner<3, 1>());
    records.push_back(r);
  }
  return records;
}
double ValueOf(const std::vector<Column>& cols, const std::string& name) {
  for (const auto& c : cols)
    if (c.name == name) return c.value;
  ADD_FAILURE() << "no column " << name;
  return kNaN;
}

TEST(Protocols, RegistryNamesEachOnceAndRefusesUnknownNames) {
  std::vector<std::string> names;
  for (const Protocol& p : Protocols()) names.push_back(p.name);
  EXPECT_EQ(names, (std::vector<std::string>{"mdreg", "auc", "imc", "3dmatch", "hpatches"}));
  EXPECT_EQ(FindProtocol("imc").name, "imc");
  EXPECT_THROW(FindProtocol("kitti"), std::invalid_argument);
  for (const Protocol& p : Protocols()) EXPECT_EQ(p.columns.size(), p.summarize({}).size()) << p.name;
}

// Failures as finite, or np.searchsorted's side changed (an error at a threshold), or np.trapz
// replaced by a step sum: each fails here.
TEST(Protocols, AucMatchesSuperGlue) {
  const std::vector<double> ref_errors = {10.298185975816656,
                                          5.3893237759265915,
                                          8.978143731671297,
                                          kInf,
                                          2.903292284451476,
                                          1.5475625756934532,
                                          3.3378178878811346,
                                          2.8383879431952033,
                                          9.281526660850082,
                                          6.069361576766258,
                                          kInf,
                                          2.6150344892718165,
                                          1.0629987766959783,
                                          1.161199430922503,
                                          4.830240488749663,
                                          6.992452478336009,
                                          1.78476872967558,
                                          kInf,
                                          6.084883921384092,
                                          9.139361195180076,
                                          2.0209445357216587,
                                          6.774666552084902,
                                          3.924163481084521,
                                          8.27493346802867,
                                          kInf,
                                          3.1045934383192324,
                                          7.670860501676969,
                                          5.067624304709618,
                                          4.261933946283148,
                                          7.483065626457681};
  const std::vector<FixturePair> pairs = PosePairs();
  std::vector<double> errors;
  std::vector<PairRecord> records;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const double e = pairs[i].ok ? SuperGluePoseErrorDeg(pairs[i].T_est, pairs[i].T_gt) : kInf;
    if (pairs[i].ok) {
      EXPECT_NEAR(e, ref_errors[i], kTol) << "pair " << i;
    } else {
      EXPECT_EQ(ref_errors[i], kInf);
    }
    errors.push_back(e);
    PairRecord r;
    r.scene = pairs[i].scene;
    r.ok = r.pose = pairs[i].ok;
    r.superglue_error_deg = pairs[i].ok ? e : kNaN;
    records.push_back(r);
  }
  const std::vector<double> ref_auc = {0.21348121490952976, 0.4401387384313581, 0.6537529420184567};
  const std::vector<double> auc = PoseAuc(errors, {5, 10, 20});
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(auc[k], ref_auc[k], kTol);
  const std::vector<Column> cols = FindProtocol("auc").summarize(records);
  EXPECT_NEAR(ValueOf(cols, "auc_5deg"), ref_auc[0], kTol);
  EXPECT_NEAR(ValueOf(cols, "auc_10deg"), ref_auc[1], kTol);
  EXPECT_NEAR(ValueOf(cols, "auc_20deg"), ref_auc[2], kTol);
  // Errors on the thresholds themselves, and an infinite one.
  const std::vector<double> edge = PoseAuc({5.0, 10.0, 0.5, kInf, 20.0, 7.25, 5.0}, {5, 10, 20});
  const std::vector<double> ref_edge = {0.1357142857142857, 0.3696428571428571, 0.5517857142857143};
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(edge[k], ref_edge[k], kTol);
  // A translation nearly reversed: angle_t folded to 180 - a (run_superglue.py "reversed").
  const Eigen::Matrix4d T_gt = pairs[0].T_gt;
  const Eigen::Matrix4d reversed = Pose(T_gt.topLeftCorner<3, 3>(), -0.9 * T_gt.topRightCorner<3, 1>());
  EXPECT_NEAR(SuperGluePoseErrorDeg(reversed, T_gt), 0.0, kTol);
}

// The eps of evaluate_R_t dropped, the last bin made strict, the bins made inclusive, the
// covisibility filter dropped, or the mean taken over pairs instead of scenes: each fails here.
TEST(Protocols, ImcMatchesImageMatchingBenchmark) {
  const std::vector<double> ref_errors = {10.298185975819429,
                                          5.3893237759304515,
                                          8.978143731674313,
                                          180.0,
                                          2.903292284457379,
                                          1.5475625757019327,
                                          3.3378178878850675,
                                          2.8383879432005985,
                                          9.281526660853078,
                                          6.069361576770469,
                                          180.0,
                                          2.61503448928297,
                                          1.0629987767117512,
                                          1.1611994309360005,
                                          4.830240488754799,
                                          6.992452478339875,
                                          1.7847687296851793,
                                          180.0,
                                          6.084883921388653,
                                          9.13936119518304,
                                          2.0209445357319407,
                                          6.774666552089269,
                                          3.924163481091213,
                                          8.27493346803203,
                                          180.0,
                                          3.10459343832675,
                                          7.6708605016806874,
                                          5.067624304712642,
                                          4.261933946289823,
                                          7.483065626460904};
  const std::vector<FixturePair> pairs = PosePairs();
  std::vector<PairRecord> records = Records(pairs);
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    records[i].overlap = i % 5 == 2 ? 0.05 : 0.5;  // below IMC's covisibility 0.1: left out
    if (!pairs[i].ok) continue;
    records[i].imc_error_deg = ImcPoseErrorDeg(pairs[i].T_est, pairs[i].T_gt);
    EXPECT_NEAR(records[i].imc_error_deg, ref_errors[i], kTol) << "pair " << i;
  }
  const std::vector<Column> cols = FindProtocol("imc").summarize(records);
  EXPECT_NEAR(ValueOf(cols, "maa_5deg"), 0.20363636363636364, kTol);
  EXPECT_NEAR(ValueOf(cols, "maa_10deg"), 0.43954545454545463, kTol);
  // Errors on the bins' edges.
  const std::vector<double> acc = ImcAccuracy({1.0, 2.0, 10.0, 0.5, 9.0, 3.0}, 10);
  double maa5 = 0, maa10 = 0;
  for (int k = 0; k < 10; ++k) (k < 5 ? maa5 : maa10) += acc[k];
  EXPECT_NEAR(maa5 / 5, 0.4666666666666666, kTol);
  EXPECT_NEAR((maa5 + maa10) / 10, 0.6, kTol);
  // A perfect estimate: evaluate_R_t's eps (q / (|q| + eps)) is its error (run_imc.py "perfect").
  // Here the reference's own precision is one ulp of the quaternions' dot product: 2e-7 deg.
  EXPECT_NEAR(ImcPoseErrorDeg(pairs[1].T_gt, pairs[1].T_gt), 7.636383641665695e-06, 5e-7);
}

// G = [I | +[q]x] instead of -[q]x, the quaternion's sign not made w >= 0, inv(T_gt) T_est
// reversed, <= 0.2^2 made <, or the recall pooled over pairs instead of per scene: each fails here.
TEST(Protocols, ThreeDMatchMatchesToolboxAndPredator) {
  const std::vector<double> ref_info0 = {25.0,
                                         0.0,
                                         0.0,
                                         0.0,
                                         73.280822037985,
                                         4.964782174067877,
                                         0.0,
                                         25.0,
                                         0.0,
                                         -73.280822037985,
                                         0.0,
                                         1.0212609830213513,
                                         0.0,
                                         0.0,
                                         25.0,
                                         -4.964782174067877,
                                         -1.0212609830213513,
                                         0.0,
                                         0.0,
                                         -73.280822037985,
                                         -4.964782174067877,
                                         268.7786073387845,
                                         -3.2209737225738126,
                                         -8.921967745225045,
                                         73.280822037985,
                                         0.0,
                                         -1.0212609830213513,
                                         -3.2209737225738126,
                                         282.69052044128006,
                                         13.846464156947917,
                                         4.964782174067877,
                                         1.0212609830213513,
                                         0.0,
                                         -8.921967745225045,
                                         13.846464156947917,
                                         50.91972379021479};
  const std::vector<double> ref_info3 = {25.0,
                                         0.0,
                                         0.0,
                                         0.0,
                                         72.22648875797947,
                                         -4.802507691801052,
                                         0.0,
                                         25.0,
                                         0.0,
                                         -72.22648875797947,
                                         0.0,
                                         2.5949647334072794,
                                         0.0,
                                         0.0,
                                         25.0,
                                         4.802507691801052,
                                         -2.5949647334072794,
                                         0.0,
                                         0.0,
                                         -72.22648875797947,
                                         4.802507691801052,
                                         269.21205311151033,
                                         0.7345825295054687,
                                         -3.2720459013056304,
                                         72.22648875797947,
                                         0.0,
                                         -2.5949647334072794,
                                         0.7345825295054687,
                                         275.6303047377719,
                                         -15.487728440838238,
                                         -4.802507691801052,
                                         2.5949647334072794,
                                         0.0,
                                         -3.2720459013056304,
                                         -15.487728440838238,
                                         50.18131880262112};
  const Matrix6d info0 = InformationMatrix(Correspondences(0)), info3 = InformationMatrix(Correspondences(3));
  for (int k = 0; k < 36; ++k) {
    EXPECT_NEAR(info0(k / 6, k % 6), ref_info0[k], kTol * 100) << k;  // Octave's sum, values ~300
    EXPECT_NEAR(info3(k / 6, k % 6), ref_info3[k], kTol * 100) << k;
  }
  const std::vector<double> ref_p = {0.033291891495621034,
                                     0.011096794866331267,
                                     0.0676415097558314,
                                     kNaN,
                                     0.000791976247744088,
                                     0.00018329928292062437,
                                     0.0009348964195366323,
                                     0.001356665939807184,
                                     0.03080411042512602,
                                     0.02801561335605417,
                                     kNaN,
                                     0.00012079262244189987,
                                     0.00020592057593576174,
                                     0.00015622299341209474,
                                     0.005311843753416191,
                                     0.035841719283331054,
                                     0.0007169789183906401,
                                     kNaN,
                                     0.014160692651215669,
                                     0.030487185682688822,
                                     0.00021905892662203673,
                                     0.0031454681771808874,
                                     0.012814836662022594,
                                     0.02365093703429509,
                                     kNaN,
                                     0.0069229357473368424,
                                     0.03781461191477503,
                                     0.0016616926718120012,
                                     0.012278293458127651,
                                     0.012517130894584765};
  const std::vector<FixturePair> pairs = PosePairs();
  std::vector<PairRecord> records = Records(pairs);
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if (!pairs[i].ok) continue;
    const Matrix6d info = InformationMatrix(Correspondences(static_cast<int>(i)));
    records[i].info_error_m2 = InformationErrorM2(pairs[i].T_est, pairs[i].T_gt, info);
    EXPECT_NEAR(records[i].info_error_m2, ref_p[i], kTol) << "pair " << i;
  }
  EXPECT_NEAR(ValueOf(FindProtocol("3dmatch").summarize(records), "rr"), 0.8396825396825397, kTol);
  // A rotation error of 150 deg and a translation error: the quaternion taken with w >= 0 (run_predator.py "turned").
  const Eigen::Matrix4d turned = Pose(Rot({0.3, -0.5, 0.8}, 150) * pairs[2].T_gt.topLeftCorner<3, 3>(),
                                      pairs[2].T_gt.topRightCorner<3, 1>() + Eigen::Vector3d(0.1, -0.05, 0.2));
  const Eigen::Matrix4d turned_back = Pose(Rot({-0.3, 0.5, -0.8}, 150) * pairs[2].T_gt.topLeftCorner<3, 3>(),
                                           pairs[2].T_gt.topRightCorner<3, 1>() + Eigen::Vector3d(0.1, -0.05, 0.2));
  const Matrix6d info2 = InformationMatrix(Correspondences(2));
  EXPECT_NEAR(InformationErrorM2(turned, pairs[2].T_gt, info2), 6.690237319207078, kTol);
  EXPECT_NEAR(InformationErrorM2(turned_back, pairs[2].T_gt, info2), 7.2861088751106875, kTol);
  // The boundary: one correspondence, the estimate 0.2 m off: p == 0.2^2 and it is registered.
  Eigen::Matrix4d off = Eigen::Matrix4d::Identity();
  off(0, 3) = 0.2;
  PairRecord edge;
  edge.scene = "e";
  edge.ok = edge.pose = true;
  edge.info_error_m2 = InformationErrorM2(off, Eigen::Matrix4d::Identity(), InformationMatrix(Correspondences(98, 1)));
  EXPECT_EQ(edge.info_error_m2, 0.04000000000000001);
  EXPECT_EQ(ValueOf(FindProtocol("3dmatch").summarize({edge}), "rr"), 1.0);  // Predator's recall: 1.0
}

// IR and FMR over all mutual matches, per scene then averaged (run_predator_fmr.py: Predator's
// lib/benchmark_utils.py fmr_wrt_inlier_ratio and fmr_wrt_distance, and the IR lines of
// scripts/evaluate_predator.py). IR's < 0.1 made <=, FMR's > 0.05 made >=, or pooling over pairs:
// each fails here.
TEST(Protocols, ThreeDMatchInlierRatioAndFmrMatchPredator) {
  std::vector<PairRecord> records;
  for (const FixturePair& f : PosePairs()) {
    PairRecord r;
    r.scene = f.scene;
    r.modality = Modality::k3D;
    r.ok = r.pose = true;  // every pair has its matches scored, as in the reference
    r.info_error_m2 = 0;
    const std::vector<double> d = MatchDistances(static_cast<int>(records.size()));
    r.ir_mutual = d.empty() ? 0.0 : InlierRatio(d);  // the evaluator's rule for no match
    r.ir_mutual_tau1 = InlierRatioTau1Grid(d);
    records.push_back(r);
  }
  const std::vector<Column> cols = FindProtocol("3dmatch").summarize(records);
  EXPECT_NEAR(ValueOf(cols, "ir"), 0.1870238095238095, kTol);
  EXPECT_NEAR(ValueOf(cols, "fmr"), 0.861904761904762, kTol);
  // FMR over tau2 = 1/100 .. 20/100: fmr_wrt_inlier_ratio (its /8 over 3DMatch's 8 scenes rescaled
  // to our 3). The IRs are multiples of 1/40, so four of them sit on a threshold.
  const std::vector<double> ref_grid = {
      0.9761904761904764, 0.9761904761904764, 0.942857142857143,   0.942857142857143,   0.8619047619047621,
      0.8619047619047621, 0.8619047619047621, 0.7809523809523811,  0.7809523809523811,  0.6920634920634922,
      0.6920634920634922, 0.6920634920634922, 0.43492063492063493, 0.43492063492063493, 0.3396825396825397,
      0.3396825396825397, 0.3396825396825397, 0.3063492063492063,  0.3063492063492063,  0.3063492063492063};
  for (int k = 1; k <= 20; ++k)
    EXPECT_NEAR(ValueOf(cols, "fmr_tau2_" + std::to_string(k) + "pct"), ref_grid[k - 1], kTol) << k;
  EXPECT_EQ(ValueOf(cols, "fmr_tau2_5pct"), ValueOf(cols, "fmr"));
  // FMR over tau1 = 1/100 .. 20/100 m at tau2 = 0.05: fmr_wrt_distance, rescaled the same way.
  const std::vector<double> ref_tau1 = {
      0.023809523809523808, 0.20317460317460317, 0.34126984126984133, 0.5190476190476191, 0.5746031746031747,
      0.6222222222222222,   0.7809523809523811,  0.8285714285714286,  0.8619047619047621, 0.8619047619047621,
      0.8857142857142857,   0.9095238095238096,  0.9095238095238096,  0.9095238095238096, 0.9095238095238096,
      0.9095238095238096,   0.9095238095238096,  0.942857142857143,   0.942857142857143,  0.9761904761904764};
  for (int cm = 1; cm <= kTau1GridCm; ++cm)
    EXPECT_NEAR(ValueOf(cols, "fmr_tau1_" + std::to_string(cm) + "cm"), ref_tau1[cm - 1], kTol) << cm;
  EXPECT_EQ(ValueOf(cols, "fmr_tau1_10cm"), ValueOf(cols, "fmr"));
  // fmr_wrt_distance's thresholds are the doubles k / 100.0 and its IR is strict: a distance of
  // exactly 3 / 100.0 is not an inlier at 3 cm, and is at 4 cm (<= would count it at 3).
  const std::vector<double> edge = InlierRatioTau1Grid({3 / 100.0, 0.2, 0.25});
  EXPECT_EQ(edge[2], 0.0);
  EXPECT_EQ(edge[3], 1.0 / 3.0);
  EXPECT_EQ(edge[19], 1.0 / 3.0);                                             // 0.2 at 20 cm: not below
  EXPECT_EQ(InlierRatioTau1Grid({}), std::vector<double>(kTau1GridCm, 0.0));  // no match: IR 0
  // A failed registration keeps its matches' IRs (FMR is of the matches); a row without matches
  // counts IR 0 at every tau1; a row with an IR but without the grid (written before it) empties
  // the grid's columns, not the tau2 ones.
  {
    std::vector<PairRecord> failed = records;
    failed[0].ok = failed[0].pose = false;
    EXPECT_EQ(ValueOf(FindProtocol("3dmatch").summarize(failed), "fmr_tau1_20cm"), ValueOf(cols, "fmr_tau1_20cm"));
    ASSERT_GT(records[0].ir_mutual_tau1[19], 0.05);  // recalled at 20 cm with its matches
    failed[0].ir_mutual = kNaN;
    failed[0].ir_mutual_tau1.clear();
    EXPECT_NEAR(ValueOf(FindProtocol("3dmatch").summarize(failed), "fmr_tau1_20cm"), ref_tau1[19] - 1.0 / 14 / 3,
                kTol);  // one of scene 0's 14 pairs lost, of 3 scenes
    failed[1].ir_mutual_tau1.clear();
    EXPECT_TRUE(std::isnan(ValueOf(FindProtocol("3dmatch").summarize(failed), "fmr_tau1_20cm")));
    EXPECT_FALSE(std::isnan(ValueOf(FindProtocol("3dmatch").summarize(failed), "fmr_tau2_20pct")));
  }
  // get_inlier_ratio: (dist < 0.1).mean(), strict.
  EXPECT_DOUBLE_EQ(InlierRatio({0.1, 0.05, 0.2}), 1.0 / 3.0);
  EXPECT_TRUE(std::isnan(InlierRatio({})));
  // A 2D measure has no 3D IR: the columns are empty.
  for (PairRecord& r : records) r.modality = Modality::k2D;
  EXPECT_TRUE(std::isnan(ValueOf(FindProtocol("3dmatch").summarize(records), "fmr")));
}

// The hpatches fixture's pair i (tests/eval/reference/fixture.py hpatches_pair, seed 300 + i):
// A's and B's keypoints and unit descriptors, and H_b_from_a; pair 7 has no keypoint in B.
struct HpatchesPair {
  eval::Features2D a, b;
  Eigen::Matrix3d H;
};
HpatchesPair MakeHpatchesPair(int i, int n = 30, int dim = 8) {
  SplitMix64 g(300 + i);
  HpatchesPair p;
  p.H(0, 0) = 1 + g.Uniform(-0.05, 0.05);
  p.H(0, 1) = g.Uniform(-0.05, 0.05);
  p.H(0, 2) = g.Uniform(-20, 20);
  p.H(1, 0) = g.Uniform(-0.05, 0.05);
  p.H(1, 1) = 1 + g.Uniform(-0.05, 0.05);
  p.H(1, 2) = g.Uniform(-20, 20);
  p.H(2, 0) = g.Uniform(-1e-4, 1e-4);
  p.H(2, 1) = g.Uniform(-1e-4, 1e-4);
  p.H(2, 2) = 1.0;
  std::vector<cv::Point2f> ka;
  for (int k = 0; k < n; ++k) {
    const double x = g.Uniform(0, 640), y = g.Uniform(0, 480);
    ka.emplace_back(static_cast<float>(x), static_cast<float>(y));
  }
  std::vector<std::vector<double>> da(n, std::vector<double>(dim)), db = da;
  for (auto& row : da)
    for (double& v : row) v = g.Uniform(0, 1);
  std::vector<cv::Point2f> kb;
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector3d q = p.H * Eigen::Vector3d(ka[k].x, ka[k].y, 1.0);
    const double x = q.x() / q.z() + g.Uniform(-8, 8);
    const double y = q.y() / q.z() + g.Uniform(-8, 8);
    kb.emplace_back(static_cast<float>(x), static_cast<float>(y));
    for (int c = 0; c < dim; ++c) db[k][c] = da[k][c] + g.Uniform(-0.3, 0.3);
  }
  // np.linalg.norm(axis=1) of 8 values: numpy's 8-accumulator sum, ((r0 + r1) + (r2 + r3)) + ...
  auto unit = [&](const std::vector<std::vector<double>>& d) {
    cv::Mat m(static_cast<int>(d.size()), dim, CV_32F);
    for (std::size_t k = 0; k < d.size(); ++k) {
      double r[8];
      for (int c = 0; c < 8; ++c) r[c] = d[k][c] * d[k][c];
      const double norm = std::sqrt(((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7])));
      for (int c = 0; c < dim; ++c) m.at<float>(static_cast<int>(k), c) = static_cast<float>(d[k][c] / norm);
    }
    return m;
  };
  auto features = [](const std::vector<cv::Point2f>& pts, cv::Mat desc) {
    eval::Features2D f;
    for (const cv::Point2f& q : pts) f.keypoints.emplace_back(q, 1.0f);
    f.descriptors = desc;
    f.norm_type = cv::NORM_L2;
    return f;
  };
  p.a = features(ka, unit(da));
  p.b = i == 7 ? features({}, cv::Mat(0, dim, CV_32F)) : features(kb, unit(db));
  return p;
}

// MMA at 1..10 px over the mutual nearest neighbours of all keypoints, the mean over pairs
// (run_hpatches.py: D2-Net's mnn_matcher and benchmark_features). The matches are
// MatchFeatures2D's (the evaluator's), the error the notebook's homography distance. `<=` made
// `<` (the edge pair) or a pair without a match left out of the mean instead of counted 0: each
// fails here.
TEST(Protocols, HpatchesMatchesD2NetsNotebook) {
  std::vector<PairRecord> records;
  std::vector<std::size_t> matches;
  for (int i = 0; i < 8; ++i) {
    const HpatchesPair p = MakeHpatchesPair(i);
    std::vector<eval::Correspondence> mutual;
    eval::MatchFeatures2D(p.a, p.b, eval::Match2DOptions{}, &mutual);
    matches.push_back(mutual.size());
    std::vector<double> err;
    for (const eval::Correspondence& m : mutual) {
      const cv::Point2f& x = p.a.keypoints[m.a].pt;
      const Eigen::Vector3d q = p.H * Eigen::Vector3d(x.x, x.y, 1.0);
      const cv::Point2f& y = p.b.keypoints[m.b].pt;
      err.push_back(std::hypot(y.x - q.x() / q.z(), y.y - q.y() / q.z()));
    }
    PairRecord r;
    r.scene = "s0";
    r.modality = Modality::k2D;
    r.ok = true;
    r.mma_mutual_px = MatchAccuracy(err, kHpatchesThresholdsPx);
    if (i == 0) {
      const std::vector<double> pair0 = {0.0,
                                         0.043478260869565216,
                                         0.08695652173913043,
                                         0.08695652173913043,
                                         0.2608695652173913,
                                         0.391304347826087,
                                         0.6086956521739131,
                                         0.7391304347826086,
                                         0.8695652173913043,
                                         0.9130434782608695};
      for (std::size_t k = 0; k < pair0.size(); ++k) EXPECT_NEAR(r.mma_mutual_px[k], pair0[k], kTol) << k;
    }
    records.push_back(r);
  }
  EXPECT_EQ(matches, (std::vector<std::size_t>{23, 26, 26, 27, 24, 26, 23, 0})) << "the notebook's mnn_matcher";
  const std::vector<double> mma = {0.019853988603988605, 0.04514663074445684, 0.1001350953796606, 0.16033189334819772,
                                   0.2599366716214543,   0.35927048494983277, 0.5003754799950452, 0.6598131890251455,
                                   0.7495761334076552,   0.7991298154341633};
  const std::vector<Column> cols = FindProtocol("hpatches").summarize(records);
  ASSERT_EQ(cols.size(), mma.size());
  for (std::size_t k = 0; k < mma.size(); ++k) {
    EXPECT_EQ(cols[k].name, "mma_" + std::to_string(k + 1) + "px");
    EXPECT_NEAR(cols[k].value, mma[k], kTol) << cols[k].name;
  }
  // The edge pair: errors exactly 1, 2 and 3 px (run_hpatches.py "edge"), where `<=` and `<` part.
  const std::vector<double> edge = {1.0 / 3, 2.0 / 3, 1, 1, 1, 1, 1, 1, 1, 1};
  const std::vector<double> got = MatchAccuracy({1.0, 2.0, 3.0}, kHpatchesThresholdsPx);
  for (std::size_t k = 0; k < edge.size(); ++k) EXPECT_NEAR(got[k], edge[k], kTol) << k;
  // A measure without the curve (MD2dR, 3D, fused) has empty columns, not zeros.
  for (PairRecord& r : records) r.mma_mutual_px.clear();
  for (const Column& c : FindProtocol("hpatches").summarize(records)) EXPECT_TRUE(std::isnan(c.value)) << c.name;
}

// The split by overlap: 3DMatch (overlap >= 0.3) and 3DLoMatch (0.1 <= overlap < 0.3), each scored
// as the whole is (run_predator.py's recall and run_predator_fmr.py's IR and FMR on each split's
// pairs). Made to fail by: 0.3 counted as 3DLoMatch (> for >=), 0.1 left out (> for >=), the pairs
// below 0.1 kept in 3DLoMatch, pooling a split over pairs instead of scenes.
TEST(Protocols, ThreeDMatchLowOverlapSplitMatchesPredator) {
  const std::vector<FixturePair> pairs = PosePairs();
  std::vector<PairRecord> records = Records(pairs);
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const int n = static_cast<int>(i);
    records[i].modality = Modality::k3D;
    records[i].overlap = Overlap3DMatch(n);
    const std::vector<double> d = MatchDistances(n);
    records[i].ir_mutual = d.empty() ? 0.0 : InlierRatio(d);
    if (pairs[i].ok)
      records[i].info_error_m2 =
          InformationErrorM2(pairs[i].T_est, pairs[i].T_gt, InformationMatrix(Correspondences(n)));
  }
  const std::vector<Column> cols = FindProtocol("3dmatch").summarize(records);
  EXPECT_EQ(ValueOf(cols, "3dmatch_pairs"), 15);
  EXPECT_EQ(ValueOf(cols, "3dlomatch_pairs"), 13);  // and 2 pairs below 0.1 in neither
  EXPECT_NEAR(ValueOf(cols, "3dmatch_rr"), 0.8857142857142858, kTol);
  EXPECT_NEAR(ValueOf(cols, "3dlomatch_rr"), 0.9047619047619048, kTol);
  EXPECT_NEAR(ValueOf(cols, "3dmatch_ir"), 0.21349206349206348, kTol);
  EXPECT_NEAR(ValueOf(cols, "3dmatch_fmr"), 0.9523809523809524, kTol);
  EXPECT_NEAR(ValueOf(cols, "3dlomatch_ir"), 0.11333333333333334, kTol);
  EXPECT_NEAR(ValueOf(cols, "3dlomatch_fmr"), 0.7714285714285714, kTol);
  EXPECT_NEAR(ValueOf(cols, "rr"), 0.8396825396825397, kTol);  // the whole is unchanged by the split
  // A split's RRE and RTE columns are the whole's computed on its pairs alone.
  std::vector<PairRecord> lo;
  for (const PairRecord& r : records)
    if (r.overlap >= 0.1 && r.overlap < 0.3) lo.push_back(r);
  const std::vector<Column> lo_cols = FindProtocol("3dmatch").summarize(lo);
  for (const char* c : {"mean_rre_deg", "median_rre_deg", "mean_rte_m", "median_rte_m"})
    EXPECT_EQ(ValueOf(cols, std::string("3dlomatch_") + c), ValueOf(lo_cols, c)) << c;
  // No overlap (an outside method's sample, a pair sample): in neither split, whose columns are empty.
  for (PairRecord& r : records) r.overlap = kNaN;
  const std::vector<Column> none = FindProtocol("3dmatch").summarize(records);
  EXPECT_EQ(ValueOf(none, "3dmatch_pairs"), 0);
  EXPECT_TRUE(std::isnan(ValueOf(none, "3dlomatch_rr")));
  EXPECT_NEAR(ValueOf(none, "rr"), 0.8396825396825397, kTol);
}

}  // namespace
}  // namespace mdreg::metrics
