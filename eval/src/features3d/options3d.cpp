// Options, their checks, and the depth-adaptive derivation of the 3D parameters.
#include <pcl/filters/voxel_grid.h>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "features3d/features3d_internal.hpp"
#include "mdreg/error.hpp"
#include "mdreg/noise.hpp"

namespace mdreg::eval {
namespace {

[[noreturn]] void Fail(const std::string& owner, const std::string& field, const Json& value, const std::string& why) {
  throw Error(owner + "." + field + " = " + value.dump() + ": " + why);
}
void Positive(const std::string& owner, const std::string& field, double v) {
  if (!(v > 0) || !std::isfinite(v)) Fail(owner, field, v, "must be a finite value > 0");
}

constexpr int kMaxLeafGrowth = 6;  // rounds of growing the leaf to meet max_points

std::size_t VoxelCount(const PointCloud3D::ConstPtr& cloud, double leaf_m) {
  pcl::VoxelGrid<Point3D> grid;
  grid.setInputCloud(cloud);
  grid.setLeafSize(leaf_m, leaf_m, leaf_m);
  grid.setDownsampleAllData(false);
  pcl::PointCloud<Point3D> out;
  grid.filter(out);
  return out.size();
}

}  // namespace

double SigmaZ(double z_m) { return KinectSigmaZ(z_m); }

void Features3DOptions::Check() const {
  const std::string o = "Features3DOptions";
  Positive(o, "leaf_size_m", leaf_size_m);
  Positive(o, "normal_radius_m", normal_radius_m);
  Positive(o, "descriptor_radius_m", descriptor_radius_m);
  Positive(o, "reference_depth_m", reference_depth_m);
  if (!(noise_leaf_sigmas >= 0) || !std::isfinite(noise_leaf_sigmas))
    Fail(o, "noise_leaf_sigmas", noise_leaf_sigmas, "must be >= 0");
  if (max_points < 100) Fail(o, "max_points", max_points, "must be >= 100");
  Positive(o, "max_depth_m", max_depth_m);
  Positive(o, "sift_min_scale_m", sift_min_scale_m);
  if (sift_octaves < 1) Fail(o, "sift_octaves", sift_octaves, "must be >= 1");
  if (sift_scales_per_octave < 1) Fail(o, "sift_scales_per_octave", sift_scales_per_octave, "must be >= 1");
  if (!(sift_min_contrast >= 0)) Fail(o, "sift_min_contrast", sift_min_contrast, "must be >= 0");
  Positive(o, "uniform_radius_m", uniform_radius_m);
  if (max_keypoints < 3) Fail(o, "max_keypoints", max_keypoints, "must be >= 3");
}

IcpOptions Ransac3DOptions::DefaultIcp() {
  IcpOptions icp;
  icp.pixel_step = 4;
  return icp;
}

void Ransac3DOptions::Check() const {
  const std::string o = "Ransac3DOptions";
  Positive(o, "threshold_m", threshold_m);
  if (max_iterations < 1) Fail(o, "max_iterations", max_iterations, "must be >= 1");
  if (!(confidence > 0 && confidence < 1)) Fail(o, "confidence", confidence, "must be in (0, 1)");
  if (refit_rounds < 0) Fail(o, "refit_rounds", refit_rounds, "must be >= 0");
  icp.Check();
}

void Match3DOptions::Check() const {
  if (!(lowe_ratio >= 0 && lowe_ratio <= 1))
    Fail("Match3DOptions", "lowe_ratio", lowe_ratio, "must be in [0, 1] (0: off)");
}

Json Derived3D::ToJson() const {
  return Json{{"profile", profile},
              {"median_depth_m", median_depth_m},
              {"sigma_z_m", sigma_z_m},
              {"pixel_spacing_m", pixel_spacing_m},
              {"leaf_size_m", leaf_size_m},
              {"normal_radius_m", normal_radius_m},
              {"descriptor_radius_m", descriptor_radius_m},
              {"sift_min_scale_m", sift_min_scale_m},
              {"uniform_radius_m", uniform_radius_m},
              {"ransac_threshold_m", ransac_threshold_m},
              {"model_points", model_points}};
}

Derived3D DeriveParameters3D(const Frame& model, const Features3DOptions& options, const Ransac3DOptions& ransac) {
  options.Check();
  ransac.Check();
  model.Check("3D model frame");
  PointCloud3D::Ptr cloud(new PointCloud3D);
  std::vector<float> depths;
  for (std::size_t i = 0; i < model.Pixels(); ++i) {
    const float* p = &model.xyz[3 * i];
    if (!model.IsValid(i) || p[2] > options.max_depth_m) continue;
    Point3D q;
    q.x = p[0];
    q.y = p[1];
    q.z = p[2];
    cloud->push_back(q);
    depths.push_back(p[2]);
  }
  if (depths.empty()) throw Error("3D model frame has no valid depth (within max_depth_m)");
  std::nth_element(depths.begin(), depths.begin() + depths.size() / 2, depths.end());
  Derived3D d;
  d.profile = ToString(options.profile);
  d.median_depth_m = depths[depths.size() / 2];
  d.sigma_z_m = SigmaZ(d.median_depth_m);
  d.pixel_spacing_m = d.median_depth_m / model.intrinsics.fx;
  if (options.profile == Profile3D::kReport) {
    d.leaf_size_m = options.leaf_size_m;
    d.normal_radius_m = options.normal_radius_m;
    d.descriptor_radius_m = options.descriptor_radius_m;
    d.sift_min_scale_m = options.sift_min_scale_m;
    d.uniform_radius_m = options.uniform_radius_m;
    d.ransac_threshold_m = ransac.threshold_m;
    d.model_points = VoxelCount(cloud, d.leaf_size_m);
    return d;
  }
  const double scale = d.median_depth_m / options.reference_depth_m;
  double leaf = std::max(scale * options.leaf_size_m, options.noise_leaf_sigmas * d.sigma_z_m);
  std::size_t count = VoxelCount(cloud, leaf);
  // The count falls roughly with the square of the leaf (surfaces); overshoot slightly.
  for (int round = 0; round < kMaxLeafGrowth && count > options.max_points; ++round) {
    leaf *= 1.02 * std::sqrt(static_cast<double>(count) / options.max_points);
    count = VoxelCount(cloud, leaf);
  }
  const double ratio = leaf / options.leaf_size_m;  // keeps the report's proportions
  d.leaf_size_m = leaf;
  d.normal_radius_m = ratio * options.normal_radius_m;
  d.descriptor_radius_m = ratio * options.descriptor_radius_m;
  d.sift_min_scale_m = ratio * options.sift_min_scale_m;
  d.uniform_radius_m = ratio * options.uniform_radius_m;
  d.ransac_threshold_m = ratio * ransac.threshold_m;
  d.model_points = count;
  return d;
}

}  // namespace mdreg::eval
