// The driver's side of the configuration: its fields by key, measure lists, --set, seeds. The
// sections themselves are eval_config.hpp.
#pragma once
#include <cstdint>
#include <string>
#include <type_traits>
#include <variant>
#include <vector>

#include "eval_config.hpp"

namespace mdreg {

// Every configuration field, "section.field", from the structs' VisitFields, in section order.
std::vector<Field> Fields(EvalConfig::Impl& impl);

// Measure ids selected by run.measures (sorted; "all": every registered measure).
std::vector<int> SelectedMeasures(const RunOptions& run);
// A comma list of registered measure names or ids, sorted and deduplicated; "all" is every
// registered measure. Throws mdreg::Error naming `key` for an unknown or repeated entry, and for
// an empty list unless allow_empty.
std::vector<int> ParseMeasureList(const std::string& list, const std::string& key, bool allow_empty);
// The command lines' --set KEY=VALUE items (mdreg-eval and `mdreg-eval register`), applied in
// order; throws mdreg::Error for an item without '=' or a bad key or value.
void ApplySets(EvalConfig* config, const std::vector<std::string>& sets);
// Per-sample, per-measure seed, independent of thread count and evaluation order.
std::uint64_t DeriveSeed(std::uint64_t base, const std::string& sample_id, int measure_id);

}  // namespace mdreg
