
#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <limits>
#include <sstream>

#include "config_internal.hpp"
#include "mdreg/error.hpp"
#include "mdreg/fields.hpp"
#include "mdreg/files.hpp"

namespace mdreg {

void RunOptions::Check() const {
  if (!(plugin_timeout_s > 0 && plugin_timeout_s <= kMaxPluginTimeoutS))
    throw Error("run.plugin_timeout_s must be in (0, " + std::to_string(static_cast<int>(kMaxPluginTimeoutS)) +
                "], got " + std::to_string(plugin_timeout_s));
  // TOML integers are signed 64-bit: a seed above that would not survive --dump-config / --config.
  if (random_seed > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
    throw Error("run.random_seed must be in 0.." + std::to_string(std::numeric_limits<std::int64_t>::max()) + ", got " +
                std::to_string(random_seed));
  SelectedMeasures(*this);
  ParseMeasureList(fusion_exclude, "run.fusion_exclude", /*allow_empty=*/true);
}

std::vector<int> SelectedMeasures(const RunOptions& run) {
  return ParseMeasureList(run.measures, "run.measures", /*allow_empty=*/false);
}

std::vector<int> ParseMeasureList(const std::string& list, const std::string& key, bool allow_empty) {
  std::vector<int> ids;
  const std::vector<MeasureInfo> registered = RegisteredMeasures();
  if (list == "all") {
    for (const MeasureInfo& m : registered) ids.push_back(m.id);
    return ids;
  }
  std::string known;
  for (const MeasureInfo& m : registered) known += (known.empty() ? "" : " ") + m.name;
  std::stringstream s(list);
  std::string item;
  while (std::getline(s, item, ',')) {
    item.erase(0, item.find_first_not_of(' '));
    item.erase(item.find_last_not_of(' ') + 1);
    if (item.empty()) continue;
    const MeasureInfo* m = FindMeasure(item);
    if (!m && item.size() <= 9 && std::all_of(item.begin(), item.end(), ::isdigit)) m = FindMeasure(std::stoi(item));
    if (!m) throw Error(key + ": unknown measure '" + item + "' (" + known + ", or their ids)");
    if (std::find(ids.begin(), ids.end(), m->id) != ids.end())
      throw Error(key + ": measure '" + item + "' is listed twice");
    ids.push_back(m->id);
  }
  std::sort(ids.begin(), ids.end());
  if (ids.empty() && !allow_empty) throw Error(key + " selects no measure");
  return ids;
}

void ApplySets(EvalConfig* config, const std::vector<std::string>& sets) {
  for (const std::string& kv : sets) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos) throw Error("--set '" + kv + "' is not KEY=VALUE");
    config->Set(kv.substr(0, eq), kv.substr(eq + 1));
  }
}

std::uint64_t DeriveSeed(std::uint64_t base, const std::string& sample_id, int measure_id) {
  // FNV-1a over the id, mixed with the base and the measure (splitmix64 finaliser).
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : sample_id) h = (h ^ c) * 1099511628211ull;
  std::uint64_t z = h ^ (base * 0x9E3779B97F4A7C15ull) ^ (static_cast<std::uint64_t>(measure_id + 1) << 48);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

std::vector<Field> Fields(EvalConfig::Impl& c) {
  std::vector<Field> f;
  // A measure's section follows the shared section its key extends (features2d.sift after
  // features2d); the others (md3dur, the votes' vote and mdv_plus) come last, in id order.
  std::vector<char> placed(c.sections.all().size(), 0);
  auto shared = [&](const std::string& key, auto& options) {
    AddFields(f, key + ".", options);
    for (std::size_t i = 0; i < placed.size(); ++i)
      if (c.sections.all()[i]->key().rfind(key + ".", 0) == 0) {
        c.sections.all()[i]->AddFields(&f);
        placed[i] = 1;
      }
  };
  shared("run", c.run);
  shared("features2d", c.features2d);
  shared("match2d", c.match2d);
  shared("ransac2d", c.ransac2d);
  shared("pose2d", c.pose2d);
  shared("features3d", c.features3d);
  shared("match3d", c.match3d);
  shared("ransac3d", c.ransac3d);
  for (std::size_t i = 0; i < placed.size(); ++i)
    if (!placed[i]) c.sections.all()[i]->AddFields(&f);
  return f;
}

namespace {

Json ValueJson(const FieldPtr& p) {
  return std::visit(
      [](auto* v) {
        using T = std::remove_pointer_t<decltype(v)>;
        if constexpr (std::is_enum_v<T>)
          return Json(eval::ToString(*v));
        else
          return Json(*v);
      },
      p);
}

// Strict assignment and command-line parsing: the one mechanism of the three tools (mdreg/fields.hpp).
void Assign(const Field& field, const Json& value) {
  std::visit([&](auto* v) { AssignField(*v, value, field.key); }, field.ptr);
}
Json ParseText(const FieldPtr& p, const std::string& key, const std::string& text) {
  return std::visit(
      [&](auto* v) {
        using T = std::remove_pointer_t<decltype(v)>;
        return ParseFieldText(TextKindOf<T>(), false, text, key);
      },
      p);
}

void ApplyProfile(EvalConfig::Impl& c) {
  if (c.run.profile != RunProfile::kReport) return;
  // The 2014 report's Figure 4 run: fixed 3D parameters, 0.1 px 2D threshold, K 100/140, 0.2 deg votes.
  c.features3d.profile = eval::Profile3D::kReport;
  c.ransac2d.threshold_px = 0.1;
  c.ransac2d.model = eval::Model2D::kHomography;
  c.match2d.best_k = 100;
  c.match3d.best_k = 140;
  c.ransac3d.threshold_m = 0.01;
  c.ransac3d.max_iterations = 10000;
  c.sections.at("vote").As<eval::VoteOptions>().vote_threshold_deg = 0.2;
}

}  // namespace

