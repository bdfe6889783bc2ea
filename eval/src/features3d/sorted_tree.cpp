// Compiled with -ffp-contract=off (CMakeLists.txt): the squared distance must round as FLANN's
// L2_Simple does, one multiply and one add at a time.
#include "features3d/sorted_tree.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <stdexcept>

namespace mdreg::eval {
namespace {

// Cells are this much larger than the radius, so that a neighbour is never two cells away
// whatever the rounding of its cell's coordinates.
constexpr double kCellMargin = 1.001;
// Limits of a grid (beyond them FLANN searches): 32-bit cell numbers and point counts, and rows
// (cells in y and z) at most 4 per point or 65536, so that a tiny radius over a large cloud does
// not allocate a huge row table.
constexpr double kMaxCells = 4294967295.0;
constexpr double kRowsPerPoint = 4.0;
constexpr double kMinRowLimit = 65536.0;

float HighFloat(std::uint64_t key) {
  const std::uint32_t bits = static_cast<std::uint32_t>(key >> 32);
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

// Ascending 64-bit keys whose high words are non-negative floats' bits (squared distances): a
// bucket sort on the distance, one bucket per key, followed by an insertion sort, which only has
// to order keys within a bucket. A neighbourhood's squared distances are spread about evenly up to
// its radius squared (points on a surface), so the buckets stay small; the result is sorted for
// any spread. Short lists go to std::sort.
void SortKeys(std::vector<std::uint64_t>* keys) {
  const std::size_t n = keys->size();
  if (n <= 32) {
    std::sort(keys->begin(), keys->end());
    return;
  }
  float top = 0.0f;
  for (const std::uint64_t k : *keys) top = std::max(top, HighFloat(k));
  if (!(top > 0.0f)) {
    std::sort(keys->begin(), keys->end());
    return;
  }
  thread_local std::vector<std::uint64_t> scratch;
  thread_local std::vector<std::uint32_t> start;
  scratch.resize(n);
  start.assign(n + 1, 0);
  const float scale = static_cast<float>(n) / top;  // x * scale is monotone in x
  auto bucket = [&](std::uint64_t k) { return std::min<std::size_t>(n - 1, HighFloat(k) * scale); };
  for (const std::uint64_t k : *keys) ++start[bucket(k) + 1];
  for (std::size_t b = 0; b < n; ++b) start[b + 1] += start[b];
  for (const std::uint64_t k : *keys) scratch[start[bucket(k)]++] = k;
  std::uint64_t* out = keys->data();
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint64_t k = scratch[i];
    std::size_t j = i;
    for (; j > 0 && out[j - 1] > k; --j) out[j] = out[j - 1];
    out[j] = k;
  }
}

std::uint64_t Key(float sqr_distance, pcl::index_t index) {
  std::uint32_t bits;  // a non-negative float's bits order as the float does
  std::memcpy(&bits, &sqr_distance, sizeof bits);
  return (static_cast<std::uint64_t>(bits) << 32) | static_cast<std::uint32_t>(index);
}

void Unpack(const std::vector<std::uint64_t>& keys, pcl::Indices* indices, std::vector<float>* sqr_distances) {
  indices->resize(keys.size());
  sqr_distances->resize(keys.size());
  for (std::size_t i = 0; i < keys.size(); ++i) {
    const std::uint32_t bits = static_cast<std::uint32_t>(keys[i] >> 32);
    std::memcpy(&(*sqr_distances)[i], &bits, sizeof bits);
    (*indices)[i] = static_cast<pcl::index_t>(static_cast<std::uint32_t>(keys[i]));
  }
}

// Sorts radius results (squared distances >= 0) into FLANN's sorted order: ascending distance,
// ties by ascending index.
void SortNeighbours(pcl::Indices* indices, std::vector<float>* sqr_distances) {
  const std::size_t n = indices->size();
  if (n < 2) return;
  thread_local std::vector<std::uint64_t> keys;
  keys.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const float d = (*sqr_distances)[i];
    if (!(d >= 0.0f)) throw std::logic_error("SortNeighbours: a squared distance is negative or NaN");
    keys[i] = Key(d, (*indices)[i]);
  }
  SortKeys(&keys);
  Unpack(keys, indices, sqr_distances);
}

}  // namespace

