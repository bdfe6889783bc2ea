// The registry of protocols and what their files share (protocol_util.hpp).
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

#include "metrics/protocol_util.hpp"

namespace mdreg::metrics {

// Each defined in its own file.
const Protocol& MdregProtocol();
const Protocol& AucProtocol();
const Protocol& ImcProtocol();
const Protocol& ThreeDMatchProtocol();
const Protocol& HpatchesProtocol();

const std::vector<Protocol>& Protocols() {
  static const std::vector<Protocol> all = {MdregProtocol(), AucProtocol(), ImcProtocol(), ThreeDMatchProtocol(),
                                            HpatchesProtocol()};
  return all;
}

const Protocol& FindProtocol(const std::string& name) {
  std::string known;
  for (const Protocol& p : Protocols()) {
    if (p.name == name) return p;
    known += (known.empty() ? "" : ", ") + p.name;
  }
  throw std::invalid_argument("unknown metrics protocol '" + name + "' (expected one of: " + known + ")");
}

namespace detail {

Protocol MakeProtocol(std::string name, std::string reference, std::vector<Parameter> parameters,
                      std::vector<Column> (*summarize)(const std::vector<PairRecord>&), bool per_scene,
                      std::vector<std::string> console) {
  Protocol p;
  p.name = std::move(name);
  p.reference = std::move(reference);
  p.parameters = std::move(parameters);
  p.summarize = summarize;
  for (const Column& c : summarize({})) p.columns.push_back(c.name);
  p.per_scene = per_scene;
  for (const std::string& c : console)
    if (std::find(p.columns.begin(), p.columns.end(), c) == p.columns.end())
      throw std::logic_error("protocol " + p.name + ": console column " + c + " is not one of its columns");
  p.console = std::move(console);
  return p;
}

double Mean(const std::vector<double>& v) {
  if (v.empty()) return kNaN;
  double sum = 0;
  for (double x : v) sum += x;
  return sum / static_cast<double>(v.size());
}

double Median(const std::vector<double>& v) {
  if (v.empty()) return kNaN;
  std::vector<double> s = v;
  std::sort(s.begin(), s.end());
  const std::size_t n = s.size();
  return n % 2 ? s[n / 2] : (s[n / 2 - 1] + s[n / 2]) / 2.0;
}

double MeanFinite(const std::vector<double>& v) {
  std::vector<double> finite;
  for (double x : v)
    if (std::isfinite(x)) finite.push_back(x);
  return Mean(finite);
}

std::map<std::string, std::vector<const PairRecord*>> ByScene(const std::vector<PairRecord>& pairs) {
  std::map<std::string, std::vector<const PairRecord*>> scenes;
  for (const PairRecord& p : pairs) scenes[p.scene].push_back(&p);
  return scenes;
}

std::vector<Column> SuccessColumns(const std::vector<PairRecord>& pairs, bool (*success)(const PairRecord&),
                                   bool per_scene) {
  struct Stats {
    double rate, mean_rre, median_rre, mean_rte, median_rte;
  };
  auto stats = [&](const std::vector<const PairRecord*>& group) {
    std::vector<double> rre, rte;
    for (const PairRecord* p : group)
      if (success(*p)) {
        rre.push_back(p->rre_deg);
        rte.push_back(p->rte_m);
      }
    return Stats{group.empty() ? kNaN : static_cast<double>(rre.size()) / static_cast<double>(group.size()), Mean(rre),
                 Median(rre), Mean(rte), Median(rte)};
  };
  std::vector<Stats> parts;
  if (per_scene) {
    for (const auto& [scene, group] : ByScene(pairs)) parts.push_back(stats(group));
  } else {
    std::vector<const PairRecord*> all;
    for (const PairRecord& p : pairs) all.push_back(&p);
    parts.push_back(stats(all));
  }
  std::vector<double> rate, mean_rre, median_rre, mean_rte, median_rte;
  for (const Stats& s : parts) {
    rate.push_back(s.rate);
    mean_rre.push_back(s.mean_rre);
    median_rre.push_back(s.median_rre);
    mean_rte.push_back(s.mean_rte);
    median_rte.push_back(s.median_rte);
  }
  return {{"success", MeanFinite(rate)},
          {"mean_rre_deg", MeanFinite(mean_rre)},
          {"median_rre_deg", MeanFinite(median_rre)},
          {"mean_rte_m", MeanFinite(mean_rte)},
          {"median_rte_m", MeanFinite(median_rte)}};
}

bool PosesUndefined(const std::vector<PairRecord>& pairs) {
  const auto any = [&](bool PairRecord::*flag) {
    return std::any_of(pairs.begin(), pairs.end(), [&](const PairRecord& p) { return p.*flag; });
  };
  return pairs.empty() || (!any(&PairRecord::pose) && any(&PairRecord::ok));
}

std::vector<Column> NanColumns(std::vector<Column> columns) {
  for (Column& c : columns) c.value = kNaN;
  return columns;
}

}  // namespace detail
}  // namespace mdreg::metrics
