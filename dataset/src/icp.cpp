// Dense point-to-plane ICP between organized frames.
//
// Sampling, normals and association use the organized structure and PCL (kd-tree, eigen solver);
// the 6x6 linearised point-to-plane system is solved here so that every iteration is one pass
// over the correspondences with no intermediate clouds. Two stages: a coarse one on every 4th
// sampled point with kd-tree association and the wide radius, then the fine one on all sampled
// points with projective association (the target is organized), no partners on the target's
// boundary, and a robust gate on the point-to-plane residual. Measured on milk and grabber-1
// with synthesised B, rotations 0..60 by 10: mean/max error 0.002-0.004/0.014 deg at pixel_step 2,
// 0.006/0.013 at 4; without the boundary rule and the gate 0.05 deg at 30 deg (pixel_step 4).
#include "mdreg/icp.hpp"

#include <pcl/common/centroid.h>
#include <pcl/common/eigen.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <tbb/parallel_for.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>

#include "mdreg/error.hpp"
#include "mdreg/noise.hpp"

namespace mdreg {

void IcpOptions::Check() const {
  auto fail = [](const std::string& field, double value, const std::string& why) {
    std::ostringstream s;
    s << "IcpOptions." << field << " = " << value << ": " << why;
    throw Error(s.str());
  };
  if (pixel_step < 1) fail("pixel_step", pixel_step, "must be >= 1");
  if (!(voxel_m >= 0) || !std::isfinite(voxel_m)) fail("voxel_m", voxel_m, "must be >= 0");
  if (!(max_correspondence_m > 0) || !std::isfinite(max_correspondence_m))
    fail("max_correspondence_m", max_correspondence_m, "must be > 0");
  if (!(coarse_correspondence_m >= 0) || !std::isfinite(coarse_correspondence_m))
    fail("coarse_correspondence_m", coarse_correspondence_m, "must be >= 0 (0: one stage)");
  if (coarse_correspondence_m > 0 && coarse_correspondence_m < max_correspondence_m)
    fail("coarse_correspondence_m", coarse_correspondence_m, "must be 0 or >= max_correspondence_m");
  if (max_iterations < 1) fail("max_iterations", max_iterations, "must be >= 1");
  if (!(max_depth_m > 0)) fail("max_depth_m", max_depth_m, "must be > 0");
  if (!(normal_radius_m >= 0) || !std::isfinite(normal_radius_m))
    fail("normal_radius_m", normal_radius_m, "must be >= 0 (0: derived from depth)");
}

namespace {

constexpr std::size_t kMinPoints = 50;           // below this nothing is measurable
constexpr std::size_t kMinCorrespondences = 20;  // six unknowns, well over-determined
constexpr int kNormalMinNeighbours = 5;
constexpr int kNormalMaxHalfWindow = 6;         // cells of the sampled grid
constexpr double kDerivedRadiusSpacings = 3.0;  // derived normal radius, in point spacings
constexpr double kCoarseTolRad = 1e-4, kCoarseTolM = 1e-4;
// 2e-5 rad is 0.001 deg: below any accuracy we report, above the jitter of re-association.
constexpr double kFineTolRad = 2e-5, kFineTolM = 1e-5;
constexpr std::size_t kCoarseStride = 4;                          // coarse stage uses every 4th source point
constexpr int kProjectiveHalfWindowPx = 8;                        // fine-stage association window, image pixels
constexpr int kMaxWindowCells = 2 * kProjectiveHalfWindowPx + 1;  // a window row at pixel_step 1
constexpr double kResidualGate = 3.0;                             // robust sigmas
constexpr double kMinGateM = 0.0005;
constexpr double kMinConditioning = 1e-9;  // smallest / largest eigenvalue of the 6x6 system

bool Usable(const float* p, double max_depth_m) {
  return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]) && p[2] > 0 && p[2] <= max_depth_m;
}

struct Sampled {
  int grid_w = 0, grid_h = 0;
  std::vector<int> grid;  // grid_h x grid_w -> index into points, or -1
  std::vector<Eigen::Vector3f> points;
};

