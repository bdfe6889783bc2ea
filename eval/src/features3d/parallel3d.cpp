// Written here because PCL offers neither stage in parallel under TBB: NormalEstimationOMP would
// start OpenMP threads beside the evaluator's arena, and SIFTKeypoint has no parallel variant.
// Both passes below are split into fixed chunks of points (never by thread count) and gathered
// in chunk order, so the output is the same for any number of threads.
#include "features3d/parallel3d.hpp"

#include <pcl/features/normal_3d.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/keypoints/sift_keypoint.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>

namespace mdreg::eval {
namespace {

constexpr std::size_t kChunkPoints = 1024;

std::size_t Chunks(std::size_t n) { return (n + kChunkPoints - 1) / kChunkPoints; }

// The extrema's neighbourhood: each point's 25 nearest neighbours (PCL's findScaleSpaceExtrema).
constexpr int kNeighbours = 25;
// The scales before the last are searched at this much more than 3 sigma of the one before the last
// (and never beyond PCL's radius): far more than a float's rounding of the radius or of 9 sigma^2.
constexpr double kInnerRadiusMargin = 1.01;

// Each point's kNeighbours nearest, taken from its sorted radius search when they are within it:
// `nearest` holds them row by row, `found[i]` says whether row i was filled. A row is filled only
// when no two of the kNeighbours nearest, nor the last of them and the next, are at the same
// distance: the sorted tree's own rule for answering a k-nearest search from the radius search's
// points (sorted_tree.hpp), whose answer this then is. Otherwise the tree is asked.
struct Nearest {
  std::vector<pcl::index_t> nearest;
  std::vector<char> found;
};

// A point's Gaussian-weighted mean intensity at each scale from `first` on, and its difference of
// Gaussians from the scale before, as PCL's SIFTKeypoint::computeScaleSpace sums them: over the
// neighbours within 3 sigma, in the sorted radius search's order (`nn`, `d2`). `response` holds
// the response at the scale before `first` (unused when `first` is 0) and then the last one.
void Responses(const std::vector<float>& value, const pcl::Indices& nn, const std::vector<float>& d2,
               const std::vector<float>& scales, std::size_t first, std::size_t last, float* response, float* dog) {
  // Per neighbour, once for all scales: its intensity and PCL's -0.5 d^2 (the exponent's numerator,
  // rounded as PCL's -0.5f * d2 / sigma2 rounds its first product).
  thread_local std::vector<float> v, h;
  v.resize(nn.size());
  h.resize(nn.size());
  for (std::size_t k = 0; k < nn.size(); ++k) {
    v[k] = value[nn[k]];
    h[k] = -0.5f * d2[k];
  }
  std::size_t n = 0;  // the neighbours within 3 sigma: sorted, a prefix that grows with the scale
  for (std::size_t s = first; s <= last; ++s) {
    const float sigma2 = powf(scales[s], 2.0f);
    while (n < nn.size() && d2[n] <= 9 * sigma2) ++n;
    float num = 0.0f, den = 0.0f;
    for (std::size_t k = 0; k < n; ++k) {
      const float w = std::exp(h[k] / sigma2);
      num += v[k] * w;
      den += w;
    }
    const float previous = *response;
    *response = num / den;
    if (s > 0) dog[s - 1] = *response - previous;
  }
}

// The octave's difference of Gaussians, row-major (point x scale - 1), as PCL's
// SIFTKeypoint::computeScaleSpace computes it, at every point for every scale but the last. PCL
// makes one radius search at the last scale's 3 sigma serve every scale; the scales before it
// only read the neighbours within their own 3 sigma, the sorted search's first ones, so a search
// at a radius a little over the scale before's 3 sigma (never over PCL's) gives them the same
// neighbours in the same order, 16 % fewer points at 8 scales an octave. The last scale is
// computed by LastScale, where Extrema needs it. Keeps each point's nearest neighbours for
// Extrema (the same searches would find them again) and its response at the scale before the
// last (`before_last`).
std::vector<float> ScaleSpace(const PointCloud3D& cloud, const SearchTree3D& tree, const std::vector<float>& scales,
                              const std::vector<float>& value, Nearest* nearest, std::vector<float>* before_last) {
  nearest->nearest.assign(cloud.size() * kNeighbours, 0);
  nearest->found.assign(cloud.size(), 0);
  const std::size_t cols = scales.size() - 1;
  std::vector<float> dog(cloud.size() * cols, std::numeric_limits<float>::quiet_NaN());
  before_last->assign(cloud.size(), 0.0f);
  const double radius = std::min<double>(3.0f * scales.back(), 3.0 * scales[cols - 1] * kInnerRadiusMargin);
  tbb::parallel_for(std::size_t(0), Chunks(cloud.size()), [&](std::size_t chunk) {
    pcl::Indices nn;
    std::vector<float> d2;
    const std::size_t end = std::min(cloud.size(), (chunk + 1) * kChunkPoints);
    for (std::size_t i = chunk * kChunkPoints; i < end; ++i) {
      tree.radiusSearch(static_cast<pcl::index_t>(i), radius, nn, d2);
      if (nn.size() >= static_cast<std::size_t>(kNeighbours)) {
        const std::size_t check = std::min<std::size_t>(kNeighbours + 1, nn.size());
        bool tie = false;
        for (std::size_t k = 1; k < check; ++k) tie |= d2[k] == d2[k - 1];
        if (!tie) {
          std::copy_n(nn.begin(), kNeighbours, nearest->nearest.begin() + i * kNeighbours);
          nearest->found[i] = 1;
        }
      }
      float response = 0.0f;
      Responses(value, nn, d2, scales, 0, cols - 1, &response, dog.data() + i * cols);
      (*before_last)[i] = response;
    }
  });
  return dog;
}

// The last scale's difference of Gaussians at the points `need` lists, ascending, from PCL's own
// radius search (3 sigma of the last scale).
void LastScale(const SearchTree3D& tree, const std::vector<float>& scales, const std::vector<float>& value,
               const std::vector<float>& before_last, const std::vector<int>& need, std::vector<float>* dog) {
  const std::size_t cols = scales.size() - 1;
  const float max_radius = 3.0f * scales.back();
  tbb::parallel_for(std::size_t(0), Chunks(need.size()), [&](std::size_t chunk) {
    pcl::Indices nn;
    std::vector<float> d2;
    const std::size_t end = std::min(need.size(), (chunk + 1) * kChunkPoints);
    for (std::size_t k = chunk * kChunkPoints; k < end; ++k) {
      const std::size_t i = static_cast<std::size_t>(need[k]);
      tree.radiusSearch(static_cast<pcl::index_t>(i), max_radius, nn, d2);
      float response = before_last[i];
      Responses(value, nn, d2, scales, cols, cols, &response, dog->data() + i * cols);
    }
  });
}

// The least and greatest of a row of neighbours' DoG at scale s.
void Extremes(const std::vector<float>& dog, std::size_t cols, const pcl::index_t* row, std::size_t n, std::size_t s,
              float* lo, float* hi) {
  *lo = std::numeric_limits<float>::max();
  *hi = -std::numeric_limits<float>::max();
  for (std::size_t k = 0; k < n; ++k) {
    const float d = dog[static_cast<std::size_t>(row[k]) * cols + s];
    *lo = std::min(*lo, d);
    *hi = std::max(*hi, d);
  }
}

// PCL's SIFTKeypoint::findScaleSpaceExtrema: a point is a keypoint at an inner scale when its DoG
// has enough contrast and is the minimum (maximum) of its 25 nearest neighbours at that scale and
// strictly below (above) their extremes at the two adjacent scales. In point, then scale order.
// The last inner scale compares with the last scale, which ScaleSpace left out: it is computed
// (LastScale) at the neighbours of the points that pass every other test there, and only they are
// then tested against it.
void Extrema(const PointCloud3D& cloud, const SearchTree3D& tree, const std::vector<float>& scales,
             const std::vector<float>& value, const std::vector<float>& before_last, std::vector<float>* dog_io,
             const Nearest& nearest, float min_contrast, std::vector<int>* points) {
  std::vector<float>& dog = *dog_io;
  const std::size_t cols = scales.size() - 1;
  const std::size_t inner = cols - 2;  // the last inner scale
  std::vector<char> hit(cloud.size() * cols, 0);
  struct Candidate {  // a point that passes every test at the last inner scale but the last scale's
    std::size_t point;
    bool minimum, maximum;
    std::array<pcl::index_t, kNeighbours> row;
    std::size_t n;
  };
  std::vector<std::vector<Candidate>> candidates(Chunks(cloud.size()));
  tbb::parallel_for(std::size_t(0), candidates.size(), [&](std::size_t chunk) {
    pcl::Indices nn(kNeighbours);
    std::vector<float> d2(kNeighbours);
    std::vector<float> lo(cols), hi(cols);
    const std::size_t end = std::min(cloud.size(), (chunk + 1) * kChunkPoints);
    for (std::size_t i = chunk * kChunkPoints; i < end; ++i) {
      const pcl::index_t* row = nearest.nearest.data() + i * kNeighbours;
      std::size_t n = kNeighbours;
      if (!nearest.found[i]) {
        n = tree.nearestKSearch(static_cast<pcl::index_t>(i), kNeighbours, nn, d2);
        row = nn.data();
      }
      for (std::size_t s = 0; s < cols - 1; ++s) Extremes(dog, cols, row, n, s, &lo[s], &hi[s]);
      for (std::size_t s = 1; s <= inner; ++s) {
        const float v = dog[i * cols + s];
        if (!(std::abs(v) >= min_contrast)) continue;
        const bool minimum = v == lo[s] && v < lo[s - 1];
        const bool maximum = v == hi[s] && v > hi[s - 1];
        if (s < inner) {
          hit[i * cols + s] = (minimum && v < lo[s + 1]) || (maximum && v > hi[s + 1]);
        } else if (minimum || maximum) {
          Candidate c{i, minimum, maximum, {}, n};
          std::copy_n(row, n, c.row.begin());
          candidates[chunk].push_back(c);
        }
      }
    }
  });
  std::vector<char> needed(cloud.size(), 0);
  for (const std::vector<Candidate>& cs : candidates)
    for (const Candidate& c : cs)
      for (std::size_t k = 0; k < c.n; ++k) needed[static_cast<std::size_t>(c.row[k])] = 1;
  std::vector<int> need;
  for (std::size_t i = 0; i < cloud.size(); ++i)
    if (needed[i]) need.push_back(static_cast<int>(i));
  LastScale(tree, scales, value, before_last, need, &dog);
  for (const std::vector<Candidate>& cs : candidates)
    for (const Candidate& c : cs) {
      float lo = 0, hi = 0;
      Extremes(dog, cols, c.row.data(), c.n, cols - 1, &lo, &hi);
      const float v = dog[c.point * cols + inner];
      hit[c.point * cols + inner] = (c.minimum && v < lo) || (c.maximum && v > hi);
    }
  for (std::size_t i = 0; i < cloud.size(); ++i)
    for (std::size_t s = 1; s <= inner; ++s)
      if (hit[i * cols + s]) points->push_back(static_cast<int>(i));
}

}  // namespace

Normals3D ParallelNormals(const PointCloud3D::ConstPtr& cloud, const SearchTree3D::Ptr& tree, double radius_m,
                          const Eigen::Vector3f& viewpoint) {
  std::vector<Normals3D> parts(Chunks(cloud->size()));
  tbb::parallel_for(std::size_t(0), parts.size(), [&](std::size_t chunk) {
    auto indices = std::make_shared<pcl::Indices>();
    const std::size_t end = std::min(cloud->size(), (chunk + 1) * kChunkPoints);
    for (std::size_t i = chunk * kChunkPoints; i < end; ++i) indices->push_back(static_cast<pcl::index_t>(i));
    pcl::NormalEstimation<Point3D, pcl::Normal> ne;
    ne.setInputCloud(cloud);
    ne.setIndices(indices);
    ne.setSearchMethod(tree);  // already on `cloud`: not rebuilt, only searched (const)
    ne.setRadiusSearch(radius_m);
    ne.setViewPoint(viewpoint.x(), viewpoint.y(), viewpoint.z());
    ne.compute(parts[chunk]);
  });
  Normals3D out;
  out.reserve(cloud->size());
  for (const Normals3D& p : parts) out.insert(out.end(), p.begin(), p.end());
  return out;
}

pcl::PointCloud<pcl::PointXYZ> ParallelSiftKeypoints(const PointCloud3D::ConstPtr& input, float min_scale_m,
                                                     int octaves, int scales_per_octave, float min_contrast) {
  pcl::PointCloud<pcl::PointXYZ> out;
  PointCloud3D::Ptr cloud(new PointCloud3D(*input));
  pcl::VoxelGrid<Point3D> grid;
  float scale = min_scale_m;
  for (int octave = 0; octave < octaves; ++octave) {
    grid.setLeafSize(scale, scale, scale);
    grid.setInputCloud(cloud);
    PointCloud3D::Ptr down(new PointCloud3D);
    grid.filter(*down);
    cloud = down;
    if (cloud->size() < 25) break;  // PCL's minimum per octave
    const SearchTree3D::Ptr tree = SortedTree(cloud);
    std::vector<float> scales(scales_per_octave + 3);
    for (int s = 0; s <= scales_per_octave + 2; ++s)
      scales[s] = scale * powf(2.0f, (1.0f * static_cast<float>(s) - 1.0f) / static_cast<float>(scales_per_octave));
    // Each point's intensity once (PCL's selector recomputes it for every scale: the same value).
    const pcl::SIFTKeypointFieldSelector<Point3D> intensity;
    std::vector<float> value(cloud->size());
    for (std::size_t i = 0; i < cloud->size(); ++i) value[i] = intensity((*cloud)[i]);
    Nearest nearest;
    std::vector<float> before_last;
    std::vector<float> dog = ScaleSpace(*cloud, *tree, scales, value, &nearest, &before_last);
    std::vector<int> points;
    Extrema(*cloud, *tree, scales, value, before_last, &dog, nearest, min_contrast, &points);
    for (int i : points) out.push_back(pcl::PointXYZ((*cloud)[i].x, (*cloud)[i].y, (*cloud)[i].z));
    scale *= 2;
  }
  return out;
}

}  // namespace mdreg::eval
