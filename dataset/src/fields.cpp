#include "mdreg/fields.hpp"

#include <toml++/toml.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cstdlib>
#include <filesystem>
#include <sstream>

#include "mdreg/files.hpp"

namespace mdreg {

namespace {

Json ParseOne(TextKind kind, const std::string& text, const std::string& key) {
  switch (kind) {
    case TextKind::kString:
      return Json(text);
    case TextKind::kBool:
      if (text == "true" || text == "1" || text == "on") return true;
      if (text == "false" || text == "0" || text == "off") return false;
      throw Error("config " + key + ": expected true or false, got '" + text + "'");
    case TextKind::kReal: {
      char* end = nullptr;
      errno = 0;
      const double d = text.empty() ? 0 : std::strtod(text.c_str(), &end);
      if (text.empty() || end != text.c_str() + text.size() || errno == ERANGE || !std::isfinite(d) ||
          std::isspace(static_cast<unsigned char>(text[0])))
        throw Error("config " + key + ": '" + text + "' is not a finite number");
      return Json(d);
    }
    case TextKind::kInteger:
      break;
  }
  // 64-bit seeds do not pass through a double.
  const char* first = text.data();
  const char* last = text.data() + text.size();
  if (!text.empty() && text[0] != '-') {
    std::uint64_t u = 0;
    const auto r = std::from_chars(first, last, u);
    if (r.ec == std::errc() && r.ptr == last) return Json(u);
  } else {
    std::int64_t i = 0;
    const auto r = std::from_chars(first, last, i);
    if (r.ec == std::errc() && r.ptr == last) return Json(i);
  }
  throw Error("config " + key + ": '" + text + "' is not an integer (or out of range)");
}

Json TomlToJson(const toml::node& node, int depth, const std::string& path) {
  if (depth > kMaxConfigFileDepth)
    throw Error(path + ": TOML nested deeper than " + std::to_string(kMaxConfigFileDepth) + " levels");
  if (auto* t = node.as_table()) {
    Json j = Json::object();
    for (auto&& [k, v] : *t) j[std::string(k.str())] = TomlToJson(v, depth + 1, path);
    return j;
  }
  if (auto* a = node.as_array()) {
    Json j = Json::array();
    for (auto&& v : *a) j.push_back(TomlToJson(v, depth + 1, path));
    return j;
  }
  if (node.is_boolean()) return *node.value<bool>();
  if (node.is_integer()) return *node.value<long long>();
  if (node.is_floating_point()) return *node.value<double>();
  if (node.is_string()) return *node.value<std::string>();
  throw Error(path + ": unsupported TOML value (dates and times are not configuration values)");
}

void Flatten(const Json& j, const std::string& prefix, std::vector<std::pair<std::string, Json>>* out) {
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string key = prefix.empty() ? it.key() : prefix + "." + it.key();
    if (it->is_object() && !it->empty())  // an empty table stays an item: its name is checked too
      Flatten(*it, key, out);
    else
      out->push_back({key, *it});
  }
}

std::string TomlValue(const Json& v) {
  if (v.is_number_float()) {
    std::ostringstream d;
    d.precision(12);
    d << v.get<double>();
    std::string t = d.str();
    if (t.find_first_of(".e") == std::string::npos) t += ".0";
    return t;
  }
  if (v.is_array()) {
    std::string s = "[";
    for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + TomlValue(v[i]);
    return s + "]";
  }
  return v.dump();
}

}  // namespace

Json ParseFieldText(TextKind kind, bool list, const std::string& text, const std::string& key) {
  if (!list) return ParseOne(kind, text, key);
  Json a = Json::array();
  std::stringstream s(text);
  std::string item;
  while (std::getline(s, item, ',')) a.push_back(ParseOne(kind, item, key));
  return a;
}

std::string FieldsToToml(const std::vector<std::pair<std::string, Json>>& fields) {
  // Group by section in order of first appearance, so no [table] is opened twice.
  std::vector<std::string> sections;
  for (const auto& [key, value] : fields) {
    const std::string sec = key.substr(0, key.rfind('.'));
    if (std::find(sections.begin(), sections.end(), sec) == sections.end()) sections.push_back(sec);
  }
  std::ostringstream out;
  for (std::size_t i = 0; i < sections.size(); ++i) {
    out << (i ? "\n" : "") << "[" << sections[i] << "]\n";
    for (const auto& [key, value] : fields) {
      const auto dot = key.rfind('.');
      if (key.substr(0, dot) == sections[i]) out << key.substr(dot + 1) << " = " << TomlValue(value) << "\n";
    }
  }
  return out.str();
}

Json ReadConfigFile(const std::string& path) {
  // A configuration is a small regular file: not a directory, a device or a pipe.
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw Error(path + ": not a configuration file (expected a regular TOML or JSON file)");
  const auto size = std::filesystem::file_size(path, ec);
  if (ec || size > kMaxConfigFileBytes)
    throw Error(path + ": configuration file of " + std::to_string(size) + " bytes is larger than the " +
                std::to_string(kMaxConfigFileBytes) + " bytes allowed");
  const std::string text = ReadText(path);
  try {
    if (std::filesystem::path(path).extension() == ".json")
      return Json::parse(text, [&](int depth, Json::parse_event_t, Json&) {
        if (depth > kMaxConfigFileDepth)
          throw Error(path + ": JSON nested deeper than " + std::to_string(kMaxConfigFileDepth) + " levels");
        return true;
      });
    return TomlToJson(toml::parse(text, path), 0, path);
  } catch (const toml::parse_error& e) {
    std::ostringstream s;
    s << path << ": TOML error at line " << e.source().begin.line << ": " << e.description();
    throw Error(s.str());
  } catch (const Json::exception& e) {
    throw Error(path + ": JSON error: " + e.what());
  }
}

bool IsKnownTable(const std::string& table, const std::vector<std::string>& keys) {
  return std::any_of(keys.begin(), keys.end(), [&](const std::string& k) { return k.rfind(table + ".", 0) == 0; });
}

std::vector<std::pair<std::string, Json>> FlattenConfig(const Json& tree) {
  std::vector<std::pair<std::string, Json>> out;
  if (!tree.is_object()) throw Error("configuration: expected a table of sections");
  Flatten(tree, "", &out);
  return out;
}

}  // namespace mdreg
