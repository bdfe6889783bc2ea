// How an options struct lists its fields: once, in a static `VisitFields(self, visitor)` that calls
// visitor(name, field) for each field in order (a nested options struct is visited as a
// sub-section). Configuration keys, TOML, JSON and bindings all derive from it. A struct whose
// header cannot carry VisitFields gets a FieldList specialisation instead. Enumerated options are
// enums whose names are listed once in an EnumNames specialisation; strings only at this boundary.
//
// Used by mdreg-dataset (dataset_config.hpp) and by mdreg-eval (eval/src/options.hpp).
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "mdreg/error.hpp"
#include "mdreg/metadata.hpp"

namespace mdreg {

// Specialise with `static constexpr const char* kNames[]`, in enumerator order.
template <class E, class = void>
struct EnumNames;

template <class E, class = decltype(EnumNames<E>::kNames)>  // only for enums that have names
const char* EnumName(E value) {
  return EnumNames<E>::kNames[static_cast<std::size_t>(value)];
}

// "a, b or c": the accepted names, for messages.
template <class E>
std::string EnumChoices() {
  std::string s;
  const std::size_t n = std::extent_v<decltype(EnumNames<E>::kNames)>;
  for (std::size_t i = 0; i < n; ++i) s += std::string(i ? (i + 1 == n ? " or " : ", ") : "") + EnumNames<E>::kNames[i];
  return s;
}

// Throws mdreg::Error naming `key` for a name that is not one of E's.
template <class E>
E ParseEnum(const std::string& text, const std::string& key) {
  const std::size_t n = std::extent_v<decltype(EnumNames<E>::kNames)>;
  for (std::size_t i = 0; i < n; ++i)
    if (text == EnumNames<E>::kNames[i]) return static_cast<E>(i);
  throw Error(key + " must be " + EnumChoices<E>() + ", got '" + text + "'");
}

struct NullVisitor {
  template <class V>
  void operator()(const char*, V&) const {}
};

// The field list of T: T::VisitFields by default; specialise for a struct without one.
template <class T, class = void>
struct FieldList {};
template <class T>
struct FieldList<T, std::void_t<decltype(T::VisitFields(std::declval<T&>(), NullVisitor{}))>> {
  template <class Self, class Visitor>
  static void Visit(Self& s, Visitor&& v) {
    T::VisitFields(s, v);
  }
};

template <class T, class = void>
struct HasFields : std::false_type {};
template <class T>
struct HasFields<T, std::void_t<decltype(FieldList<T>::Visit(std::declval<T&>(), NullVisitor{}))>> : std::true_type {};

template <class T, class Visitor>
void VisitFields(T& options, Visitor&& v) {
  FieldList<std::remove_const_t<T>>::Visit(options, v);
}

template <class T>
struct IsVector : std::false_type {};
template <class T>
struct IsVector<std::vector<T>> : std::true_type {};

// One value as JSON; enums by name.
template <class V>
Json FieldToJson(const V& value);

// The fields as JSON, {"name": value, "section": {...}}; enums by name.
template <class T>
Json FieldsToJson(const T& options) {
  Json j = Json::object();
  VisitFields(options, [&](const char* name, const auto& value) { j[name] = FieldToJson(value); });
  return j;
}

template <class V>
Json FieldToJson(const V& value) {
  if constexpr (HasFields<V>::value) {
    return FieldsToJson(value);
  } else if constexpr (std::is_enum_v<V>) {
    return EnumName(value);
  } else if constexpr (IsVector<V>::value) {
    Json a = Json::array();
    for (const auto& item : value) a.push_back(FieldToJson(item));
    return a;
  } else {
    return Json(value);
  }
}

// ---- Configuration: keys "section.field" (and "section.sub.field"), strict assignment ----

// Strict conversion of one JSON value to the field's type; throws mdreg::Error
// "config KEY: expected ..., got ...". Integers are range-checked (never wrapped), reals finite.
template <class V>
void AssignField(V& v, const Json& value, const std::string& key) {
  auto bad = [&](const std::string& want) {
    return Error("config " + key + ": expected " + want + ", got " + value.dump());
  };
  if constexpr (std::is_same_v<V, bool>) {
    if (!value.is_boolean()) throw bad("true or false");
    v = value.get<bool>();
  } else if constexpr (std::is_enum_v<V>) {
    if (!value.is_string()) throw bad(EnumChoices<V>());
    v = ParseEnum<V>(value.get<std::string>(), "config " + key);
  } else if constexpr (std::is_same_v<V, std::string>) {
    if (!value.is_string()) throw bad("a string");
    v = value.get<std::string>();
  } else if constexpr (IsVector<V>::value) {
    if (!value.is_array()) throw bad("an array");
    V out(value.size());
    for (std::size_t i = 0; i < value.size(); ++i) AssignField(out[i], value[i], key + "[" + std::to_string(i) + "]");
    v = std::move(out);
  } else if constexpr (std::is_floating_point_v<V>) {
    if (!value.is_number()) throw bad("a number");
    const double d = value.get<double>();
    if (!std::isfinite(d) || std::abs(d) > std::numeric_limits<V>::max()) throw bad("a finite number");
    v = static_cast<V>(d);
  } else {
    static_assert(std::is_integral_v<V>, "a field is bool, an enum, a string, a number or a vector of them");
    const std::string range = "an integer in " + std::to_string(std::numeric_limits<V>::min()) + ".." +
                              std::to_string(std::numeric_limits<V>::max());
    if (value.is_number_unsigned()) {
      const auto u = value.get<std::uint64_t>();
      if (u > static_cast<std::uint64_t>(std::numeric_limits<V>::max())) throw bad(range);
      v = static_cast<V>(u);
    } else if (value.is_number_integer()) {
      const auto i = value.get<std::int64_t>();
      if ((std::is_unsigned_v<V> && i < 0) ||
          (!std::is_unsigned_v<V> && (i < static_cast<std::int64_t>(std::numeric_limits<V>::min()) ||
                                      i > static_cast<std::int64_t>(std::numeric_limits<V>::max()))))
        throw bad(range);
      v = static_cast<V>(i);
    } else if (value.is_number()) {
      // An integral real (3.0) is accepted where it is exact in a double.
      const double d = value.get<double>();
      if (!(std::floor(d) == d) || std::abs(d) > 9007199254740992.0 ||
          d < static_cast<double>(std::numeric_limits<V>::min()) ||
          d > static_cast<double>(std::numeric_limits<V>::max()))
        throw bad(range);
      v = static_cast<V>(d);
    } else {
      throw bad(range);
    }
  }
}

// Command-line text as JSON of the field's kind (parsed whole; integers exactly, reals finite;
// a vector is a comma list). Throws mdreg::Error naming `key`. Defined in fields.cpp.
enum class TextKind { kString, kBool, kReal, kInteger };
Json ParseFieldText(TextKind kind, bool list, const std::string& text, const std::string& key);

template <class V>
constexpr TextKind TextKindOf() {
  if constexpr (IsVector<V>::value)
    return TextKindOf<typename V::value_type>();
  else if constexpr (std::is_same_v<V, bool>)
    return TextKind::kBool;
  else if constexpr (std::is_same_v<V, std::string> || std::is_enum_v<V>)
    return TextKind::kString;
  else if constexpr (std::is_floating_point_v<V>)
    return TextKind::kReal;
  else
    return TextKind::kInteger;
}

// Calls fn(key, field) for every leaf field, keys "prefix.name" (nested: "prefix.sub.name").
template <class T, class Fn>
void ForEachField(T& options, const std::string& prefix, Fn&& fn) {
  VisitFields(options, [&](const char* name, auto& value) {
    using V = std::decay_t<decltype(value)>;
    const std::string key = prefix.empty() ? std::string(name) : prefix + "." + name;
    if constexpr (HasFields<V>::value)
      ForEachField(value, key, fn);
    else
      fn(key, value);
  });
}

// Every leaf key, in field order.
template <class T>
std::vector<std::string> FieldKeys(const T& options, const std::string& section) {
  std::vector<std::string> keys;
  ForEachField(options, section, [&](const std::string& key, const auto&) { keys.push_back(key); });
  return keys;
}

// Sets the field `key` (under `section`) from JSON; false if there is no such key.
template <class T>
bool SetField(T& options, const std::string& section, const std::string& key, const Json& value) {
  bool found = false;
  ForEachField(options, section, [&](const std::string& k, auto& field) {
    if (k != key) return;
    AssignField(field, value, key);
    found = true;
  });
  return found;
}

// Sets the field `key` from command-line text; false if there is no such key.
template <class T>
bool SetFieldText(T& options, const std::string& section, const std::string& key, const std::string& text) {
  bool found = false;
  ForEachField(options, section, [&](const std::string& k, auto& field) {
    if (k != key) return;
    using V = std::decay_t<decltype(field)>;
    AssignField(field, ParseFieldText(TextKindOf<V>(), IsVector<V>::value, text, key), key);
    found = true;
  });
  return found;
}

// TOML text of (key, value) pairs in order: one [section] per key prefix, sections in order of
// first appearance; reals always with a '.' or exponent. Defined in fields.cpp.
std::string FieldsToToml(const std::vector<std::pair<std::string, Json>>& fields);

// The fields of `options` as TOML under [section] (nested structs: [section.sub]).
template <class T>
std::string ToToml(const T& options, const std::string& section) {
  std::vector<std::pair<std::string, Json>> fields;
  ForEachField(options, section, [&](const std::string& key, const auto& v) {
    fields.push_back({key, FieldToJson(v)});
  });
  return FieldsToToml(fields);
}

// A configuration file (TOML, or JSON by its .json extension) as a JSON tree: a small regular
// file, nested at most kMaxConfigDepth. Throws mdreg::Error naming the file (and line). fields.cpp.
inline constexpr std::size_t kMaxConfigFileBytes = 1 << 20;
inline constexpr int kMaxConfigFileDepth = 16;
Json ReadConfigFile(const std::string& path);
// The leaves of a JSON tree as ("a.b.c", value), in the tree's order; an empty table ("[a.b]" with
// no keys) is a leaf ("a.b", {}), so that an unknown one is refused like an unknown key.
std::vector<std::pair<std::string, Json>> FlattenConfig(const Json& tree);
// True when some key of `keys` ("a.b.c") lies in `table` ("a" or "a.b"): an empty table to skip.
bool IsKnownTable(const std::string& table, const std::vector<std::string>& keys);

// Reads `path` into `options`: every key must be one of `section`'s fields and of its type.
// Errors name the file and the key; `hint` says where the keys are listed.
template <class T>
void ApplyConfigFile(T& options, const std::string& section, const std::string& path, const std::string& hint) {
  const std::vector<std::string> keys = FieldKeys(options, section);
  for (const auto& [key, value] : FlattenConfig(ReadConfigFile(path))) {
    if (value.is_object()) {  // an empty table
      if (IsKnownTable(key, keys)) continue;
      throw Error(path + ": unknown configuration table [" + key + "] (" + hint + " lists the tables and keys)");
    }
    bool found = false;
    try {
      found = SetField(options, section, key, value);
    } catch (const Error& e) {
      throw Error(path + ": " + e.what());
    }
    if (!found) throw Error(path + ": unknown configuration key '" + key + "' (" + hint + " lists them)");
  }
}

}  // namespace mdreg