// The cloud's finite points bucketed by cell: grouped by row (the cells' y and z), and within a
// row ordered by the cell's x, so that the 3 cells of a row (x - 1 .. x + 1) are one contiguous
// range found from the row's start.
struct SortedSearchTree3D::Grid {
  double radius = 0, cell = 0;
  double min_x = 0, min_y = 0, min_z = 0;
  std::int64_t nx = 0, ny = 0, nz = 0;
  std::vector<std::uint32_t> row_begin;  // per row (z * ny + y), into the arrays below; one past
  std::vector<std::uint32_t> cell_x;     // the cell's x, ascending within a row
  std::vector<float> x, y, z;            // the points, in that order
  std::vector<pcl::index_t> index;       // into the cloud

  std::int64_t CellX(double v) const { return static_cast<std::int64_t>(std::floor((v - min_x) / cell)); }
  std::int64_t CellY(double v) const { return static_cast<std::int64_t>(std::floor((v - min_y) / cell)); }
  std::int64_t CellZ(double v) const { return static_cast<std::int64_t>(std::floor((v - min_z) / cell)); }

  // Null when the grid would have too many rows for the cloud (a tiny radius over a large
  // cloud), or too many points or cells for 32-bit numbers: FLANN searches then.
  static std::shared_ptr<const Grid> Build(const PointCloud3D& cloud, double radius) {
    auto g = std::make_shared<Grid>();
    g->radius = radius;
    g->cell = radius * kCellMargin;
    double lo[3] = {std::numeric_limits<double>::max(), std::numeric_limits<double>::max(),
                    std::numeric_limits<double>::max()};
    double hi[3] = {-lo[0], -lo[0], -lo[0]};
    std::size_t finite = 0;
    for (const Point3D& p : cloud) {
      if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
      ++finite;
      const double v[3] = {p.x, p.y, p.z};
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], v[a]);
        hi[a] = std::max(hi[a], v[a]);
      }
    }
    if (!(g->cell > 0) || !std::isfinite(g->cell) || finite == 0 || cloud.size() >= kMaxCells) return nullptr;
    const double cells[3] = {std::floor((hi[0] - lo[0]) / g->cell) + 1, std::floor((hi[1] - lo[1]) / g->cell) + 1,
                             std::floor((hi[2] - lo[2]) / g->cell) + 1};
    const double rows = cells[1] * cells[2];
    if (!(cells[0] <= kMaxCells && rows <= std::max(kMinRowLimit, kRowsPerPoint * static_cast<double>(finite))))
      return nullptr;
    g->min_x = lo[0];
    g->min_y = lo[1];
    g->min_z = lo[2];
    g->nx = static_cast<std::int64_t>(cells[0]);
    g->ny = static_cast<std::int64_t>(cells[1]);
    g->nz = static_cast<std::int64_t>(cells[2]);
    // Counting sort by row, then each row's points by (cell x, index).
    std::vector<std::uint32_t> row_of(cloud.size()), x_of(cloud.size());
    g->row_begin.assign(static_cast<std::size_t>(rows) + 1, 0);
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      const Point3D& p = cloud[i];
      if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
        row_of[i] = std::numeric_limits<std::uint32_t>::max();
        continue;
      }
      const std::int64_t cx = std::clamp<std::int64_t>(g->CellX(p.x), 0, g->nx - 1);
      const std::int64_t cy = std::clamp<std::int64_t>(g->CellY(p.y), 0, g->ny - 1);
      const std::int64_t cz = std::clamp<std::int64_t>(g->CellZ(p.z), 0, g->nz - 1);
      row_of[i] = static_cast<std::uint32_t>(cz * g->ny + cy);
      x_of[i] = static_cast<std::uint32_t>(cx);
      ++g->row_begin[row_of[i] + 1];
    }
    for (std::size_t r = 0; r + 1 < g->row_begin.size(); ++r) g->row_begin[r + 1] += g->row_begin[r];
    std::vector<std::uint64_t> order(finite);
    std::vector<std::uint32_t> fill(g->row_begin.begin(), g->row_begin.end() - 1);
    for (std::size_t i = 0; i < cloud.size(); ++i)
      if (row_of[i] != std::numeric_limits<std::uint32_t>::max())
        order[fill[row_of[i]]++] = (static_cast<std::uint64_t>(x_of[i]) << 32) | static_cast<std::uint32_t>(i);
    for (std::size_t r = 0; r + 1 < g->row_begin.size(); ++r)
      if (g->row_begin[r + 1] - g->row_begin[r] > 1)
        std::sort(order.begin() + g->row_begin[r], order.begin() + g->row_begin[r + 1]);
    g->cell_x.resize(finite);
    g->x.resize(finite);
    g->y.resize(finite);
    g->z.resize(finite);
    g->index.resize(finite);
    for (std::size_t k = 0; k < finite; ++k) {
      const std::uint32_t i = static_cast<std::uint32_t>(order[k]);
      g->cell_x[k] = static_cast<std::uint32_t>(order[k] >> 32);
      g->x[k] = cloud[i].x;
      g->y[k] = cloud[i].y;
      g->z[k] = cloud[i].z;
      g->index[k] = static_cast<pcl::index_t>(i);
    }
    return g;
  }

  // Every point with (q - p)^2 summed over x, y, z in float, in that order, below r2: FLANN's
  // L2_Simple and its radius test. Appended as keys (distance bits, index): the distances of a
  // row's candidates first, in a loop the compiler vectorises, then kept without branches.
  void Search(const Point3D& q, float r2, std::vector<std::uint64_t>* out) const {
    const std::int64_t cx = CellX(q.x), cy = CellY(q.y), cz = CellZ(q.z);
    const std::int64_t x0 = std::max<std::int64_t>(cx - 1, 0), x1 = std::min<std::int64_t>(cx + 1, nx - 1);
    if (x0 > x1) return;
    const float qx = q.x, qy = q.y, qz = q.z;
    const float *px = x.data(), *py = y.data(), *pz = z.data();
    const pcl::index_t* pi = index.data();
    thread_local std::vector<float> d2;
    for (std::int64_t rz = std::max<std::int64_t>(cz - 1, 0); rz <= std::min<std::int64_t>(cz + 1, nz - 1); ++rz)
      for (std::int64_t ry = std::max<std::int64_t>(cy - 1, 0); ry <= std::min<std::int64_t>(cy + 1, ny - 1); ++ry) {
        const std::size_t row = static_cast<std::size_t>(rz * ny + ry);
        const std::uint32_t* rb = cell_x.data() + row_begin[row];
        const std::uint32_t* re = cell_x.data() + row_begin[row + 1];
        const std::uint32_t* b = std::lower_bound(rb, re, static_cast<std::uint32_t>(x0));
        const std::uint32_t* e = std::upper_bound(b, re, static_cast<std::uint32_t>(x1));
        const std::size_t first = static_cast<std::size_t>(b - cell_x.data());
        const std::size_t n = static_cast<std::size_t>(e - b);
        if (n == 0) continue;
        if (d2.size() < n) d2.resize(n);
        float* d = d2.data();
        for (std::size_t j = 0; j < n; ++j) {
          const float tx = qx - px[first + j], ty = qy - py[first + j], tz = qz - pz[first + j];
          float s = 0.0f;
          s += tx * tx;
          s += ty * ty;
          s += tz * tz;
          d[j] = s;
        }
        std::size_t kept = out->size();
        out->resize(kept + n);
        std::uint64_t* o = out->data();
        for (std::size_t j = 0; j < n; ++j) {
          o[kept] = Key(d[j], pi[first + j]);
          kept += d[j] < r2;
        }
        out->resize(kept);
      }
  }
};

