// hpatches (D2-Net's HPatches notebook, mihaidusmanu/d2-net 0a3356c6991c634ef4cce3ea6e07115202fb99a1,
// hpatches_sequences/
// HPatches-Sequences-Matching-Benchmark.ipynb benchmark_features): the fraction of a pair's
// matches within each pixel threshold. Not yet a protocol of the summary: it needs the mutual
// nearest neighbours of all keypoints, which the evaluator does not keep (eval/METRICS.md).
#include <cmath>

#include "metrics/protocol_util.hpp"

namespace mdreg::metrics {

std::vector<double> MatchAccuracy(const std::vector<double>& errors_px, const std::vector<double>& thresholds_px) {
  std::vector<double> acc;
  for (double t : thresholds_px) acc.push_back(errors_px.empty() ? 0.0 : FractionWithin(errors_px, t));
  return acc;
}

}  // namespace mdreg::metrics
