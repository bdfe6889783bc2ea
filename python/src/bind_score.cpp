// mdreg._core.metrics.score_estimates: estimates made outside mdreg (the peers harness's OpenCV and
// Open3D pipelines), with the matches they were fitted from, scored by mdreg::Score
// (mdreg/score.hpp): the code that scores mdreg's own measures, so that peers and mdreg get every
// per-pair error of eval/METRICS.md from one implementation on the same kind of correspondences.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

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

// One estimate from its dict; every key is known, the paired arrays are the same length.
MeasureEstimate EstimateFromDict(const pyb::dict& d, std::size_t index) {
  const std::string where = "estimates[" + std::to_string(index) + "]";
  MeasureEstimate e;
  e.measure_id = kFirstOutsideId + static_cast<int>(index);
  bool named = false;
  bool have_mutual_b = false;
  for (const auto& [key, value] : d) {
    const std::string k = pyb::str(key);
    const std::string what = where + "['" + k + "']";
    if (k == "measure") {
      e.measure = value.cast<std::string>();
      named = !e.measure.empty();
    } else if (k == "modality") {
      const std::string m = value.cast<std::string>();
      if (m != "2d" && m != "3d") throw Error(what + ": expected '2d' or '3d', got '" + m + "'");
      e.modality = m == "2d" ? Modality::k2D : Modality::k3D;
    } else if (k == "ok") {
      e.ok = value.cast<bool>();
    } else if (k == "reason") {
      e.reason = value.cast<std::string>();
    } else if (k == "T_sample_from_a") {
      if (!value.is_none()) e.T_b_from_a = MatrixFromNumpy(value, 4, 4, what);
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
                  "' (expected measure, modality, ok, reason, T_sample_from_a, match_px_a/b, match_m_a/b, "
                  "mutual_m_a/b)");
    }
  }
  if (!named) throw Error(where + ": no 'measure' name");
  if (e.match_px_a.size() != e.match_px_b.size())
    throw Error(where + ": " + std::to_string(e.match_px_a.size()) + " match_px_a rows against " +
                std::to_string(e.match_px_b.size()) + " match_px_b rows");
  if (e.match_m_a.size() != e.match_m_b.size())
    throw Error(where + ": " + std::to_string(e.match_m_a.size()) + " match_m_a rows against " +
                std::to_string(e.match_m_b.size()) + " match_m_b rows");
  if (e.has_mutual_matches != have_mutual_b || e.mutual_m_a.size() != e.mutual_m_b.size())
    throw Error(where + ": mutual_m_a and mutual_m_b go together, with as many rows");
  if (e.ok && !e.T_b_from_a.allFinite()) throw Error(where + ": ok without a finite 4 x 4 T_sample_from_a");
  e.has_pose = e.ok;
  if (!e.ok) e.T_b_from_a.setConstant(kNoValue);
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
        if (r.motion != MotionModel::kSixDof)
          throw Error("score_estimates: " + sample.Id() + " is a " + ToString(sample.kind) +
                      " sample; only 6-DoF samples are scored from a pose");
        if (sample.scene != scene.name)
          throw Error("score_estimates: sample " + sample.Id() + " is not of scene '" + scene.name + "'");
        r.seed_key = sample.Id();
        r.random_seed = random_seed;
        for (std::size_t i = 0; i < estimates.size(); ++i)
          r.measures.push_back(EstimateFromDict(estimates[i].cast<pyb::dict>(), i));
        pyb::gil_scoped_release release;
        return Score(scene, sample, r);
      },
      pyb::arg("scene"), pyb::arg("sample"), pyb::arg("estimates"), pyb::arg("random_seed"),
      "Outside estimates on one 6-DoF sample scored by mdreg::Score, as mdreg-eval scores its measures "
      "(a SampleResult, one MeasureResult per estimate). estimates: dicts with measure, modality ('2d' or '3d'), "
      "ok, reason, T_sample_from_a (4 x 4), and the matches: match_px_a/b (N, 2) px for 2D, match_m_a/b "
      "(N, 3) m for 3D, mutual_m_a/b (M, 3) every mutual match of a 3D descriptor. random_seed: run.random_seed "
      "(the 3dmatch ground-truth correspondences are drawn from it and the sample id, as mdreg-eval draws them).");
}

}  // namespace mdreg::py