Sampled SampleOrganized(const Frame& f, int step, double max_depth_m) {
  Sampled s;
  s.grid_w = (f.width + step - 1) / step;
  s.grid_h = (f.height + step - 1) / step;
  s.grid.assign(static_cast<std::size_t>(s.grid_w) * s.grid_h, -1);
  for (int gv = 0; gv < s.grid_h; ++gv) {
    for (int gu = 0; gu < s.grid_w; ++gu) {
      const float* p = f.Point(gu * step, gv * step);
      if (!Usable(p, max_depth_m)) continue;
      s.grid[static_cast<std::size_t>(gv) * s.grid_w + gu] = static_cast<int>(s.points.size());
      s.points.emplace_back(p[0], p[1], p[2]);
    }
  }
  return s;
}

// Normals from the organized neighbourhood: the points of a window of the sampled grid that lie
// within the radius of the centre. Points without a stable normal get NaN.
std::vector<Eigen::Vector3f> OrganizedNormals(const Sampled& s, double fx, int step, double radius_m) {
  std::vector<Eigen::Vector3f> normals(s.points.size(), Eigen::Vector3f::Constant(std::nanf("")));
  // Rows in parallel: each point's normal depends on its neighbourhood only.
  tbb::parallel_for(0, s.grid_h, [&](int gv) {
    for (int gu = 0; gu < s.grid_w; ++gu) {
      const int i = s.grid[static_cast<std::size_t>(gv) * s.grid_w + gu];
      if (i < 0) continue;
      const Eigen::Vector3f& p = s.points[i];
      const double spacing = p.z() * step / fx;
      const double radius = radius_m > 0 ? radius_m : kDerivedRadiusSpacings * spacing;
      const int half = std::clamp(static_cast<int>(std::ceil(radius / spacing)), 1, kNormalMaxHalfWindow);
      const float r2 = static_cast<float>(radius * radius);
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      Eigen::Matrix3d sum2 = Eigen::Matrix3d::Zero();
      int n = 0;
      for (int dv = -half; dv <= half; ++dv) {
        const int v = gv + dv;
        if (v < 0 || v >= s.grid_h) continue;
        for (int du = -half; du <= half; ++du) {
          const int u = gu + du;
          if (u < 0 || u >= s.grid_w) continue;
          const int j = s.grid[static_cast<std::size_t>(v) * s.grid_w + u];
          if (j < 0) continue;
          const Eigen::Vector3f d = s.points[j] - p;
          if (d.squaredNorm() > r2) continue;
          // Centred on p for numerical stability.
          const Eigen::Vector3d dd = d.cast<double>();
          sum += dd;
          sum2 += dd * dd.transpose();
          ++n;
        }
      }
      if (n < kNormalMinNeighbours) continue;
      const Eigen::Vector3d mean = sum / n;
      const Eigen::Matrix3d cov = sum2 / n - mean * mean.transpose();
      double eigen_value = 0;
      Eigen::Vector3d normal;
      pcl::eigen33(cov, eigen_value, normal);
      if (!normal.allFinite()) continue;
      if (normal.dot(p.cast<double>()) > 0) normal = -normal;  // towards the camera
      normals[i] = normal.normalized().cast<float>();
    }
  });
  return normals;
}

// Per sampled point: on the grid border or with at least 3 of its 8 neighbours missing (random
// dropout of single pixels is not an edge).
std::vector<char> BoundaryCells(const Sampled& s) {
  std::vector<char> boundary(s.points.size(), 0);
  for (int gv = 0; gv < s.grid_h; ++gv) {
    for (int gu = 0; gu < s.grid_w; ++gu) {
      const int i = s.grid[static_cast<std::size_t>(gv) * s.grid_w + gu];
      if (i < 0) continue;
      bool edge = gu == 0 || gv == 0 || gu == s.grid_w - 1 || gv == s.grid_h - 1;
      int missing = 0;
      for (int dv = -1; dv <= 1 && !edge; ++dv) {
        for (int du = -1; du <= 1 && !edge; ++du) {
          missing += s.grid[static_cast<std::size_t>(gv + dv) * s.grid_w + gu + du] < 0;
        }
      }
      boundary[i] = edge || missing >= 3;
    }
  }
  return boundary;
}