EvalConfig EvalConfig::Defaults() { return EvalConfig(); }

namespace {

// Keys that moved into a measure's own section (2026-12): refused, naming the new key.
std::string Renamed(const std::string& key) {
  static const std::pair<const char*, const char*> kRenamed[] = {
      {"features2d.sift_features", "features2d.sift.features"},
      {"features2d.sift_octave_layers", "features2d.sift.octave_layers"},
      {"features2d.sift_contrast_threshold", "features2d.sift.contrast_threshold"},
      {"features2d.sift_edge_threshold", "features2d.sift.edge_threshold"},
      {"features2d.sift_sigma", "features2d.sift.sigma"},
      {"features2d.orb_features", "features2d.orb.features"},
      {"features2d.orb_scale_factor", "features2d.orb.scale_factor"},
      {"features2d.orb_levels", "features2d.orb.levels"},
      {"features2d.orb_fast_threshold", "features2d.orb.fast_threshold"},
      {"features2d.brisk_threshold", "features2d.brisk.threshold"},
      {"features2d.brisk_octaves", "features2d.brisk.octaves"},
      {"features3d.fpfh_radius_factor", "features3d.fpfh.radius_factor"},
      {"run.refine_max_depth_m", "mdv_plus.refine_max_depth_m"},
      {"run.mdv_plus_model2d", "mdv_plus.model2d"},
      {"run.md3dur_with_shot1344", "md3dur.with_shot1344"},
  };
  for (const auto& [from, to] : kRenamed)
    if (key == from) return to;
  return "";
}

[[noreturn]] void UnknownKey(const std::string& key) {
  const std::string to = Renamed(key);
  if (!to.empty())
    throw Error("configuration key '" + key + "' is now '" + to + "' (each measure has its own section)");
  throw Error("unknown configuration key '" + key + "' (mdreg-eval --dump-config lists them)");
}

}  // namespace

void EvalConfig::SetJson(const std::string& key, const Json& value) {
  for (const Field& f : Fields(*impl_)) {
    if (f.key != key) continue;
    Assign(f, value);
    if (key == "run.profile") ApplyProfile(*impl_);
    return;
  }
  UnknownKey(key);
}

void EvalConfig::Set(const std::string& key, const std::string& value) {
  for (const Field& f : Fields(*impl_))
    if (f.key == key) return SetJson(key, ParseText(f.ptr, key, value));
  UnknownKey(key);
}

EvalConfig EvalConfig::FromFile(const std::string& path) {
  // A small regular TOML or JSON file (mdreg/fields.hpp: the same reader as mdreg-dataset's).
  const Json tree = ReadConfigFile(path);
  EvalConfig config;
  std::vector<std::pair<std::string, Json>> items;
  try {
    items = FlattenConfig(tree);
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
  // The profile first, so that explicit values in the file override it.
  ProfileFirst(&items);
  std::vector<std::string> keys;
  for (const Field& f : Fields(*config.impl_)) keys.push_back(f.key);
  for (const auto& [key, value] : items) {
    if (value.is_object()) {  // an empty table
      if (IsKnownTable(key, keys)) continue;
      throw Error(path + ": unknown configuration table [" + key + "] (mdreg-eval --dump-config lists them)");
    }
    try {
      config.SetJson(key, value);
    } catch (const Error& e) {
      throw Error(path + ": " + e.what());
    }
  }
  try {
    config.Check();
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
  return config;
}

Json EvalConfig::ToJson() const {
  Json j = Json::object();
  for (const Field& f : Fields(*impl_)) {
    Json* node = &j;
    std::stringstream s(f.key);
    std::string part, last;
    std::vector<std::string> parts;
    while (std::getline(s, part, '.')) parts.push_back(part);
    for (std::size_t i = 0; i + 1 < parts.size(); ++i) node = &(*node)[parts[i]];
    (*node)[parts.back()] = ValueJson(f.ptr);
  }
  return j;
}

std::string EvalConfig::ToToml() const {
  std::vector<std::pair<std::string, Json>> fields;
  for (const Field& f : Fields(*impl_)) fields.push_back({f.key, ValueJson(f.ptr)});
  return FieldsToToml(fields);
}

void SetLibraryLogs(bool quiet) {
  eval::SetPclConsoleQuiet(true);
  eval::SetOpenCvLogQuiet(quiet);
}

void SetLibraryThreads(int threads) { eval::SetOpenCvThreads(threads); }

void EvalConfig::Check() const {
  impl_->run.Check();
  impl_->features2d.Check();
  for (const auto& section : impl_->sections.all()) section->Check();
  impl_->match2d.Check();
  impl_->ransac2d.Check();
  impl_->pose2d.Check();
  impl_->features3d.Check();
  impl_->match3d.Check();
  impl_->ransac3d.Check();
}

}  // namespace mdreg
