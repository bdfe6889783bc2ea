// The 3dmatch ground truth's neighbour test (ground_truth.cpp): whether any point of the sample's
// 1 cm grid lies within 6 mm of a moved point of A's, with the arithmetic of PCL's kd-tree.
#pragma once
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "mdreg/metrics.hpp"

namespace mdreg {

// The toolbox's test of one moved point, as first written here with PCL's kd-tree: its nearest
// sample point nearer than 6 mm (metrics::kInfoCorrespondenceM), the squared distance as FLANN's
// L2_Simple computes it in float (SquaredDistanceL2).
bool NearEnough(float sqr_distance);
float SquaredDistanceL2(const pcl::PointXYZ& q, float x, float y, float z);

// Whether any point of a cloud passes NearEnough for a query point. Written here because the rule only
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
  // Null when the cloud is empty, holds a non-finite point or 2^32 points or more, or its extent
  // needs more than 2^21 cells along an axis (about 25 km): the kd-tree then.
  static std::unique_ptr<NearGrid> Build(const pcl::PointCloud<pcl::PointXYZ>& cloud);
  // Whether some point p of the cloud has NearEnough(SquaredDistanceL2(q, p)); false for a
  // non-finite q.
  bool AnyNear(const pcl::PointXYZ& q) const;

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
  // The cell coordinate of v along an axis whose grid starts at lo: one formula for the points and
  // the queries, so that a point's own query finds its cell.
  static double CellCoordinate(double v, double lo) { return (v - lo) / kCell; }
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

}  // namespace mdreg