std::vector<Eigen::Vector3f> VoxelDownsample(const std::vector<Eigen::Vector3f>& points, double voxel_m) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  cloud->reserve(points.size());
  for (const auto& p : points) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(cloud);
  grid.setLeafSize(voxel_m, voxel_m, voxel_m);
  pcl::PointCloud<pcl::PointXYZ> out;
  grid.filter(out);
  std::vector<Eigen::Vector3f> result;
  result.reserve(out.size());
  for (const auto& p : out) result.emplace_back(p.x, p.y, p.z);
  return result;
}

struct Target {
  std::vector<Eigen::Vector3f> points, normals;
  // Points next to missing data (image border, invalid depth, the empty corners of a rotated
  // frame): source points beyond the target's view would pair with them and bias the fit.
  std::vector<char> boundary;
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  // Organized lookup for the fine stage (empty when a voxel grid broke the organization):
  // sampled grid cell -> index into points, or -1.
  std::vector<int> grid;
  // The same cells' coordinates in grid order (x, y, z planes; +inf where grid is -1), so that the
  // projective search reads contiguous rows: an empty cell's distance is +inf and never wins.
  std::vector<float> cell_x, cell_y, cell_z;
  int grid_w = 0, grid_h = 0, step = 1;
  Intrinsics intrinsics;

  void IndexCells() {
    const float inf = std::numeric_limits<float>::infinity();
    cell_x.assign(grid.size(), inf);
    cell_y.assign(grid.size(), inf);
    cell_z.assign(grid.size(), inf);
    for (std::size_t c = 0; c < grid.size(); ++c) {
      if (grid[c] < 0) continue;
      cell_x[c] = points[grid[c]].x();
      cell_y[c] = points[grid[c]].y();
      cell_z[c] = points[grid[c]].z();
    }
  }

