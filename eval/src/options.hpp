// How every options struct of the evaluator lists its fields: once, in a static
// `VisitFields(self, visitor)` (mdreg/fields.hpp, shared with mdreg-dataset). The configuration
// keys, TOML, JSON and the Python bindings all derive from it (driver/config.cpp); enumerated
// options are enums with their names listed once in an EnumNames specialisation, strings only at
// the configuration boundary.
#pragma once
#include <sstream>
#include <string>
#include <type_traits>

#include "mdreg/error.hpp"
#include "mdreg/fields.hpp"

namespace mdreg::eval {

// Specialise with `static constexpr const char* kNames[]`, in enumerator order.
template <class E>
struct EnumNames;

template <class E, class = decltype(EnumNames<E>::kNames)>  // only for enums that have names
const char* ToString(E value) {
  return EnumNames<E>::kNames[static_cast<std::size_t>(value)];
}

// An options struct's Check: throws mdreg::Error "KEY = VALUE: RULE" unless ok.
template <class T>
void RequireOption(bool ok, const std::string& key, const T& value, const char* rule) {
  if (ok) return;
  std::ostringstream msg;
  msg << key << " = " << value << ": " << rule;
  throw Error(msg.str());
}

using mdreg::EnumChoices;
using mdreg::FieldsToJson;
using mdreg::HasFields;
using mdreg::NullVisitor;
using mdreg::ParseEnum;

}  // namespace mdreg::eval

namespace mdreg {
// The evaluator's enum names are the generic code's (EnumChoices, ParseEnum, FieldsToJson).
template <class E>
struct EnumNames<E, std::void_t<decltype(eval::EnumNames<E>::kNames)>> : eval::EnumNames<E> {};
}  // namespace mdreg
