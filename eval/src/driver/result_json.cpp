// The batch part format: a SampleResult as lossless JSON (mdreg/results.hpp).
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "mdreg/error.hpp"
#include "mdreg/metrics.hpp"
#include "mdreg/results.hpp"
#include "row_curves.hpp"

namespace mdreg {

namespace {

Json Number(double v) { return std::isnan(v) ? Json(nullptr) : Json(v); }
// Read strictly: a number (or null for NaN), never a boolean or a string; counts are integers >= 0,
// never a negative or fractional number wrapped or truncated.
[[noreturn]] void Bad(const std::string& what, const Json& j) {
  throw Error("not a SampleResult JSON: expected " + what + ", got " + j.dump());
}
double Number(const Json& j) {
  if (j.is_null()) return std::nan("");
  if (!j.is_number()) Bad("a number or null", j);
  return j.get<double>();
}
std::size_t Count(const Json& j) {
  if (!j.is_number_unsigned()) Bad("a count (an integer >= 0)", j);
  return j.get<std::size_t>();
}
int Int(const Json& j) {
  if (!j.is_number_integer()) Bad("an integer", j);
  const std::int64_t v = j.get<std::int64_t>();
  if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max()) Bad("an int", j);
  return static_cast<int>(v);
}

// A per-row curve of fractions (row_curves.hpp): none, or `width` numbers in
// [0, 1]. A key absent (written before the curve) is none.
void ReadCurve(const Json& mj, const char* key, std::size_t width, std::vector<double>* out) {
  if (!mj.contains(key)) return;
  const Json& v = mj.at(key);
  if (!v.is_array() || !(v.empty() || v.size() == width))
    Bad(std::string(key) + " as an array of " + std::to_string(width) + " numbers or none", v);
  for (const Json& x : v) {
    out->push_back(Number(x));
    if (!(out->back() >= 0 && out->back() <= 1)) Bad(std::string(key) + " of fractions in [0, 1]", v);
  }
}

Json Numbers(const std::vector<double>& v) {
  Json a = Json::array();
  for (double x : v) a.push_back(Number(x));
  return a;
}

template <int R, int C>
Json MatrixJson(const Eigen::Matrix<double, R, C>& m) {
  Json a = Json::array();
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) a.push_back(Number(m(r, c)));
  return a;
}
template <int R, int C>
Eigen::Matrix<double, R, C> MatrixFromJson(const Json& a) {
  if (!a.is_array() || a.size() != static_cast<std::size_t>(R * C))
    Bad("a " + std::to_string(R) + "x" + std::to_string(C) + " matrix as " + std::to_string(R * C) + " numbers", a);
  Eigen::Matrix<double, R, C> m;
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) m(r, c) = Number(a.at(r * C + c));
  return m;
}

}  // namespace

Json SampleResultToJson(const SampleResult& r) {
  Json j = {{"scene", r.scene},
            {"sample", r.sample},
            {"gt", ToString(r.gt)},
            {"rotation_deg", Number(r.rotation_deg)},
            {"reference_angle_deg", Number(r.reference_angle_deg)},
            {"seconds", Number(r.seconds)},
            {"kind", ToString(r.kind)},
            {"overlap", Number(r.overlap)},
            {"view_angle_deg", Number(r.view_angle_deg)},
            {"gt_translation_m", Number(r.gt_translation_m)}};
  Json measures = Json::array();
  for (const auto& m : r.measures) {
    measures.push_back({{"measure_id", m.measure_id},
                        {"measure", m.measure},
                        {"ok", m.ok},
                        {"reason", m.reason},
                        {"computed_rotation_deg", Number(m.computed_rotation_deg)},
                        {"error_deg", Number(m.error_deg)},
                        {"abs_error_deg", Number(m.abs_error_deg)},
                        {"correspondences", m.correspondences},
                        {"inliers", m.inliers},
                        {"inlier_rate", Number(m.inlier_rate)},
                        {"iterations", m.iterations},
                        {"seconds", Number(m.seconds)},
                        {"T_sample_from_a", MatrixJson(m.T_sample_from_a)},
                        {"H_sample_from_a", MatrixJson(m.H_sample_from_a)},
                        {"details", m.details},
                        {"rre_deg", Number(m.rre_deg)},
                        {"rte_m", Number(m.rte_m)},
                        {"rmse_m", Number(m.rmse_m)},
                        {"ir_gt", Number(m.ir_gt)},
                        {"superglue_error_deg", Number(m.superglue_error_deg)},
                        {"imc_error_deg", Number(m.imc_error_deg)},
                        {"info_error_m2", Number(m.info_error_m2)},
                        {"ir_mutual", Number(m.ir_mutual)}});
    for (const RowCurve& c : RowCurves()) measures.back()[c.name] = Numbers(m.*c.field);
  }
  j["measures"] = measures;
  return j;
}

