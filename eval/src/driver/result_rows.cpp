// Results rows (results.h5's /rows, or results.csv's columns) back as SampleResults: the typed
// inverse of the writer in results_io.cpp, for `score --merge-into` and for summarising results
// read without their summary (python/mdreg/score.py, results.py).
#include <algorithm>
#include <cmath>
#include <map>
#include <string>
#include <utility>

#include "mdreg/error.hpp"
#include "mdreg/metrics.hpp"
#include "mdreg/results.hpp"
#include "row_curves.hpp"

namespace mdreg {

namespace {

// The per-measure number columns and the field each fills. Absent columns stay NaN: a results.csv
// has no curves, results of metrics_version 1 no protocol errors.
using Field = double MeasureResult::*;
const std::vector<std::pair<const char*, Field>>& MeasureNumbers() {
  static const std::vector<std::pair<const char*, Field>> k = {
      {"computed_rotation_deg", &MeasureResult::computed_rotation_deg},
      {"error_deg", &MeasureResult::error_deg},
      {"abs_error_deg", &MeasureResult::abs_error_deg},
      {"inlier_rate", &MeasureResult::inlier_rate},
      {"seconds", &MeasureResult::seconds},
      {"rre_deg", &MeasureResult::rre_deg},
      {"rte_m", &MeasureResult::rte_m},
      {"rmse_m", &MeasureResult::rmse_m},
      {"ir_gt", &MeasureResult::ir_gt},
      {"superglue_error_deg", &MeasureResult::superglue_error_deg},
      {"imc_error_deg", &MeasureResult::imc_error_deg},
      {"info_error_m2", &MeasureResult::info_error_m2},
      {"ir_mutual", &MeasureResult::ir_mutual},
  };
  return k;
}

constexpr const char* kRequiredStrings[] = {"scene", "sample", "gt", "measure", "status", "reason"};
constexpr const char* kRequiredNumbers[] = {
    "rotation_deg",          "reference_angle_deg", "measure_id",    "correspondences", "inliers", "iterations",
    "computed_rotation_deg", "error_deg",           "abs_error_deg", "inlier_rate",     "seconds"};

[[noreturn]] void Bad(const ResultRows& rows, const std::string& what) { throw Error(rows.source + ": " + what); }

// A count or id stored as a number: integral and in range, never wrapped.
template <class T>
T Integer(const ResultRows& rows, const std::string& column, std::size_t i, double v, double lo, double hi) {
  if (!(v >= lo && v <= hi) || std::floor(v) != v)
    Bad(rows, "/rows/" + column + " row " + std::to_string(i) + " is " + std::to_string(v) +
                  ", expected an integer in [" + std::to_string(static_cast<long long>(lo)) + ", " +
                  std::to_string(static_cast<long long>(hi)) + "]");
  return static_cast<T>(v);
}

}  // namespace

std::vector<SampleResult> SampleResultsFromRows(const ResultRows& rows) {
  const std::size_t n = rows.n;
  auto length = [&](const std::string& name, std::size_t got) {
    if (got != n) Bad(rows, "/rows/" + name + " has " + std::to_string(got) + " rows, expected " + std::to_string(n));
  };
  for (const auto& [name, v] : rows.strings) length(name, v.size());
  for (const auto& [name, v] : rows.numbers) length(name, v.size());
  for (const char* name : kRequiredStrings)
    if (!rows.strings.count(name)) Bad(rows, std::string("no /rows/") + name + " (strings)");
  for (const char* name : kRequiredNumbers)
    if (!rows.numbers.count(name)) Bad(rows, std::string("no /rows/") + name + " (numbers)");
  if (!rows.T_sample_from_a.empty()) length("T_sample_from_a", rows.T_sample_from_a.size());
  if (!rows.H_sample_from_a.empty()) length("H_sample_from_a", rows.H_sample_from_a.size());
  if (!rows.details.empty()) length("details_json", rows.details.size());
  for (const auto& [name, c] : rows.curves) {
    length(name, c.size());
    if (std::none_of(RowCurves().begin(), RowCurves().end(), [&](const RowCurve& k) { return name == k.name; }))
      Bad(rows, "unknown per-row curve /rows/" + name);
  }
  auto str = [&](const char* name, std::size_t i) -> const std::string& { return rows.strings.at(name)[i]; };
  auto num = [&](const char* name, std::size_t i) { return rows.numbers.at(name)[i]; };
  auto opt = [&](const char* name, std::size_t i) {
    const auto it = rows.numbers.find(name);
    return it == rows.numbers.end() ? std::nan("") : it->second[i];
  };
  const bool has_kind = rows.strings.count("kind") > 0;
  std::vector<SampleResult> out;
  std::map<std::pair<std::string, std::string>, std::size_t> index;
  for (std::size_t i = 0; i < n; ++i) {
    SampleResult head;
    head.scene = str("scene", i);
    head.sample = str("sample", i);
    try {
      head.gt = ParseGroundTruth(str("gt", i));
      if (has_kind) head.kind = ParseSampleKind(rows.strings.at("kind")[i]);
    } catch (const Error& e) {
      Bad(rows, "row " + std::to_string(i) + ": " + e.what());
    }
    head.rotation_deg = num("rotation_deg", i);
    head.reference_angle_deg = num("reference_angle_deg", i);
    head.overlap = opt("overlap", i);
    head.view_angle_deg = opt("view_angle_deg", i);
    head.gt_translation_m = opt("gt_translation_m", i);
    head.seconds = opt("sample_seconds", i);
    const auto key = std::make_pair(head.scene, head.sample);
    auto found = index.find(key);
    if (found == index.end()) {
      found = index.emplace(key, out.size()).first;
      out.push_back(head);
    } else {
      const SampleResult& s = out[found->second];
      // NaN-aware: a sample's rows agree on what describes the sample (the writer repeats it).
      auto same = [](double a, double b) { return a == b || (std::isnan(a) && std::isnan(b)); };
      if (s.gt != head.gt || s.kind != head.kind || !same(s.rotation_deg, head.rotation_deg) ||
          !same(s.reference_angle_deg, head.reference_angle_deg) || !same(s.seconds, head.seconds) ||
          !same(s.overlap, head.overlap) || !same(s.view_angle_deg, head.view_angle_deg) ||
          !same(s.gt_translation_m, head.gt_translation_m))
        Bad(rows, "row " + std::to_string(i) + " of sample " + head.scene + "/" + head.sample +
                      " disagrees with the sample's earlier rows on gt, kind, rotation_deg, reference_angle_deg, "
                      "overlap, view_angle_deg, gt_translation_m or sample_seconds");
    }
    MeasureResult m;
    m.measure_id = Integer<int>(rows, "measure_id", i, num("measure_id", i), 0, 2147483647.0);
    m.measure = str("measure", i);
    const std::string& status = str("status", i);
    if (status != "ok" && status != "failed")
      Bad(rows, "/rows/status row " + std::to_string(i) + " is '" + status + "', expected ok or failed");
    m.ok = status == "ok";
    m.reason = str("reason", i);
    constexpr double kMaxCount = 9007199254740992.0;  // 2^53: every count a double holds exactly
    m.correspondences = Integer<std::size_t>(rows, "correspondences", i, num("correspondences", i), 0, kMaxCount);
    m.inliers = Integer<std::size_t>(rows, "inliers", i, num("inliers", i), 0, kMaxCount);
    m.iterations = Integer<int>(rows, "iterations", i, num("iterations", i), 0, 2147483647.0);
    for (const auto& [name, field] : MeasureNumbers()) m.*field = opt(name, i);
    if (!rows.T_sample_from_a.empty()) m.T_sample_from_a = rows.T_sample_from_a[i];
    if (!rows.H_sample_from_a.empty()) m.H_sample_from_a = rows.H_sample_from_a[i];
    for (const RowCurve& c : RowCurves()) {
      const auto it = rows.curves.find(c.name);
      if (it == rows.curves.end()) continue;
      const std::vector<double>& curve = it->second[i];
      bool fractions = curve.empty() || curve.size() == c.width;
      for (double v : curve) fractions &= v >= 0 && v <= 1;
      if (!fractions)
        Bad(rows, "/rows/" + std::string(c.name) + " row " + std::to_string(i) + ": expected none (all NaN) or " +
                      std::to_string(c.width) + " fractions in [0, 1]");
      m.*c.field = curve;
    }
    if (!rows.details.empty()) {
      if (!rows.details[i].is_object())
        Bad(rows, "/rows/details_json row " + std::to_string(i) + " is not a JSON object");
      m.details = rows.details[i];
      // Results written before bestk_fraction_px was a column keep the fractions in the details.
      if (m.bestk_fraction_px.empty()) m.bestk_fraction_px = BestkFromDetails(m.details);
    }
    out[found->second].measures.push_back(std::move(m));
  }
  return out;
}

}  // namespace mdreg
