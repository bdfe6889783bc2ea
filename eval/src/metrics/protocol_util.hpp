// What the protocol files share: grouping by scene and the statistics the field prints.
#pragma once
#include <map>
#include <string>
#include <vector>

#include "mdreg/metrics.hpp"

namespace mdreg::metrics::detail {

double Mean(const std::vector<double>& v);        // NaN for none
double Median(const std::vector<double>& v);      // np.median: the mean of the two middle values; NaN for none
double MeanFinite(const std::vector<double>& v);  // over the finite values; NaN for none
// The pairs of each scene, scenes in name order.
std::map<std::string, std::vector<const PairRecord*>> ByScene(const std::vector<PairRecord>& pairs);
// The success rate and mean/median RRE and RTE over the successful pairs, pooled or per scene
// (then the mean over scenes; a scene without a successful pair has no RRE/RTE to average).
std::vector<Column> SuccessColumns(const std::vector<PairRecord>& pairs, bool (*success)(const PairRecord&),
                                   bool per_scene);

// True when the pairs give the pose columns nothing to score: there are none, or some were
// estimated and none of them has a pose; each such column is then NaN (NanColumns).
bool PosesUndefined(const std::vector<PairRecord>& pairs);
// The same columns, every value NaN.
std::vector<Column> NanColumns(std::vector<Column> columns);

// A protocol with its columns taken from what summarize returns for no pair.
Protocol MakeProtocol(std::string name, std::string reference, std::vector<Parameter> parameters,
                      std::vector<Column> (*summarize)(const std::vector<PairRecord>&), bool per_scene = false,
                      std::vector<std::string> console = {});

}  // namespace mdreg::metrics::detail
