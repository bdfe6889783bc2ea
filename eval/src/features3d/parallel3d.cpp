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
#include <cmath>
#include <limits>
#include <memory>

namespace mdreg::eval {
namespace {

constexpr std::size_t kChunkPoints = 1024;

std::size_t Chunks(std::size_t n) { return (n + kChunkPoints - 1) / kChunkPoints; }

// The extrema's neighbourhood: each point's 25 nearest neighbours (PCL's findScaleSpaceExtrema).
constexpr int kNeighbours = 25;

// Each point's kNeighbours nearest, taken from its sorted radius search when they are within it:
// `nearest` holds them row by row, `found[i]` says whether row i was filled. A row is filled only
// when no two of the kNeighbours nearest, nor the last of them and the next, are at the same
// distance: the sorted tree's own rule for answering a k-nearest search from the radius search's
// points (sorted_tree.hpp), whose answer this then is. Otherwise the tree is asked.
struct Nearest {
  std::vector<pcl::index_t> nearest;
  std::vector<char> found;
};

// The octave's difference of Gaussians at every point, row-major (point x scale - 1), as PCL's
// SIFTKeypoint::computeScaleSpace computes it: a Gaussian-weighted mean of the intensity over the
// neighbours within 3 sigma, one radius search at the largest scale serving all scales. Keeps
// each point's nearest neighbours for Extrema (the same searches would find them again).
std::vector<float> ScaleSpace(const PointCloud3D& cloud, const SearchTree3D& tree, const std::vector<float>& scales,
                              Nearest* nearest) {
  nearest->nearest.assign(cloud.size() * kNeighbours, 0);
  nearest->found.assign(cloud.size(), 0);
  const pcl::SIFTKeypointFieldSelector<Point3D> intensity;
  const std::size_t cols = scales.size() - 1;
  std::vector<float> dog(cloud.size() * cols);
  const float max_radius = 3.0f * scales.back();
  // Each point's intensity once (PCL's selector recomputes it for every scale: the same value).
  std::vector<float> value(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) value[i] = intensity(cloud[i]);
  tbb::parallel_for(std::size_t(0), Chunks(cloud.size()), [&](std::size_t chunk) {
    pcl::Indices nn;
    std::vector<float> d2, v;
    const std::size_t end = std::min(cloud.size(), (chunk + 1) * kChunkPoints);
    for (std::size_t i = chunk * kChunkPoints; i < end; ++i) {
      tree.radiusSearch(static_cast<pcl::index_t>(i), max_radius, nn, d2);
      if (nn.size() >= static_cast<std::size_t>(kNeighbours)) {
        const std::size_t check = std::min<std::size_t>(kNeighbours + 1, nn.size());
        bool tie = false;
        for (std::size_t k = 1; k < check; ++k) tie |= d2[k] == d2[k - 1];
        if (!tie) {
          std::copy_n(nn.begin(), kNeighbours, nearest->nearest.begin() + i * kNeighbours);
          nearest->found[i] = 1;
        }
      }
      v.resize(nn.size());
      for (std::size_t k = 0; k < nn.size(); ++k) v[k] = value[nn[k]];
      float response = 0.0f;
      for (std::size_t s = 0; s < scales.size(); ++s) {
        const float sigma2 = powf(scales[s], 2.0f);
        float num = 0.0f, den = 0.0f;
        for (std::size_t k = 0; k < nn.size(); ++k) {
          if (!(d2[k] <= 9 * sigma2)) break;  // sorted: every further neighbour is beyond 3 sigma
          const float w = std::exp(-0.5f * d2[k] / sigma2);
          num += v[k] * w;
          den += w;
        }
        const float previous = response;
        response = num / den;
        if (s > 0) dog[i * cols + s - 1] = response - previous;
      }
    }
  });
  return dog;
}

// PCL's SIFTKeypoint::findScaleSpaceExtrema: a point is a keypoint at an inner scale when its DoG
// has enough contrast and is the minimum (maximum) of its 25 nearest neighbours at that scale and
// strictly below (above) their extremes at the two adjacent scales. In point, then scale order.
void Extrema(const PointCloud3D& cloud, const SearchTree3D& tree, const std::vector<float>& dog, std::size_t cols,
             const Nearest& nearest, float min_contrast, std::vector<int>* points) {
  std::vector<std::vector<int>> found(Chunks(cloud.size()));
  tbb::parallel_for(std::size_t(0), found.size(), [&](std::size_t chunk) {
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
      for (std::size_t s = 0; s < cols; ++s) {
        lo[s] = std::numeric_limits<float>::max();
        hi[s] = -std::numeric_limits<float>::max();
        for (std::size_t k = 0; k < n; ++k) {
          const float d = dog[static_cast<std::size_t>(row[k]) * cols + s];
          lo[s] = std::min(lo[s], d);
          hi[s] = std::max(hi[s], d);
        }
      }
      for (std::size_t s = 1; s + 1 < cols; ++s) {
        const float v = dog[i * cols + s];
        if (!(std::abs(v) >= min_contrast)) continue;
        const bool minimum = v == lo[s] && v < lo[s - 1] && v < lo[s + 1];
        const bool maximum = v == hi[s] && v > hi[s - 1] && v > hi[s + 1];
        if (minimum || maximum) found[chunk].push_back(static_cast<int>(i));
      }
    }
  });
  for (const std::vector<int>& f : found) points->insert(points->end(), f.begin(), f.end());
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
    Nearest nearest;
    const std::vector<float> dog = ScaleSpace(*cloud, *tree, scales, &nearest);
    std::vector<int> points;
    Extrema(*cloud, *tree, dog, scales.size() - 1, nearest, min_contrast, &points);
    for (int i : points) out.push_back(pcl::PointXYZ((*cloud)[i].x, (*cloud)[i].y, (*cloud)[i].z));
    scale *= 2;
  }
  return out;
}

}  // namespace mdreg::eval