  // Nearest target point: exact by kd-tree, or among the cells within +-8 pixels of the
  // projection of p (projective association: the kd-tree's partner for the small residual
  // motions of the fine stage, at a fraction of the cost). Returns -1 if none within
  // sqrt(max_d2).
  // Thread-safe: called concurrently from the stages' parallel passes.
  int Nearest(const Eigen::Vector3d& p, bool projective, float max_d2, float* d2_out) const {
    if (!projective || grid.empty()) {
      thread_local std::vector<int> idx(1);
      thread_local std::vector<float> d2(1);
      idx.assign(1, -1);
      const pcl::PointXYZ query(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
      if (tree.nearestKSearch(query, 1, idx, d2) != 1 || d2[0] > max_d2) return -1;
      *d2_out = d2[0];
      return idx[0];
    }
    if (!(p.z() > 0)) return -1;
    const double u = (intrinsics.fx * p.x() / p.z() + intrinsics.cx) / step;
    const double v = (intrinsics.fy * p.y() / p.z() + intrinsics.cy) / step;
    const int gu = static_cast<int>(std::lround(u)), gv = static_cast<int>(std::lround(v));
    const int half = std::max(2, (kProjectiveHalfWindowPx + step - 1) / step);
    if (gu < -half || gv < -half || gu >= grid_w + half || gv >= grid_h + half) return -1;
    const Eigen::Vector3f pf = p.cast<float>();
    const int x0 = std::max(0, gu - half), x1 = std::min(grid_w - 1, gu + half);
    const int y0 = std::max(0, gv - half), y1 = std::min(grid_h - 1, gv + half);
    if (x0 > x1 || y0 > y1) return -1;
    const int n = x1 - x0 + 1;
    // The window's distances first, row by row in a branch-free loop the compiler vectorises;
    // each is (points[j] - pf).squaredNorm() term for term (Eigen sums x^2 + (y^2 + z^2)): the
    // same bits.
    float d2[kMaxWindowCells * kMaxWindowCells];
    int cells = 0;
    for (int y = y0; y <= y1; ++y, cells += n) {
      const std::ptrdiff_t row = static_cast<std::ptrdiff_t>(y) * grid_w + x0;
      const float *cx = cell_x.data() + row, *cy = cell_y.data() + row, *cz = cell_z.data() + row;
      float* d = d2 + cells;
      for (int i = 0; i < n; ++i) {
        const float dx = cx[i] - pf.x(), dy = cy[i] - pf.y(), dz = cz[i] - pf.z();
        d[i] = dx * dx + (dy * dy + dz * dz);
      }
    }
    // The nearest is the last cell in scan order at the smallest distance, if that is within
    // max_d2 (what a scan keeping every d2 <= the best so far picks). The minimum without
    // branches, over four running minima; NaN and +inf (empty cells) never win.
    float m[4] = {max_d2, max_d2, max_d2, max_d2};
    int k = 0;
    for (; k + 4 <= cells; k += 4)
      for (int l = 0; l < 4; ++l) m[l] = d2[k + l] < m[l] ? d2[k + l] : m[l];
    for (; k < cells; ++k) m[0] = d2[k] < m[0] ? d2[k] : m[0];
    const float best_d2 = std::min(std::min(m[0], m[1]), std::min(m[2], m[3]));
    // The last cell at it: flags in a loop the compiler vectorises, then memrchr.
    unsigned char at_min[kMaxWindowCells * kMaxWindowCells];
    for (int c = 0; c < cells; ++c) at_min[c] = d2[c] == best_d2;
    const void* last = memrchr(at_min, 1, static_cast<std::size_t>(cells));
    if (!last) return -1;  // nothing within max_d2 (max_d2 itself is attained by equality)
    const int best = static_cast<int>(static_cast<const unsigned char*>(last) - at_min);
    // best / n without a division: n <= 17 and best < 17 * 17, where the 16-bit reciprocal's
    // error (< 289 / 65536) stays below 1 / n, so the quotient is exact.
    const int row = (best * ((65536 + n - 1) / n)) >> 16;
    *d2_out = best_d2;
    return grid[static_cast<std::ptrdiff_t>(y0 + row) * grid_w + x0 + (best - row * n)];
  }
};

struct StageResult {
  bool ok = false;
  bool converged = false;
  std::string reason;
  int iterations = 0;
};

// Iterates point-to-plane steps on `source` against `target`, updating T in place.
StageResult RunStage(const std::vector<Eigen::Vector3f>& source, std::size_t stride, bool projective,
                     const Target& target, double max_distance_m, int max_iterations, double tol_rad, double tol_m,
                     Eigen::Matrix4d& T) {
  StageResult r;
  const float max_d2 = static_cast<float>(max_distance_m * max_distance_m);
  // Fine stage: after the first iteration, pairs whose point-to-plane residual exceeds
  // kResidualGate robust sigmas (1.4826 MAD) are dropped: occlusion edges and surfaces seen
  // only from one side would otherwise pull the fit.
  double gate_m = std::numeric_limits<double>::infinity();
  std::vector<double> residuals;
  for (int it = 0; it < max_iterations; ++it) {
    residuals.clear();
    const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
    const Eigen::Vector3d t = T.topRightCorner<3, 1>();
    Eigen::Matrix<double, 6, 6> AtA = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> Atb = Eigen::Matrix<double, 6, 1>::Zero();
    // One pass over the correspondences, split into a fixed number of chunks whose partial sums
    // are added in chunk order: parallel, and the same bits for any thread count.
    constexpr std::size_t kChunks = 16;
    struct Partial {
      Eigen::Matrix<double, 6, 6> AtA = Eigen::Matrix<double, 6, 6>::Zero();
      Eigen::Matrix<double, 6, 1> Atb = Eigen::Matrix<double, 6, 1>::Zero();
      std::size_t used = 0;
      std::vector<double> residuals;
    };
    std::vector<Partial> parts(kChunks);
    const std::size_t samples = (source.size() + stride - 1) / stride;
    tbb::parallel_for(std::size_t(0), kChunks, [&](std::size_t chunk) {
      Partial& part = parts[chunk];
      const std::size_t begin = samples * chunk / kChunks, end = samples * (chunk + 1) / kChunks;
      for (std::size_t s = begin; s < end; ++s) {
        const std::size_t k = s * stride;
        const Eigen::Vector3d p = R * source[k].cast<double>() + t;
        float d2 = 0;
        const int j = target.Nearest(p, projective, max_d2, &d2);
        if (j < 0 || (projective && target.boundary[j])) continue;
        const Eigen::Vector3d n = target.normals[j].cast<double>();
        const Eigen::Vector3d q = target.points[j].cast<double>();
        Eigen::Matrix<double, 6, 1> J;
        J.head<3>() = p.cross(n);
        J.tail<3>() = n;
        const double residual = n.dot(q - p);
        if (projective) part.residuals.push_back(std::abs(residual));
        if (std::abs(residual) > gate_m) continue;
        part.AtA.noalias() += J * J.transpose();
        part.Atb.noalias() += J * residual;
        ++part.used;
      }
    });
    std::size_t used = 0;
    for (const Partial& part : parts) {
      AtA += part.AtA;
      Atb += part.Atb;
      used += part.used;
      residuals.insert(residuals.end(), part.residuals.begin(), part.residuals.end());
    }
    r.iterations = it + 1;
    if (projective && !residuals.empty()) {
      auto mid = residuals.begin() + residuals.size() / 2;
      std::nth_element(residuals.begin(), mid, residuals.end());
      gate_m = std::max(kResidualGate * 1.4826 * *mid, kMinGateM);
    }
    if (used < kMinCorrespondences) {
      r.reason = "only " + std::to_string(used) + " correspondences within " + std::to_string(max_distance_m) + " m";
      return r;
    }
    // A scene that does not fix all six degrees of freedom (one plane, a cylinder) gives a
    // (near) singular system.
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> eig(AtA);
    const double max_ev = eig.eigenvalues()(5), min_ev = eig.eigenvalues()(0);
    Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(AtA);
    const Eigen::Matrix<double, 6, 1> x = ldlt.solve(Atb);
    if (ldlt.info() != Eigen::Success || !x.allFinite() || !(min_ev > kMinConditioning * max_ev)) {
      r.reason = "degenerate geometry: the point-to-plane system is singular";
      return r;
    }
    const double angle = x.head<3>().norm();
    Eigen::Matrix4d step = Eigen::Matrix4d::Identity();
    if (angle > 0) {
      step.topLeftCorner<3, 3>() = Eigen::AngleAxisd(angle, x.head<3>() / angle).toRotationMatrix();
    }
    step.topRightCorner<3, 1>() = x.tail<3>();
    T = step * T;
    if (angle < tol_rad && x.tail<3>().norm() < tol_m) {
      r.converged = true;
      break;
    }
  }
  r.ok = true;
  if (!r.converged) r.reason = "no convergence in " + std::to_string(max_iterations) + " iterations";
  return r;
}

}  // namespace

