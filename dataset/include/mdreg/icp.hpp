// Dense point-to-plane ICP between organized frames (PCL), used to measure the residual motion
// between two snapshots and to refine fused estimates.
#pragma once
#include <Eigen/Core>
#include <memory>
#include <string>

#include "mdreg/frame.hpp"

namespace mdreg {

struct IcpOptions {
  int pixel_step = 2;                    // use every n-th pixel in u and v
  double voxel_m = 0.0;                  // optional voxel grid on top (0: off)
  double max_correspondence_m = 0.05;    // final association distance
  double coarse_correspondence_m = 0.2;  // first stage (0: one stage)
  int max_iterations = 40;
  double max_depth_m = 6.0;
  double normal_radius_m = 0.0;  // 0: derived from the depth (about 3x the point spacing)
  void Check() const;
  // Each field once, for configuration and JSON (eval/src/options.hpp).
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("pixel_step", s.pixel_step);
    v("voxel_m", s.voxel_m);
    v("max_correspondence_m", s.max_correspondence_m);
    v("coarse_correspondence_m", s.coarse_correspondence_m);
    v("max_iterations", s.max_iterations);
    v("max_depth_m", s.max_depth_m);
    v("normal_radius_m", s.normal_radius_m);
  }
};

struct IcpResult {
  bool converged = false;
  std::string reason;  // why not, when !converged
  Eigen::Matrix4d T_target_from_source = Eigen::Matrix4d::Identity();
  double fitness = 0;  // fraction of source points with a partner
  double rmse_m = 0;   // over those partners
  int iterations = 0;
  std::size_t source_points = 0, target_points = 0;
  double seconds = 0;  // the run, plus the target's preparation wherever that ran
};

// The association distances scaled to the frame's depth: at least `factor` Kinect axial sigmas
// at its median valid depth (KinectSigmaZ, mdreg/noise.hpp), so that a room at 4-5 m
// (sigma 2-4 cm) is not starved of partners by table-top settings; far frames also get a coarser
// pixel step and more iterations.
IcpOptions IcpOptionsForDepth(const Frame& frame, IcpOptions base = {}, double factor = 4.0);

IcpResult PointToPlaneIcp(const Frame& source, const Frame& target, const IcpOptions& options,
                          const Eigen::Matrix4d& initial = Eigen::Matrix4d::Identity());

// The target's half of that work (sampling, normals, boundary, search structures), which depends
// only on the target frame and on options' pixel_step, voxel_m, max_depth_m and normal_radius_m:
// prepared ahead, for instance while other work runs, it gives the same result as above.
struct IcpTarget;
std::shared_ptr<const IcpTarget> PrepareIcpTarget(const Frame& target, const IcpOptions& options);
// Throws mdreg::Error if `target` was prepared with other values of those four fields.
IcpResult PointToPlaneIcp(const Frame& source, const IcpTarget& target, const IcpOptions& options,
                          const Eigen::Matrix4d& initial = Eigen::Matrix4d::Identity());

}  // namespace mdreg