SortedSearchTree3D::SortedSearchTree3D() : SearchTree3D(/*sorted=*/true) { tree_->setSortedResults(false); }
SortedSearchTree3D::~SortedSearchTree3D() = default;

void SortedSearchTree3D::setInputCloud(const PointCloudConstPtr& cloud, const IndicesConstPtr& indices) {
  std::lock_guard<std::mutex> lock(mutex_);
  input_ = cloud;
  indices_ = indices;
  std::atomic_store(&grid_, std::shared_ptr<const Grid>());
  // Over an index subset FLANN's tie order follows the subset's order, not the cloud's: FLANN
  // sorts.
  use_grid_ = !indices && cloud;
  tree_->setSortedResults(!use_grid_);
  flann_built_ = false;
}

void SortedSearchTree3D::BuildFlann() const {
  if (flann_built_) return;
  std::lock_guard<std::mutex> lock(mutex_);
  if (flann_built_) return;
  tree_->setInputCloud(input_, indices_);
  flann_built_ = true;
}

void SortedSearchTree3D::setSortedResults(bool sorted) { sorted_results_ = sorted; }

std::shared_ptr<const SortedSearchTree3D::Grid> SortedSearchTree3D::GridFor(double radius) const {
  std::shared_ptr<const Grid> g = std::atomic_load(&grid_);
  if (g && g->radius == radius) return g;
  // One build: a thread arriving meanwhile waits for it rather than building its own.
  std::lock_guard<std::mutex> lock(mutex_);
  g = std::atomic_load(&grid_);
  if (g && g->radius == radius) return g;
  g = Grid::Build(*input_, radius);
  if (g) std::atomic_store(&grid_, g);
  return g;
}

