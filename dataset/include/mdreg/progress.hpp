// The one progress-and-cancellation callback of the library functions behind mdreg-dataset
// (mdreg/commands.hpp, mdreg/tum.hpp).
#pragma once
#include <cstddef>
#include <functional>

namespace mdreg {

// Called after each finished item (scene, sample, pair) with how many of how many are done;
// returning false stops the work after that item (what each function keeps then, it says).
using Progress = std::function<bool(std::size_t done, std::size_t total)>;

}  // namespace mdreg
