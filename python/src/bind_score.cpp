// mdreg._core.metrics.score_estimates: estimates made outside mdreg (the peers harness's OpenCV and
// Open3D pipelines), with the matches they were fitted from, scored by mdreg::Score
// (mdreg/score.hpp): the code that scores mdreg's own measures, so that peers and mdreg get every
// per-pair error of eval/METRICS.md from one implementation on the same kind of correspondences.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <Eigen/LU>

#include <cmath>
#include <string>
#include <vector>

#include "convert.hpp"
#include "mdreg/error.hpp"
#include "mdreg/score.hpp"

namespace mdreg::py {

namespace {

constexpr int kFirstOutsideId = 1000;  // measure ids of outside methods (python/mdreg/score.py)
// At most this many matches per array: more than any detector gives on a VGA pair, and a bound on
// what one call allocates.
constexpr pyb::ssize_t kMaxMatches = 10'000'000;

template <int D>
std::vector<Eigen::Matrix<float, D, 1>> Rows(pyb::handle obj, const std::string& what) {
  pyb::buffer_info info;
  const pyb::object keep = ContiguousArray(obj, "float64", {-1, D}, what, &info);
  if (info.shape[0] > kMaxMatches)
    throw Error(what + ": " + std::to_string(info.shape[0]) + " rows, at most " + std::to_string(kMaxMatches));
  const double* p = static_cast<const double*>(info.ptr);
  std::vector<Eigen::Matrix<float, D, 1>> out(static_cast<std::size_t>(info.shape[0]));
  constexpr double kMaxCoordinate = 1e9;  // px or m: beyond, not a match (and no float would hold it)
  for (std::size_t i = 0; i < out.size(); ++i)
    for (int k = 0; k < D; ++k) {
      const double v = p[D * i + k];
      if (!(std::abs(v) <= kMaxCoordinate))
        throw Error(what + ": row " + std::to_string(i) + " holds " + std::to_string(v) +
                    ", expected finite coordinates (|x| <= 1e9)");
      out[i][k] = static_cast<float>(v);
    }
  return out;
}

// Strict values: a str is a str, a bool is True or False (numpy's too), never 1 or "yes".
std::string Text(pyb::handle v, const std::string& what) {
  if (!pyb::isinstance<pyb::str>(v)) throw Error(what + ": expected a str, got " + std::string(pyb::repr(v)));
  return v.cast<std::string>();
}
bool Flag(pyb::handle v, const std::string& what) {
  const std::string type = pyb::str(pyb::type::handle_of(v).attr("__name__"));
  if (!PyBool_Check(v.ptr()) && type != "bool_" && type != "bool")
    throw Error(what + ": expected True or False, got " + std::string(pyb::repr(v)));
  return pyb::bool_(pyb::reinterpret_borrow<pyb::object>(v));
}
// A pose the scorer can take: a rotation (|R^T R - I| <= 1e-6, det +1, as score.py checks an
// estimates file's T rows) and the bottom row 0 0 0 1.
constexpr double kOrthonormalTol = 1e-6;
void CheckRigid(const Eigen::Matrix4d& T, const std::string& what) {
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const double off = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (!(off <= kOrthonormalTol))
    throw Error(what + ": the rotation is not orthonormal (max |R^T R - I| = " + std::to_string(off) + ")");
  if (!(R.determinant() > 0))
    throw Error(what + ": the rotation is a reflection (det " + std::to_string(R.determinant()) + ")");
  if (T.row(3) != Eigen::RowVector4d(0, 0, 0, 1)) throw Error(what + ": the bottom row is not 0 0 0 1");
}

// One estimate from its dict; every key is known, the paired arrays are the same length.
MeasureEstimate EstimateFromDict(const pyb::dict& d, std::size_t index, MotionModel motion) {
  const std::string where = "estimates[" + std::to_string(index) + "]";
  MeasureEstimate e;
  e.measure_id = kFirstOutsideId + static_cast<int>(index);
  bool named = false, have_ok = false, have_modality = false, have_T = false, have_H = false;
  bool have_mutual_b = false;
  for (const auto& [key, value] : d) {
    const std::string k = pyb::str(key);
    const std::string what = where + "['" + k + "']";
    if (k == "measure") {
      e.measure = Text(value, what);
      named = !e.measure.empty();
    } else if (k == "modality") {
      const std::string m = Text(value, what);
      if (m != "2d" && m != "3d" && m != "other")
        throw Error(what + ": expected '2d', '3d' or 'other', got '" + m + "'");
      // other: an estimate without matches of one modality (score's outside rows); Score does not read it.
      e.modality = m == "2d" ? Modality::k2D : m == "3d" ? Modality::k3D : Modality::kFused;
      have_modality = true;
    } else if (k == "ok") {
      e.ok = Flag(value, what);
      have_ok = true;
    } else if (k == "reason") {
      e.reason = Text(value, what);
    } else if (k == "T_sample_from_a") {
      if (!value.is_none()) {
        e.T_b_from_a = MatrixFromNumpy(value, 4, 4, what);
        have_T = true;
        if (e.T_b_from_a.allFinite()) CheckRigid(e.T_b_from_a, what);
      }
    } else if (k == "H_sample_from_a") {
      if (!value.is_none()) {
        e.H_b_from_a = MatrixFromNumpy(value, 3, 3, what);
        have_H = true;
      }
    } else if (k == "rotation_deg") {  // the in-plane angle: the headline on a rotation sample
      if (PyBool_Check(value.ptr()) || !PyNumber_Check(value.ptr()) || pyb::isinstance<pyb::str>(value))
        throw Error(what + ": expected a number, got " + std::string(pyb::repr(value)));
      e.rotation_deg = pyb::float_(pyb::reinterpret_borrow<pyb::object>(value));
      if (!std::isfinite(e.rotation_deg)) throw Error(what + ": expected a finite angle (deg)");
    } else if (k == "measure_id") {
      if (!pyb::isinstance<pyb::int_>(value) || PyBool_Check(value.ptr()))
        throw Error(what + ": expected an integer, got " + std::string(pyb::repr(value)));
      const long long id = value.cast<long long>();
      if (id < kFirstOutsideId || id > 1'000'000)
        throw Error(what + ": " + std::to_string(id) + " is not an outside method's id (1000 .. 1000000)");
      e.measure_id = static_cast<int>(id);
    } else if (k == "details") {  // provenance: where the estimate came from
      if (!pyb::isinstance<pyb::dict>(value)) throw Error(what + ": expected a dict");
      e.details = JsonFromPython(value);
    } else if (k == "match_px_a") {
      e.match_px_a = Rows<2>(value, what);
    } else if (k == "match_px_b") {
      e.match_px_b = Rows<2>(value, what);
    } else if (k == "match_m_a") {
      e.match_m_a = Rows<3>(value, what);
    } else if (k == "match_m_b") {
      e.match_m_b = Rows<3>(value, what);
    } else if (k == "mutual_m_a") {
      e.mutual_m_a = Rows<3>(value, what);
      e.has_mutual_matches = true;
    } else if (k == "mutual_m_b") {
      e.mutual_m_b = Rows<3>(value, what);
      have_mutual_b = true;
    } else {
      throw Error(where + ": unknown key '" + k +
                  "' (expected measure, measure_id, modality, ok, reason, details, T_sample_from_a, H_sample_from_a, "
                  "rotation_deg, match_px_a/b, match_m_a/b, mutual_m_a/b)");
    }
  }
  if (!named) throw Error(where + ": no 'measure' name");
  if (!have_ok) throw Error(where + ": no 'ok' (True: the estimate is a pose; False: it failed)");
  if (!have_modality) throw Error(where + ": no 'modality' ('2d', '3d' or 'other')");
  if (e.ok && have_H && !(e.H_b_from_a.allFinite() && e.H_b_from_a(2, 2) != 0))
    throw Error(where + "['H_sample_from_a']: expected a finite homography with H22 != 0");
  if (e.modality == Modality::kFused &&
      !(e.match_px_a.empty() && e.match_m_a.empty() && !e.has_mutual_matches && !have_mutual_b))
    throw Error(where + ": modality 'other' has no matches to score (give '2d' or '3d' with them)");
  if (e.match_px_a.size() != e.match_px_b.size())
    throw Error(where + ": " + std::to_string(e.match_px_a.size()) + " match_px_a rows against " +
                std::to_string(e.match_px_b.size()) + " match_px_b rows");
  if (e.match_m_a.size() != e.match_m_b.size())
    throw Error(where + ": " + std::to_string(e.match_m_a.size()) + " match_m_a rows against " +
                std::to_string(e.match_m_b.size()) + " match_m_b rows");
  if (e.has_mutual_matches != have_mutual_b || e.mutual_m_a.size() != e.mutual_m_b.size())
    throw Error(where + ": mutual_m_a and mutual_m_b go together, with as many rows");
  if (e.ok && motion == MotionModel::kSixDof && !e.T_b_from_a.allFinite())
    throw Error(where + ": ok without a finite 4 x 4 T_sample_from_a (the headline of a 6-DoF sample)");
  if (e.ok && motion == MotionModel::kInPlane && !std::isfinite(e.rotation_deg))
    throw Error(where + ": ok without a rotation_deg (the headline of a rotation sample)");
  if (e.ok && have_T && !e.T_b_from_a.allFinite())
    throw Error(where + "['T_sample_from_a']: not finite (give None for no pose)");
  e.has_pose = e.ok && e.T_b_from_a.allFinite();
  if (!e.ok) {
    e.T_b_from_a.setConstant(kNoValue);
    e.H_b_from_a.setConstant(kNoValue);
    e.rotation_deg = kNoValue;
  }
  // Outside: no time or inlier rate is known (NaN, not 0).
  e.seconds = kNoValue;
  e.inlier_rate = kNoValue;
  e.correspondences = e.modality == Modality::k2D ? e.match_px_a.size() : e.match_m_a.size();
  return e;
}

}  // namespace

void DefineScore(pyb::module_& parent) {
  pyb::module_ m = parent.attr("metrics").cast<pyb::module_>();
  m.def(
      "score_estimates",
      [](const SceneRecord& scene, const SampleRecord& sample, const pyb::list& estimates, std::uint64_t random_seed) {
        Registration r;
        r.motion = SampleMotion(sample.kind);
        if (sample.scene != scene.name)
          throw Error("score_estimates: sample " + sample.Id() + " is not of scene '" + scene.name + "'");
        r.seed_key = sample.Id();
        r.random_seed = random_seed;
        for (std::size_t i = 0; i < estimates.size(); ++i)
          r.measures.push_back(EstimateFromDict(estimates[i].cast<pyb::dict>(), i, r.motion));
        SampleResult out;
        {
          pyb::gil_scoped_release release;
          out = Score(scene, sample, r);
        }
        // What Score records of mdreg's own estimators means nothing for an outside one.
        for (MeasureResult& m : out.measures)
          for (const char* k : {"keypoints_a", "keypoints_b", "residual_rms", "inlier_spread", "random_seed"})
            m.details.erase(k);
        out.seconds = kNoValue;  // no evaluator time
        return out;
      },
      pyb::arg("scene"), pyb::arg("sample"), pyb::arg("estimates"), pyb::arg("random_seed"),
      "Outside estimates on one sample scored by mdreg::Score, as mdreg-eval scores its measures "
      "(a SampleResult, one MeasureResult per estimate). estimates: dicts with measure, modality ('2d', '3d' or "
      "'other'), ok, and optionally measure_id (1000 ..), reason, details (provenance), T_sample_from_a (4 x 4; the "
      "headline "
      "of a 6-DoF sample), rotation_deg (the headline of a rotation sample), H_sample_from_a (3 x 3), and the "
      "matches: match_px_a/b (N, 2) px for 2D, match_m_a/b "
      "(N, 3) m for 3D, mutual_m_a/b (M, 3) every mutual match of a 3D descriptor. random_seed: run.random_seed "
      "(the 3dmatch ground-truth correspondences are drawn from it and the sample id, as mdreg-eval draws them).");
}

}  // namespace mdreg::py
