// The one exception type of mdreg: thrown at boundaries with context (file, field, value);
// turned into a message and a non-zero exit in main(), and into a Python exception in bindings.
#pragma once
#include <stdexcept>
#include <string>

namespace mdreg {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace mdreg