SampleResult SampleResultFromJson(const Json& j) {
  try {
    SampleResult r;
    r.scene = j.at("scene").get<std::string>();
    r.sample = j.at("sample").get<std::string>();
    r.gt = ParseGroundTruth(j.at("gt").get<std::string>());
    r.rotation_deg = Number(j.at("rotation_deg"));
    r.reference_angle_deg = Number(j.at("reference_angle_deg"));
    r.seconds = Number(j.at("seconds"));
    // Written before the 6-DoF metrics (an older batch's part files): a rotation sample without them.
    if (j.contains("kind")) {
      const std::string kind = j.at("kind").get<std::string>();
      try {
        r.kind = ParseSampleKind(kind);
      } catch (const Error& e) {
        throw Error(std::string("not a SampleResult JSON: ") + e.what());
      }
      r.overlap = Number(j.at("overlap"));
      r.view_angle_deg = Number(j.at("view_angle_deg"));
      r.gt_translation_m = Number(j.at("gt_translation_m"));
    }
    if (!j.at("measures").is_array()) Bad("measures as an array", j.at("measures"));
    for (const auto& mj : j.at("measures")) {
      MeasureResult m;
      m.measure_id = Int(mj.at("measure_id"));
      m.measure = mj.at("measure").get<std::string>();
      m.ok = mj.at("ok").get<bool>();
      m.reason = mj.at("reason").get<std::string>();
      m.computed_rotation_deg = Number(mj.at("computed_rotation_deg"));
      m.error_deg = Number(mj.at("error_deg"));
      m.abs_error_deg = Number(mj.at("abs_error_deg"));
      m.correspondences = Count(mj.at("correspondences"));
      m.inliers = Count(mj.at("inliers"));
      m.inlier_rate = Number(mj.at("inlier_rate"));
      m.iterations = Int(mj.at("iterations"));
      m.seconds = Number(mj.at("seconds"));
      m.T_sample_from_a = MatrixFromJson<4, 4>(mj.at("T_sample_from_a"));
      m.H_sample_from_a = MatrixFromJson<3, 3>(mj.at("H_sample_from_a"));
      m.details = mj.at("details");
      if (mj.contains("rre_deg")) {
        m.rre_deg = Number(mj.at("rre_deg"));
        m.rte_m = Number(mj.at("rte_m"));
        m.rmse_m = Number(mj.at("rmse_m"));
        m.ir_gt = Number(mj.at("ir_gt"));
      }
      // Written before metrics_version 2 (an older batch's part files): no protocol errors.
      if (mj.contains("superglue_error_deg")) {
        m.superglue_error_deg = Number(mj.at("superglue_error_deg"));
        m.imc_error_deg = Number(mj.at("imc_error_deg"));
        m.info_error_m2 = Number(mj.at("info_error_m2"));
      }
      if (mj.contains("ir_mutual")) m.ir_mutual = Number(mj.at("ir_mutual"));
      for (const RowCurve& c : RowCurves()) ReadCurve(mj, c.name, c.width, &(m.*c.field));
      // Written before the typed field (an older batch's part files): the fractions from the details.
      if (!mj.contains("bestk_fraction_px")) m.bestk_fraction_px = BestkFromDetails(m.details);
      r.measures.push_back(std::move(m));
    }
    return r;
  } catch (const Json::exception& e) {
    throw Error(std::string("not a SampleResult JSON: ") + e.what());
  }
}

}  // namespace mdreg
