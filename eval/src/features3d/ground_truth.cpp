// Compiled with -ffp-contract=off (CMakeLists.txt): the squared distance must round as FLANN's
// L2_Simple does, one multiply and one add at a time.
#include "features3d/ground_truth.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <random>

#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

namespace mdreg {

namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

// The frame's valid points averaged per 1 cm voxel (PCL's VoxelGrid: the centroid of each voxel,
// MATLAB's gridAverage).
Cloud::Ptr GridAverage(const Frame& f) {
  auto cloud = pcl::make_shared<Cloud>();
  for (std::size_t i = 0; i < f.Pixels(); ++i)
    if (f.IsValid(i)) cloud->push_back(pcl::PointXYZ(f.xyz[3 * i], f.xyz[3 * i + 1], f.xyz[3 * i + 2]));
  auto out = pcl::make_shared<Cloud>();
  if (cloud->empty()) return out;
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(cloud);
  grid.setLeafSize(metrics::kInfoGridM, metrics::kInfoGridM, metrics::kInfoGridM);
  grid.filter(*out);
  return out;
}

// The toolbox's test of one moved point, as first written here with PCL's kd-tree: its nearest
// sample point nearer than 6 mm, the squared distance as FLANN's L2_Simple computes it in float.
bool Near(float sqr_distance) { return std::sqrt(sqr_distance) < metrics::kInfoCorrespondenceM; }

float SquaredDistance(const pcl::PointXYZ& q, float x, float y, float z) {
  const float dx = q.x - x, dy = q.y - y, dz = q.z - z;
  float s = 0.0f;  // L2_Simple: the sum from zero, x then y then z
  s += dx * dx;
  s += dy * dy;
  s += dz * dz;
  return s;
}

// Whether any point of a cloud passes Near for a query point. Written here because the rule only
// asks whether such a point exists, while PCL's kd-tree and octree find the nearest one (the
// kd-tree's search and build were most of a sample's scoring). The cloud is cut into cells twice
// the radius wide (with a margin), so the points within the radius of a query lie in the 2 x 2 x 2
// cells on its side of its cell's middle; the test stops at the first point that passes. Since
// sqrt is monotone, some point passes exactly when the nearest one does: the kd-tree's answer,
// with its arithmetic. The cells are grouped in rows along x (one hashed look-up per row, the
// row's cells in x order), so that consecutive queries, which PCL's voxel grid orders along x,
// read the same rows.
class NearGrid {
 public:
  // Null when the cloud's extent needs more than 2^21 cells along an axis (the kd-tree then).
  static std::unique_ptr<NearGrid> Build(const Cloud& cloud) {
    if (cloud.empty()) return nullptr;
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
      const double cells = std::floor((hi[a] - lo[a]) / kCell) + 1;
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
        c[a] = std::clamp<std::int64_t>(static_cast<std::int64_t>(std::floor((v[a] - lo[a]) / kCell)), 0,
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

  bool AnyNear(const pcl::PointXYZ& q) const {
    if (!std::isfinite(q.x) || !std::isfinite(q.y) || !std::isfinite(q.z)) return false;
    const double v[3] = {q.x, q.y, q.z};
    std::int64_t first[3], second[3];  // per axis the query's cell, then the neighbour on its side
    for (int a = 0; a < 3; ++a) {
      const double u = (v[a] - lo_[a]) / kCell;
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
        if (Near(SquaredDistance(q, x_[k], y_[k], z_[k]))) return true;
      }
    }
    return false;
  }

 private:
  // Twice the radius and 0.1 % more: the points within the radius of a query are never beyond the
  // neighbouring cell on its side, whatever the rounding of the cells' coordinates.
  static constexpr double kCell = 2 * metrics::kInfoCorrespondenceM * 1.001;
  static constexpr int kBits = 21;
  static constexpr std::int64_t kAxisCells = std::int64_t(1) << kBits;
  static constexpr std::uint64_t kAxisMask = (std::uint64_t(1) << kBits) - 1;
  static constexpr std::uint64_t kEmpty = std::numeric_limits<std::uint64_t>::max();
  struct Slot {
    std::uint64_t row;
    std::uint32_t begin, end;  // the row's points, by cell x
  };
  static std::uint64_t RowKey(std::int64_t y, std::int64_t z) {
    return (static_cast<std::uint64_t>(y) << kBits) | static_cast<std::uint64_t>(z);
  }
  static std::size_t Hash(std::uint64_t row) { return static_cast<std::size_t>((row * 0x9E3779B97F4A7C15ull) >> 24); }
  const Slot* Find(std::uint64_t row) const {
    for (std::size_t s = Hash(row) & mask_;; s = (s + 1) & mask_) {
      if (slots_[s].row == row) return &slots_[s];
      if (slots_[s].row == kEmpty) return nullptr;
    }
  }
  double lo_[3] = {0, 0, 0};
  std::int64_t cells_[3] = {0, 0, 0};
  std::vector<std::uint32_t> cell_x_;  // the points' cell x, ascending within a row
  std::vector<float> x_, y_, z_;       // the points, by row then cell x
  std::vector<Slot> slots_;            // the rows, open addressing, at most half full
  std::size_t mask_ = 0;
};

}  // namespace

std::vector<Eigen::Vector3d> GroundTruthCorrespondences(const Frame& a, const Frame& sample,
                                                        const Eigen::Matrix4d& T_gt, std::uint64_t seed) {
  std::vector<Eigen::Vector3d> kept;
  if (!T_gt.allFinite()) return kept;
  const auto source = GridAverage(a), target = GridAverage(sample);
  if (source->empty() || target->empty()) return kept;
  const std::unique_ptr<NearGrid> grid = NearGrid::Build(*target);
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  if (!grid) tree.setInputCloud(target);
  std::vector<int> index(1);
  std::vector<float> sq(1);
  for (const pcl::PointXYZ& p : *source) {
    const Eigen::Vector3d q =
        T_gt.topLeftCorner<3, 3>() * p.getVector3fMap().cast<double>() + T_gt.topRightCorner<3, 1>();
    const pcl::PointXYZ moved(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
    const bool near = grid ? grid->AnyNear(moved) : tree.nearestKSearch(moved, 1, index, sq) == 1 && Near(sq[0]);
    if (near) kept.push_back(q);
  }
  if (kept.size() > metrics::kInfoMaxCorrespondences) {
    std::mt19937_64 rng(seed);
    for (std::size_t i = 0; i < metrics::kInfoMaxCorrespondences; ++i) {
      std::uniform_int_distribution<std::size_t> pick(i, kept.size() - 1);
      std::swap(kept[i], kept[pick(rng)]);
    }
    kept.resize(metrics::kInfoMaxCorrespondences);
  }
  return kept;
}

}  // namespace mdreg
