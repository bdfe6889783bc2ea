// One side of the 3D pipeline: voxel grid, normals, one shared keypoint set, descriptors.
#include <pcl/features/fpfh.h>
#include <pcl/features/normal_3d.h>
#include <pcl/features/shot.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/keypoints/iss_3d.h>
#include <pcl/keypoints/sift_keypoint.h>
#include <pcl/search/kdtree.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <tuple>

#include "features3d/features3d_internal.hpp"
#include "mdreg/error.hpp"

namespace mdreg::eval {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

const char* DescriptorName(int id) {
  switch (id) {
    case kFpfh: return "FPFH";
    case kShot352: return "SHOT352";
    case kShot1344: return "SHOT1344";
    default: return nullptr;
  }
}

pcl::search::KdTree<Point3D>::Ptr Tree(const Cloud3D::ConstPtr& cloud) {
  pcl::search::KdTree<Point3D>::Ptr tree(new pcl::search::KdTree<Point3D>(/*sorted=*/true));
  tree->setInputCloud(cloud);
  return tree;
}

// Maps detector output positions to the nearest cloud point (descriptors are computed at cloud
// points), dropping duplicates; ascending cloud order.
template <typename PointT>
std::vector<int> SnapToCloud(const pcl::PointCloud<PointT>& positions, const Cloud3D::ConstPtr& cloud) {
  pcl::KdTreeFLANN<Point3D> tree;
  tree.setInputCloud(cloud);
  std::vector<int> idx(1);
  std::vector<float> d2(1);
  std::vector<int> out;
  for (const auto& p : positions) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    Point3D q;
    q.x = p.x;
    q.y = p.y;
    q.z = p.z;
    if (tree.nearestKSearch(q, 1, idx, d2) == 1) out.push_back(idx[0]);
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

// One point per cell of a grid of the given size: the one nearest the cell centre.
std::vector<int> UniformKeypoints(const Cloud3D& cloud, double cell_m) {
  std::map<std::tuple<long, long, long>, std::pair<float, int>> best;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const auto& p = cloud[i];
    const double fx = p.x / cell_m, fy = p.y / cell_m, fz = p.z / cell_m;
    const auto key = std::make_tuple(static_cast<long>(std::floor(fx)),
                                     static_cast<long>(std::floor(fy)),
                                     static_cast<long>(std::floor(fz)));
    const double dx = fx - std::floor(fx) - 0.5, dy = fy - std::floor(fy) - 0.5,
                 dz = fz - std::floor(fz) - 0.5;
    const float d2 = static_cast<float>(dx * dx + dy * dy + dz * dz);
    auto it = best.find(key);
    if (it == best.end() || d2 < it->second.first) best[key] = {d2, static_cast<int>(i)};
  }
  std::vector<int> out;
  out.reserve(best.size());
  for (const auto& kv : best) out.push_back(kv.second.second);
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<int> DetectKeypoints(const Cloud3D::Ptr& cloud, const Features3DOptions& o,
                                 const Derived3D& d) {
  if (o.keypoints == "uniform") return UniformKeypoints(*cloud, d.uniform_radius_m);
  if (o.keypoints == "iss") {
    pcl::ISSKeypoint3D<Point3D, Point3D> iss;
    iss.setInputCloud(cloud);
    iss.setSearchMethod(Tree(cloud));
    iss.setSalientRadius(6 * d.leaf_size_m);
    iss.setNonMaxRadius(4 * d.leaf_size_m);
    iss.setThreshold21(0.975);
    iss.setThreshold32(0.975);
    iss.setMinNeighbors(5);
    iss.setNumberOfThreads(1);  // OMP off: the driver parallelises
    Cloud3D found;
    iss.compute(found);
    return SnapToCloud(found, cloud);
  }
  pcl::SIFTKeypoint<Point3D, pcl::PointWithScale> sift;
  sift.setInputCloud(cloud);
  sift.setSearchMethod(Tree(cloud));
  sift.setScales(static_cast<float>(d.sift_min_scale_m), o.sift_octaves, o.sift_scales_per_octave);
  sift.setMinimumContrast(static_cast<float>(o.sift_min_contrast));
  pcl::PointCloud<pcl::PointWithScale> found;
  sift.compute(found);
  return SnapToCloud(found, cloud);
}

template <typename Estimator, typename Signature>
void Describe(Estimator& est, const Prepared3D& p, const Derived3D& d, int dims,
              Descriptors3D* out) {
  pcl::IndicesPtr indices(new pcl::Indices(p.keypoint_indices.begin(), p.keypoint_indices.end()));
  est.setInputCloud(p.cloud);
  est.setInputNormals(p.normals);
  est.setIndices(indices);
  est.setSearchMethod(Tree(p.cloud));
  est.setRadiusSearch(dims == 33 ? d.fpfh_radius_m : d.descriptor_radius_m);
  pcl::PointCloud<Signature> sig;
  est.compute(sig);
  out->dims = dims;
  for (std::size_t k = 0; k < sig.size() && k < p.keypoint_indices.size(); ++k) {
    const float* h = reinterpret_cast<const float*>(&sig[k]);  // descriptor first in the struct
    bool finite = true;
    double sum = 0;
    for (int j = 0; j < dims; ++j) {
      finite = finite && std::isfinite(h[j]);
      sum += std::abs(h[j]);
    }
    if (!finite || sum == 0) continue;  // no support: PCL writes NaN (SHOT) or zeros
    out->rows.push_back(static_cast<int>(k));
    out->data.insert(out->data.end(), h, h + dims);
  }
}

void ComputeDescriptor(int id, const Prepared3D& p, const Derived3D& d, Descriptors3D* out) {
  const auto t0 = Clock::now();
  out->measure_id = id;
  if (p.keypoint_indices.empty()) {
    out->dims = id == kFpfh ? 33 : id == kShot352 ? 352 : 1344;
  } else if (id == kFpfh) {
    pcl::FPFHEstimation<Point3D, pcl::Normal, pcl::FPFHSignature33> est;
    Describe<decltype(est), pcl::FPFHSignature33>(est, p, d, 33, out);
  } else if (id == kShot352) {
    pcl::SHOTEstimation<Point3D, pcl::Normal, pcl::SHOT352> est;
    Describe<decltype(est), pcl::SHOT352>(est, p, d, 352, out);
  } else {
    pcl::SHOTColorEstimation<Point3D, pcl::Normal, pcl::SHOT1344> est;
    Describe<decltype(est), pcl::SHOT1344>(est, p, d, 1344, out);
  }
  out->seconds = Since(t0);
}

}  // namespace

std::shared_ptr<const Prepared3D> Prepare3D(const Frame& frame, const Features3DOptions& options,
                                            const Derived3D& derived,
                                            const std::vector<int>& measure_ids) {
  const auto t_start = Clock::now();
  options.Check();
  frame.Check("3D frame");
  for (int id : measure_ids) {
    if (!DescriptorName(id))
      throw Error("Prepare3D: measure id " + std::to_string(id) +
                  " is not a 3D descriptor (FPFH 4, SHOT352 5, SHOT1344 6)");
  }
  if (!(derived.leaf_size_m > 0 && derived.normal_radius_m > 0 && derived.descriptor_radius_m > 0 &&
        derived.fpfh_radius_m > 0))
    throw Error("Prepare3D: derived parameters are not set (call DeriveParameters3D)");
  auto p = std::make_shared<Prepared3D>();
  p->frame = frame;
  p->info.measures = measure_ids;

  // Voxel grid over the valid points.
  auto t0 = Clock::now();
  Cloud3D::Ptr raw(new Cloud3D);
  raw->reserve(frame.CountValid());
  for (std::size_t i = 0; i < frame.Pixels(); ++i) {
    const float* xyz = &frame.xyz[3 * i];
    if (!frame.IsValid(i) || xyz[2] > options.max_depth_m) continue;
    const std::uint8_t* c = &frame.rgb[3 * i];
    Point3D q;
    q.x = xyz[0];
    q.y = xyz[1];
    q.z = xyz[2];
    q.r = c[0];
    q.g = c[1];
    q.b = c[2];
    q.a = 255;
    raw->push_back(q);
  }
  Cloud3D::Ptr down(new Cloud3D);
  if (!raw->empty()) {
    pcl::VoxelGrid<Point3D> grid;
    grid.setInputCloud(raw);
    const float leaf = static_cast<float>(derived.leaf_size_m);
    grid.setLeafSize(leaf, leaf, leaf);
    grid.filter(*down);
  }
  p->info.seconds["downsample"] = Since(t0);

  // Normals, oriented towards the camera; points without one are dropped.
  t0 = Clock::now();
  if (down->size() >= 3) {
    pcl::NormalEstimation<Point3D, pcl::Normal> ne;
    ne.setInputCloud(down);
    ne.setSearchMethod(Tree(down));
    ne.setRadiusSearch(derived.normal_radius_m);
    ne.setViewPoint(0, 0, 0);
    Normals3D normals;
    ne.compute(normals);
    for (std::size_t i = 0; i < down->size(); ++i) {
      const auto& n = normals[i];
      if (!std::isfinite(n.normal_x) || !std::isfinite(n.normal_y) || !std::isfinite(n.normal_z))
        continue;
      p->cloud->push_back((*down)[i]);
      p->normals->push_back(n);
    }
  }
  p->info.seconds["normals"] = Since(t0);
  p->info.points = p->cloud->size();

  t0 = Clock::now();
  if (p->cloud->size() >= 3) {
    p->keypoint_indices = DetectKeypoints(p->cloud, options, derived);
    p->info.keypoint_detector = options.keypoints;
    if (options.keypoints == "sift" && p->keypoint_indices.size() < options.min_keypoints) {
      Features3DOptions uniform = options;
      uniform.keypoints = "uniform";
      p->keypoint_indices = DetectKeypoints(p->cloud, uniform, derived);
      p->info.keypoint_detector = "uniform";
    }
    if (p->keypoint_indices.size() > options.max_keypoints) {
      // An evenly spread, deterministic subset (cloud order is voxel order).
      std::vector<int> kept;
      const double stride =
          static_cast<double>(p->keypoint_indices.size()) / options.max_keypoints;
      for (std::size_t k = 0; k < options.max_keypoints; ++k)
        kept.push_back(p->keypoint_indices[static_cast<std::size_t>(k * stride)]);
      p->keypoint_indices = std::move(kept);
    }
  }
  p->info.seconds["keypoints"] = Since(t0);
  p->info.keypoints = p->keypoint_indices.size();
  if (raw->empty()) {
    p->info.reason = "no valid depth";
  } else if (p->cloud->size() < 3) {
    p->info.reason = "no points with a normal after the voxel grid";
  } else if (p->keypoint_indices.empty()) {
    p->info.reason = "no keypoints";
  }

  p->descriptors.resize(measure_ids.size());
  tbb::parallel_for(std::size_t(0), measure_ids.size(), [&](std::size_t k) {
    ComputeDescriptor(measure_ids[k], *p, derived, &p->descriptors[k]);
  });
  for (const auto& d : p->descriptors) {
    p->info.valid_descriptors.push_back(d.rows.size());
    p->info.seconds[DescriptorName(d.measure_id)] = d.seconds;
  }
  p->info.seconds["total"] = Since(t_start);
  return p;
}

Prepared3DInfo Info(const Prepared3D& prepared) { return prepared.info; }

std::vector<Eigen::Vector3f> KeypointPositions(const Prepared3D& prepared) {
  std::vector<Eigen::Vector3f> out;
  for (std::size_t i = 0; i < prepared.keypoint_indices.size(); ++i)
    out.push_back(prepared.Keypoint(static_cast<int>(i)));
  return out;
}

}  // namespace mdreg::eval
