// One side of the 3D pipeline: voxel grid, normals, one shared keypoint set, descriptors.
#include <pcl/console/print.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/keypoints/iss_3d.h>
#include <pcl/search/kdtree.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <tuple>

#include "features3d/features3d_internal.hpp"
#include "features3d/parallel3d.hpp"
#include "features3d/shot_frames.hpp"
#include "mdreg/error.hpp"

namespace mdreg::eval {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Maps detector output positions to the nearest cloud point (descriptors are computed at cloud
// points), dropping duplicates; ascending cloud order.
template <typename PointT>
std::vector<int> SnapToCloud(const pcl::PointCloud<PointT>& positions, const PointCloud3D::ConstPtr& cloud) {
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
std::vector<int> UniformKeypoints(const PointCloud3D& cloud, double cell_m) {
  std::map<std::tuple<long, long, long>, std::pair<float, int>> best;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const auto& p = cloud[i];
    const double fx = p.x / cell_m, fy = p.y / cell_m, fz = p.z / cell_m;
    const auto key = std::make_tuple(static_cast<long>(std::floor(fx)), static_cast<long>(std::floor(fy)),
                                     static_cast<long>(std::floor(fz)));
    const double dx = fx - std::floor(fx) - 0.5, dy = fy - std::floor(fy) - 0.5, dz = fz - std::floor(fz) - 0.5;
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

std::vector<int> DetectKeypoints(const PointCloud3D::Ptr& cloud, const Features3DOptions& o, const Derived3D& d) {
  if (o.keypoints == Keypoints3D::kUniform) return UniformKeypoints(*cloud, d.uniform_radius_m);
  if (o.keypoints == Keypoints3D::kIss) {
    pcl::ISSKeypoint3D<Point3D, Point3D> iss;
    iss.setInputCloud(cloud);
    iss.setSearchMethod(SortedTree(cloud));
    iss.setSalientRadius(6 * d.leaf_size_m);
    iss.setNonMaxRadius(4 * d.leaf_size_m);
    iss.setThreshold21(0.975);
    iss.setThreshold32(0.975);
    iss.setMinNeighbors(5);
    iss.setNumberOfThreads(1);  // OMP off: the driver parallelises
    PointCloud3D found;
    iss.compute(found);
    return SnapToCloud(found, cloud);
  }
  // PCL's SIFTKeypoint, in parallel (parallel3d.hpp).
  const pcl::PointCloud<pcl::PointXYZ> found =
      ParallelSiftKeypoints(cloud, static_cast<float>(d.sift_min_scale_m), o.sift_octaves, o.sift_scales_per_octave,
                            static_cast<float>(o.sift_min_contrast));
  return SnapToCloud(found, cloud);
}

void ComputeDescriptor(const Descriptor3DSlot& slot, const Prepared3D& p, const ::mdreg::Cloud3D& view,
                       Descriptors3D* out) {
  const auto t0 = Clock::now();
  out->measure_id = slot.measure_id;
  try {
    const Descriptors3DOut found = slot.descriptor->Compute(view);
    const std::size_t k = p.keypoint_indices.size();
    if (found.dims <= 0 && k > 0) throw Error("dims = " + std::to_string(found.dims) + " (expected >= 1)");
    const std::size_t want = k * static_cast<std::size_t>(std::max(found.dims, 0));
    if (found.data.size() != want)
      throw Error("returned " + std::to_string(found.data.size()) + " floats for " + std::to_string(k) +
                  " keypoints x " + std::to_string(found.dims) + " dims (expected " + std::to_string(want) + ")");
    out->dims = found.dims;
    for (std::size_t r = 0; r < k; ++r) {
      const float* h = found.data.data() + r * found.dims;
      if (!std::all_of(h, h + found.dims, [](float v) { return std::isfinite(v); })) continue;  // no descriptor
      out->rows.push_back(static_cast<int>(r));
      out->data.insert(out->data.end(), h, h + found.dims);
    }
  } catch (const std::exception& e) {
    out->rows.clear();
    out->data.clear();
    out->error = slot.name + ": " + e.what();
  }
  out->seconds = Since(t0);
}

}  // namespace

std::shared_ptr<const Prepared3D> Prepare3D(const Frame& frame, const Features3DOptions& options,
                                            const Derived3D& derived,
                                            const std::vector<Descriptor3DSlot>& descriptors) {
  const auto t_start = Clock::now();
  options.Check();
  frame.Check("3D frame");
  std::vector<int> measure_ids;
  for (const Descriptor3DSlot& slot : descriptors) {
    if (!slot.descriptor) throw Error("Prepare3D: descriptor " + slot.name + " is null");
    measure_ids.push_back(slot.measure_id);
  }
  if (!(derived.leaf_size_m > 0 && derived.normal_radius_m > 0 && derived.descriptor_radius_m > 0))
    throw Error("Prepare3D: derived parameters are not set (call DeriveParameters3D)");
  auto p = std::make_shared<Prepared3D>();
  p->frame = frame;
  p->info.measures = measure_ids;

  // Voxel grid over the valid points.
  auto t0 = Clock::now();
  PointCloud3D::Ptr raw(new PointCloud3D);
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
  PointCloud3D::Ptr down(new PointCloud3D);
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
    // PCL's NormalEstimation, in parallel (parallel3d.hpp).
    const Normals3D normals = ParallelNormals(down, SortedTree(down), derived.normal_radius_m, Eigen::Vector3f::Zero());
    for (std::size_t i = 0; i < down->size(); ++i) {
      const auto& n = normals[i];
      if (!std::isfinite(n.normal_x) || !std::isfinite(n.normal_y) || !std::isfinite(n.normal_z)) continue;
      p->cloud->push_back((*down)[i]);
      p->normals->push_back(n);
    }
  }
  p->info.seconds["normals"] = Since(t0);
  p->info.points = p->cloud->size();

  t0 = Clock::now();
  if (p->cloud->size() >= 3) {
    p->keypoint_indices = DetectKeypoints(p->cloud, options, derived);
    p->info.keypoint_detector = ToString(options.keypoints);
    if (options.keypoints == Keypoints3D::kSift && p->keypoint_indices.size() < options.min_keypoints) {
      Features3DOptions uniform = options;
      uniform.keypoints = Keypoints3D::kUniform;
      p->keypoint_indices = DetectKeypoints(p->cloud, uniform, derived);
      p->info.keypoint_detector = ToString(Keypoints3D::kUniform);
    }
    if (p->keypoint_indices.size() > options.max_keypoints) {
      // An evenly spread, deterministic subset (cloud order is voxel order).
      std::vector<int> kept;
      const double stride = static_cast<double>(p->keypoint_indices.size()) / options.max_keypoints;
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

  p->flat_xyz.reserve(3 * p->cloud->size());
  p->flat_normals.reserve(3 * p->cloud->size());
  p->flat_rgb.reserve(3 * p->cloud->size());
  for (std::size_t i = 0; i < p->cloud->size(); ++i) {
    const Point3D& q = (*p->cloud)[i];
    const pcl::Normal& n = (*p->normals)[i];
    p->flat_xyz.insert(p->flat_xyz.end(), {q.x, q.y, q.z});
    p->flat_normals.insert(p->flat_normals.end(), {n.normal_x, n.normal_y, n.normal_z});
    p->flat_rgb.insert(p->flat_rgb.end(), {q.r, q.g, q.b});
  }
  const ::mdreg::Cloud3D view = CloudView(*p, derived);
  p->descriptors.resize(descriptors.size());
  {
    const ShotFramesScope shot_frames(view);  // SHOT352's and SHOT1344's frames computed once
    tbb::parallel_for(std::size_t(0), descriptors.size(),
                      [&](std::size_t k) { ComputeDescriptor(descriptors[k], *p, view, &p->descriptors[k]); });
  }
  for (std::size_t k = 0; k < descriptors.size(); ++k) {
    p->info.valid_descriptors.push_back(p->descriptors[k].rows.size());
    p->info.seconds[descriptors[k].name] = p->descriptors[k].seconds;
  }
  p->info.seconds["total"] = Since(t_start);
  return p;
}

Prepared3DInfo Info(const Prepared3D& prepared) { return prepared.info; }

std::string DescriptorError(const Prepared3D& prepared, int measure_id) {
  const Descriptors3D* d = prepared.Find(measure_id);
  if (!d) return "measure " + std::to_string(measure_id) + " was not prepared";
  return d->error;
}

::mdreg::Cloud3D CloudView(const Prepared3D& p, const Derived3D& derived) {
  ::mdreg::Cloud3D v;
  v.width = p.frame.width;
  v.height = p.frame.height;
  v.frame_xyz = p.frame.xyz.data();
  v.frame_rgb = p.frame.rgb.data();
  v.points = p.cloud->size();
  v.xyz = p.flat_xyz.data();
  v.normals = p.flat_normals.data();
  v.rgb = p.flat_rgb.data();
  v.keypoints = p.keypoint_indices.size();
  v.keypoint_indices = p.keypoint_indices.data();
  v.leaf_size_m = derived.leaf_size_m;
  v.normal_radius_m = derived.normal_radius_m;
  v.descriptor_radius_m = derived.descriptor_radius_m;
  return v;
}

std::vector<Eigen::Vector3f> KeypointPositions(const Prepared3D& prepared) {
  std::vector<Eigen::Vector3f> out;
  for (std::size_t i = 0; i < prepared.keypoint_indices.size(); ++i)
    out.push_back(prepared.Keypoint(static_cast<int>(i)));
  return out;
}

void SetPclConsoleQuiet(bool quiet) {
  // L_INFO and below would print on stdout; warnings and errors go to stderr.
  pcl::console::setVerbosityLevel(quiet ? pcl::console::L_ERROR : pcl::console::L_WARN);
}

}  // namespace mdreg::eval
