// The per-row curves of results, named once for the writer (results.h5 /rows/<name>, N x width,
// NaN where a row has none; the part JSON's arrays) and both readers (result_json.cpp,
// result_rows.cpp): a row has none (empty) or `width` fractions in [0, 1].
#pragma once
#include <cstddef>
#include <vector>

#include "mdreg/eval.hpp"
#include "mdreg/metrics.hpp"

namespace mdreg {

struct RowCurve {
  const char* name;
  std::vector<double> MeasureResult::*field;
  std::size_t width;
};

inline const std::vector<RowCurve>& RowCurves() {
  static const std::vector<RowCurve> k = {
      // hpatches: the MMA at 1..10 px over all mutual nearest neighbours (2D descriptors)
      {"mma_mutual_px", &MeasureResult::mma_mutual_px, metrics::kHpatchesThresholdsPx.size()},
      // 3dmatch: the IR at tau1 = 1..20 cm over all mutual matches (3D descriptors)
      {"ir_mutual_tau1", &MeasureResult::ir_mutual_tau1, static_cast<std::size_t>(metrics::kTau1GridCm)},
      // mdreg: the fraction of a 2D measure's best-K matches within 1, 3, 5, 10 px
      {"bestk_fraction_px", &MeasureResult::bestk_fraction_px, metrics::kBestkThresholdsPx.size()},
  };
  return k;
}

// Results written before bestk_fraction_px was typed kept the fractions in the details
// (gt_match_fraction_px: {"1": f, "3": f, "5": f, "10": f}); empty without them.
inline std::vector<double> BestkFromDetails(const Json& details) {
  std::vector<double> out;
  if (!details.is_object() || !details.contains("gt_match_fraction_px")) return out;
  const Json& f = details["gt_match_fraction_px"];
  for (const char* t : {"1", "3", "5", "10"})
    out.push_back(f.contains(t) && f[t].is_number() ? f[t].get<double>() : 0.0);
  return out;
}

}  // namespace mdreg
