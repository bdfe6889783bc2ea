// The hpatches protocol (D2-Net's HPatches notebook, mihaidusmanu/d2-net
// 0a3356c6991c634ef4cce3ea6e07115202fb99a1, hpatches_sequences/
// HPatches-Sequences-Matching-Benchmark.ipynb benchmark_features): per pair, the fraction of the
// mutual nearest neighbours of all keypoints whose ground-truth error is within each of 1..10 px;
// the summary is the mean of that over pairs (the notebook's i_err / (n_i * 5) with every pair of a
// sequence counted once). A pair without a match counts 0 (the notebook's dist = [inf]). The
// reference registers no pose, so the protocol has no success or RRE/RTE columns.
#include <cmath>
#include <string>

#include "metrics/protocol_util.hpp"

namespace mdreg::metrics {

std::vector<double> MatchAccuracy(const std::vector<double>& errors_px, const std::vector<double>& thresholds_px) {
  std::vector<double> acc;
  for (double t : thresholds_px) acc.push_back(errors_px.empty() ? 0.0 : FractionWithin(errors_px, t));
  return acc;
}

namespace {

std::vector<Column> Summarize(const std::vector<PairRecord>& pairs) {
  const std::size_t n = kHpatchesThresholdsPx.size();
  std::vector<std::vector<double>> at(n);
  for (const PairRecord& p : pairs)
    if (p.mma_mutual_px.size() == n)
      for (std::size_t k = 0; k < n; ++k) at[k].push_back(p.mma_mutual_px[k]);
  std::vector<Column> out;
  for (std::size_t k = 0; k < n; ++k)
    out.push_back({"mma_" + std::to_string(static_cast<int>(kHpatchesThresholdsPx[k])) + "px", detail::Mean(at[k])});
  return out;
}

}  // namespace

const Protocol& HpatchesProtocol() {
  static const Protocol p =
      detail::MakeProtocol("hpatches",
                           "mihaidusmanu/d2-net 0a3356c6991c634ef4cce3ea6e07115202fb99a1 "
                           "hpatches_sequences/HPatches-Sequences-Matching-Benchmark.ipynb benchmark_features",
                           {{"thresholds_px", kHpatchesThresholdsPx}}, Summarize);
  return p;
}

}  // namespace mdreg::metrics