int SortedSearchTree3D::nearestKSearch(const Point3D& point, int k, pcl::Indices& k_indices,
                                       std::vector<float>& k_sqr_distances) const {
  // On the grid a radius search built, when the k nearest lie within its radius: the block of
  // cells around the point holds every point nearer than that, so its k smallest (distance, index)
  // keys are FLANN's k nearest. FLANN orders equal distances as its traversal meets them, so a tie
  // among the k, or between the k-th and the next, goes to FLANN.
  const std::shared_ptr<const Grid> grid = use_grid_ && k > 0 ? std::atomic_load(&grid_) : nullptr;
  if (grid && std::isfinite(point.x) && std::isfinite(point.y) && std::isfinite(point.z)) {
    thread_local std::vector<std::uint64_t> keys;
    keys.clear();
    grid->Search(point, static_cast<float>(grid->radius * grid->radius), &keys);
    const std::size_t want = static_cast<std::size_t>(k);
    if (keys.size() >= want) {
      const std::size_t check = std::min(want + 1, keys.size());  // the k nearest and the next
      if (keys.size() > check) std::nth_element(keys.begin(), keys.begin() + (check - 1), keys.end());
      std::sort(keys.begin(), keys.begin() + check);
      bool tie = false;
      for (std::size_t i = 1; i < check; ++i) tie |= (keys[i] >> 32) == (keys[i - 1] >> 32);
      if (!tie) {
        keys.resize(want);
        Unpack(keys, &k_indices, &k_sqr_distances);
        return k;
      }
    }
  }
  BuildFlann();
  return tree_->nearestKSearch(point, k, k_indices, k_sqr_distances);
}

int SortedSearchTree3D::radiusSearch(const Point3D& point, double radius, pcl::Indices& k_indices,
                                     std::vector<float>& k_sqr_distances, unsigned int max_nn) const {
  const std::shared_ptr<const Grid> grid = use_grid_ && radius > 0 ? GridFor(radius) : nullptr;
  if (!grid) {
    // FLANN: sorted already over an index subset; otherwise unsorted, sorted here. With max_nn
    // set, FLANN keeps the max_nn smallest (distance, index) pairs whether or not it sorts.
    BuildFlann();
    const int n = tree_->radiusSearch(point, radius, k_indices, k_sqr_distances, max_nn);
    if (sorted_results_ && use_grid_) SortNeighbours(&k_indices, &k_sqr_distances);
    return n;
  }
  thread_local std::vector<std::uint64_t> keys;
  keys.clear();
  grid->Search(point, static_cast<float>(radius * radius), &keys);  // PCL's cast of the radius
  if (sorted_results_ || (max_nn > 0 && max_nn < keys.size())) SortKeys(&keys);
  if (max_nn > 0 && max_nn < keys.size()) keys.resize(max_nn);  // the max_nn nearest, as FLANN's
  Unpack(keys, &k_indices, &k_sqr_distances);
  return static_cast<int>(keys.size());
}

SearchTree3D::Ptr SortedTree(const PointCloud3D::ConstPtr& cloud) {
  SearchTree3D::Ptr tree(new SortedSearchTree3D);
  tree->setInputCloud(cloud);
  return tree;
}

}  // namespace mdreg::eval
