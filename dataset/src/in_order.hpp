// Work whose items are computed in parallel and written in order (rotate, view): HDF5 here is not
// thread-safe, and the catalogue must not depend on the thread count.
#pragma once
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cstddef>
#include <string>
#include <utility>
#include <vector>

#include "mdreg/error.hpp"

namespace mdreg {

// A scene named twice would be written twice (the second write refused after all the work):
// refused before any.
inline void RefuseRepeatedScenes(const std::vector<std::string>& scenes) {
  for (std::size_t k = 0; k < scenes.size(); ++k)
    if (std::find(scenes.begin(), scenes.begin() + static_cast<std::ptrdiff_t>(k), scenes[k]) !=
        scenes.begin() + static_cast<std::ptrdiff_t>(k))
      throw Error("scene '" + scenes[k] + "' is named twice; name each scene once");
}

// make(i) for i in [0, count) in batches of `batch` on `arena`; write(item) for each, in order,
// from the calling thread. Stops when write returns false; returns whether every item was written.
template <class Make, class Write>
bool ParallelInOrder(tbb::task_arena& arena, std::size_t count, std::size_t batch, Make&& make, Write&& write) {
  using Item = decltype(make(std::size_t{}));
  for (std::size_t first = 0; first < count; first += batch) {
    const std::size_t n = std::min(batch, count - first);
    std::vector<Item> items(n);
    arena.execute([&] { tbb::parallel_for(std::size_t(0), n, [&](std::size_t j) { items[j] = make(first + j); }); });
    for (Item& item : items)
      if (!write(std::move(item))) return false;
  }
  return true;
}

}  // namespace mdreg
