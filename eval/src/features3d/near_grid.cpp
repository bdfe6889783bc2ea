// Compiled with -ffp-contract=off (CMakeLists.txt): the squared distance must round as FLANN's
// L2_Simple does, one multiply and one add at a time.
#include "features3d/near_grid.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace mdreg {

namespace {

// The least squared distance whose float square root is not below the radius. The square root is
// correctly rounded, so monotone: a squared distance passes the rule exactly when it is below this
// bound, with no square root per point.
float NearBound() {
  const double r = metrics::kInfoCorrespondenceM;
  float s = static_cast<float>(r * r);
  while (!(std::sqrt(s) >= r)) s = std::nextafter(s, std::numeric_limits<float>::infinity());
  for (float below = std::nextafter(s, 0.0f); std::sqrt(below) >= r; below = std::nextafter(s, 0.0f)) s = below;
  return s;
}

}  // namespace

bool NearEnough(float sqr_distance) {
  static const float bound = NearBound();  // on first use: safe from any static initialiser
  return sqr_distance >= 0.0f && sqr_distance < bound;
}

float SquaredDistanceL2(const pcl::PointXYZ& q, float x, float y, float z) {
  const float dx = q.x - x, dy = q.y - y, dz = q.z - z;
  float s = 0.0f;  // L2_Simple: the sum from zero, x then y then z
  s += dx * dx;
  s += dy * dy;
  s += dz * dz;
  return s;
}

std::unique_ptr<NearGrid> NearGrid::Build(const pcl::PointCloud<pcl::PointXYZ>& cloud) {
  if (cloud.empty() || cloud.size() > std::numeric_limits<std::uint32_t>::max()) return nullptr;
  auto g = std::unique_ptr<NearGrid>(new NearGrid);
  double lo[3] = {std::numeric_limits<double>::max(), std::numeric_limits<double>::max(),
                  std::numeric_limits<double>::max()};
  double hi[3] = {-lo[0], -lo[0], -lo[0]};
  for (const pcl::PointXYZ& p : cloud) {
    const double v[3] = {p.x, p.y, p.z};
    for (int a = 0; a < 3; ++a) {
      if (!std::isfinite(v[a])) return nullptr;  // centroids of valid points are finite
      lo[a] = std::min(lo[a], v[a]);
      hi[a] = std::max(hi[a], v[a]);
    }
  }
  for (int a = 0; a < 3; ++a) {
    g->lo_[a] = lo[a];
    const double cells = std::floor(CellCoordinate(hi[a], lo[a])) + 1;
    if (!(cells <= static_cast<double>(kAxisCells))) return nullptr;
    g->cells_[a] = static_cast<std::int64_t>(cells);
  }
  const std::size_t n = cloud.size();
  std::vector<std::pair<std::uint64_t, std::uint32_t>> order(n);  // (row and cell x, point)
  for (std::size_t i = 0; i < n; ++i) {
    const pcl::PointXYZ& p = cloud[i];
    const double v[3] = {p.x, p.y, p.z};
    std::int64_t c[3];
    for (int a = 0; a < 3; ++a)
      c[a] = std::clamp<std::int64_t>(static_cast<std::int64_t>(std::floor(CellCoordinate(v[a], lo[a]))), 0,
                                      g->cells_[a] - 1);
    order[i] = {(RowKey(c[1], c[2]) << kBits) | static_cast<std::uint64_t>(c[0]), static_cast<std::uint32_t>(i)};
  }
  std::sort(order.begin(), order.end());
  g->cell_x_.resize(n);
  g->x_.resize(n);
  g->y_.resize(n);
  g->z_.resize(n);
  std::size_t rows = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const pcl::PointXYZ& p = cloud[order[k].second];
    g->cell_x_[k] = static_cast<std::uint32_t>(order[k].first & kAxisMask);
    g->x_[k] = p.x;
    g->y_[k] = p.y;
    g->z_[k] = p.z;
    rows += k == 0 || (order[k].first >> kBits) != (order[k - 1].first >> kBits);
  }
  std::size_t capacity = 16;
  while (capacity < 2 * rows) capacity *= 2;
  g->slots_.assign(capacity, Slot{kEmpty, 0, 0});
  g->mask_ = capacity - 1;
  for (std::size_t k = 0; k < n;) {
    const std::uint64_t row = order[k].first >> kBits;
    std::size_t end = k + 1;
    while (end < n && (order[end].first >> kBits) == row) ++end;
    std::size_t s = Hash(row) & g->mask_;
    while (g->slots_[s].row != kEmpty) s = (s + 1) & g->mask_;
    g->slots_[s] = Slot{row, static_cast<std::uint32_t>(k), static_cast<std::uint32_t>(end)};
    k = end;
  }
  return g;
}

bool NearGrid::AnyNear(const pcl::PointXYZ& q) const {
  if (!std::isfinite(q.x) || !std::isfinite(q.y) || !std::isfinite(q.z)) return false;
  const double v[3] = {q.x, q.y, q.z};
  std::int64_t first[3], second[3];  // per axis the query's cell, then the neighbour on its side
  for (int a = 0; a < 3; ++a) {
    const double u = CellCoordinate(v[a], lo_[a]);
    // Beyond a cell outside the grid, no point is within the radius (half a cell).
    if (!(u >= -1.0 && u <= static_cast<double>(cells_[a]) + 1.0)) return false;
    const double f = std::floor(u);
    first[a] = static_cast<std::int64_t>(f);
    second[a] = u - f < 0.5 ? first[a] - 1 : first[a] + 1;
  }
  const std::int64_t x0 = std::max<std::int64_t>(std::min(first[0], second[0]), 0);
  const std::int64_t x1 = std::min<std::int64_t>(std::max(first[0], second[0]), cells_[0] - 1);
  if (x0 > x1) return false;
  for (int corner = 0; corner < 4; ++corner) {  // the query's own row first
    const std::int64_t cy = corner & 1 ? second[1] : first[1];
    const std::int64_t cz = corner & 2 ? second[2] : first[2];
    if (cy < 0 || cz < 0 || cy >= cells_[1] || cz >= cells_[2]) continue;
    const Slot* slot = Find(RowKey(cy, cz));
    if (!slot) continue;
    const std::uint32_t* b = cell_x_.data() + slot->begin;
    const std::uint32_t* e = cell_x_.data() + slot->end;
    for (const std::uint32_t* c = std::lower_bound(b, e, static_cast<std::uint32_t>(x0));
         c != e && *c <= static_cast<std::uint32_t>(x1); ++c) {
      const std::size_t k = static_cast<std::size_t>(c - cell_x_.data());
      if (NearEnough(SquaredDistanceL2(q, x_[k], y_[k], z_[k]))) return true;
    }
  }
  return false;
}

}  // namespace mdreg