IcpOptions IcpOptionsForDepth(const Frame& frame, IcpOptions base, double factor) {
  std::vector<float> z;
  z.reserve(frame.Pixels() / 16 + 1);
  for (std::size_t i = 0; i < frame.Pixels(); i += 16)
    if (frame.IsValid(i)) z.push_back(frame.xyz[3 * i + 2]);
  if (z.empty()) return base;
  std::nth_element(z.begin(), z.begin() + z.size() / 2, z.end());
  const double median = z[z.size() / 2];
  const double sigma = KinectSigmaZ(median);
  base.max_correspondence_m = std::max(base.max_correspondence_m, factor * sigma);
  // Beyond ~2.5 m the noise (sigma > 1 cm) dwarfs the pixel spacing: every 4th pixel carries the
  // same information at a sixth of the cost (measured on a 3-5 m synthetic room: 0.2 s against
  // 2.5 s), and the noisy normals need more iterations to settle (62-74 measured).
  if (median > 2.5) {
    base.pixel_step = std::max(base.pixel_step, 4);
    base.max_iterations = std::max(base.max_iterations, 100);
  }
  if (base.coarse_correspondence_m > 0)
    base.coarse_correspondence_m = std::max(base.coarse_correspondence_m, 4 * base.max_correspondence_m);
  return base;
}

// The target side, prepared once: sampled, with normals and boundary, thinned by the optional
// voxel grid, indexed for both stages' searches.
struct IcpTarget {
  IcpOptions options;  // the fields it was prepared with (see SameTargetFields)
  Target tgt;
  double seconds = 0;
};

namespace {

// The options a prepared target depends on.
bool SameTargetFields(const IcpOptions& a, const IcpOptions& b) {
  return a.pixel_step == b.pixel_step && a.voxel_m == b.voxel_m && a.max_depth_m == b.max_depth_m &&
         a.normal_radius_m == b.normal_radius_m;
}

}  // namespace

std::shared_ptr<const IcpTarget> PrepareIcpTarget(const Frame& target, const IcpOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  options.Check();
  target.Check("ICP target");
  auto prepared = std::make_shared<IcpTarget>();
  prepared->options = options;
  Target& tgt = prepared->tgt;
  const Sampled tgt_grid = SampleOrganized(target, options.pixel_step, options.max_depth_m);
  {
    std::vector<Eigen::Vector3f> normals =
        OrganizedNormals(tgt_grid, target.intrinsics.fx, options.pixel_step, options.normal_radius_m);
    const std::vector<char> boundary = BoundaryCells(tgt_grid);
    std::vector<int> renumber(tgt_grid.points.size(), -1);
    for (std::size_t i = 0; i < tgt_grid.points.size(); ++i) {
      if (!std::isfinite(normals[i].x())) continue;
      renumber[i] = static_cast<int>(tgt.points.size());
      tgt.points.push_back(tgt_grid.points[i]);
      tgt.normals.push_back(normals[i]);
      tgt.boundary.push_back(boundary[i]);
    }
    tgt.grid = tgt_grid.grid;
    for (int& cell : tgt.grid) {
      if (cell >= 0) cell = renumber[cell];
    }
    tgt.grid_w = tgt_grid.grid_w;
    tgt.grid_h = tgt_grid.grid_h;
    tgt.step = options.pixel_step;
    tgt.intrinsics = target.intrinsics;
    tgt.IndexCells();
  }
  if (options.voxel_m > 0) {
    // The target keeps its organized normals; a voxel grid on it only thins it.
    std::vector<Eigen::Vector3f> kept = VoxelDownsample(tgt.points, options.voxel_m);
    if (kept.size() < tgt.points.size()) {
      // Keep the nearest original point (with its normal) of each voxel centroid.
      pcl::PointCloud<pcl::PointXYZ>::Ptr all(new pcl::PointCloud<pcl::PointXYZ>);
      for (const auto& p : tgt.points) all->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
      pcl::KdTreeFLANN<pcl::PointXYZ> tree;
      tree.setInputCloud(all);
      std::vector<int> idx(1);
      std::vector<float> d2(1);
      std::vector<char> take(tgt.points.size(), 0);
      for (const auto& c : kept) {
        if (tree.nearestKSearch(pcl::PointXYZ(c.x(), c.y(), c.z()), 1, idx, d2) == 1) take[idx[0]] = 1;
      }
      Target thinned;
      for (std::size_t i = 0; i < take.size(); ++i) {
        if (!take[i]) continue;
        thinned.points.push_back(tgt.points[i]);
        thinned.normals.push_back(tgt.normals[i]);
        thinned.boundary.push_back(tgt.boundary[i]);
      }
      tgt.points = std::move(thinned.points);
      tgt.normals = std::move(thinned.normals);
      tgt.boundary = std::move(thinned.boundary);
      tgt.grid.clear();
    }
  }
  if (tgt.points.size() >= kMinPoints) {
    pcl::PointCloud<pcl::PointXYZ>::Ptr tgt_cloud(new pcl::PointCloud<pcl::PointXYZ>);
    tgt_cloud->reserve(tgt.points.size());
    for (const auto& p : tgt.points) tgt_cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    tgt.tree.setInputCloud(tgt_cloud);
  }
  prepared->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return prepared;
}

IcpResult PointToPlaneIcp(const Frame& source, const Frame& target, const IcpOptions& options,
                          const Eigen::Matrix4d& initial) {
  options.Check();
  source.Check("ICP source");
  return PointToPlaneIcp(source, *PrepareIcpTarget(target, options), options, initial);
}

IcpResult PointToPlaneIcp(const Frame& source, const IcpTarget& target, const IcpOptions& options,
                          const Eigen::Matrix4d& initial) {
  const auto t0 = std::chrono::steady_clock::now();
  options.Check();
  source.Check("ICP source");
  if (!SameTargetFields(options, target.options))
    throw Error(
        "PointToPlaneIcp: the target was prepared with other pixel_step, voxel_m, max_depth_m or "
        "normal_radius_m than the options given");
  IcpResult result;
  result.T_target_from_source = initial;
  auto finish = [&](const std::string& reason) {
    result.reason = reason;
    result.converged = reason.empty();
    result.seconds = target.seconds + std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return result;
  };
  if (!initial.allFinite()) return finish("initial transform is not finite");

  const Sampled src_grid = SampleOrganized(source, options.pixel_step, options.max_depth_m);
  std::vector<Eigen::Vector3f> src = src_grid.points;
  const Target& tgt = target.tgt;
  if (options.voxel_m > 0) src = VoxelDownsample(src, options.voxel_m);
  result.source_points = src.size();
  result.target_points = tgt.points.size();
  if (src.size() < kMinPoints) return finish("source has only " + std::to_string(src.size()) + " usable points");
  if (tgt.points.size() < kMinPoints)
    return finish("target has only " + std::to_string(tgt.points.size()) + " points with a normal");

  Eigen::Matrix4d T = initial;
  if (options.coarse_correspondence_m > 0) {
    const StageResult coarse = RunStage(src, kCoarseStride, /*projective=*/false, tgt, options.coarse_correspondence_m,
                                        options.max_iterations, kCoarseTolRad, kCoarseTolM, T);
    result.iterations += coarse.iterations;
    if (!coarse.ok) return finish("coarse stage: " + coarse.reason);
  }
  const StageResult fine = RunStage(src, 1, /*projective=*/true, tgt, options.max_correspondence_m,
                                    options.max_iterations, kFineTolRad, kFineTolM, T);
  result.iterations += fine.iterations;
  if (!fine.ok) return finish("fine stage: " + fine.reason);
  result.T_target_from_source = T;

  // Fitness and RMSE at the final transform, point to point as is usual for ICP reports.
  {
    const float max_d2 = static_cast<float>(options.max_correspondence_m * options.max_correspondence_m);
    const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
    const Eigen::Vector3d t = T.topRightCorner<3, 1>();
    // The searches in parallel, the sum in source order (the same bits for any thread count).
    std::vector<float> partner_d2(src.size(), -1.0f);  // -1: no partner
    tbb::parallel_for(std::size_t(0), src.size(), [&](std::size_t k) {
      const Eigen::Vector3d p = R * src[k].cast<double>() + t;
      float d2 = 0;
      if (tgt.Nearest(p, /*projective=*/true, max_d2, &d2) >= 0) partner_d2[k] = d2;
    });
    std::size_t partners = 0;
    double sum2 = 0;
    for (const float d2 : partner_d2) {
      if (d2 < 0) continue;
      ++partners;
      sum2 += d2;
    }
    result.fitness = static_cast<double>(partners) / static_cast<double>(src.size());
    result.rmse_m = partners ? std::sqrt(sum2 / partners) : 0.0;
  }
  return finish(fine.converged ? std::string() : fine.reason);
}

}  // namespace mdreg
