// Robust Gauss-Newton on SE(3) over 2D matches (reprojected or lifted) and 3D distances (feature_refine.hpp).
#include "fusion/feature_refine.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <array>
#include <map>
#include <set>

namespace mdreg::eval {

namespace {

constexpr double kDeg = 180.0 / 3.14159265358979323846;
// Median of the norm of an isotropic Gaussian residual, in units of its per-axis sigma: 2D
// (Rayleigh) sqrt(2 ln 2), 3D (Maxwell) 1.5382.
constexpr double kMedianNorm2D = 1.1774100225154747;
constexpr double kMedianNorm3D = 1.5381722544550522;
// Median of |x| for a standard normal x (the axial part of a ray-noise residual).
constexpr double kMedianAbs1D = 0.6744897501960817;
// Scale floors: exact synthetic pairs have residuals near zero, which must not take all weight.
constexpr double kMinScalePx = 0.01;
constexpr double kMinScaleM = 1e-5;
constexpr double kStepTolRad = 1e-12, kStepTolM = 1e-12;
constexpr int kMaxRounds = 4;  // inlier re-selections

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  const std::size_t h = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + h, v.end());
  return v[h];
}

using PointPair = std::pair<Eigen::Vector3d, Eigen::Vector3d>;

// Adds lifted 2D pairs (a in A's frame, b in the sample's) to the normal equations with ray-shaped
// noise (FeatureRefineOptions::ray_noise_2d). A point x seen at depth z is off by
// sigma_lat = s_lat z / f across its ray u and sigma_ax = s_ax z^2 along it, so the residual
// r = R a + t - b has the covariance R C_a R^T + C_b with C_x = sl^2 I + (sa^2 - sl^2) u u^T, and
// enters as r^T C^-1 r with Huber weights on its Mahalanobis norm. s_lat and s_ax are the
// group's robust scales of the residuals' parts across and along b's ray, normalised by depth.
void AddRayGroup(const std::vector<PointPair>& pairs, const std::vector<double>& cell_weight, const Eigen::Matrix3d& R,
                 const Eigen::Vector3d& t, double f, double huber_k, double* s_lat, double* s_ax,
                 Eigen::Matrix<double, 6, 6>* H, Eigen::Matrix<double, 6, 1>* g6) {
  std::vector<double> lat, ax;
  lat.reserve(pairs.size());
  ax.reserve(pairs.size());
  for (const auto& [a, b] : pairs) {
    const Eigen::Vector3d r = R * a + t - b;
    const Eigen::Vector3d u = b.normalized();
    const double za = a.z(), zb = b.z();
    const double along = u.dot(r);
    lat.push_back((r - along * u).norm() * f / std::sqrt(za * za + zb * zb));
    ax.push_back(std::abs(along) / std::sqrt(za * za * za * za + zb * zb * zb * zb));
  }
  *s_lat = std::max(Median(lat) / kMedianNorm2D, kMinScalePx);
  *s_ax = std::max(Median(ax) / kMedianAbs1D, kMinScaleM);
  auto cov = [&](const Eigen::Vector3d& u, double z) {
    const double sl = *s_lat * z / f, sa = *s_ax * z * z;
    return Eigen::Matrix3d(sl * sl * Eigen::Matrix3d::Identity() + (sa * sa - sl * sl) * u * u.transpose());
  };
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const auto& [a, b] = pairs[i];
    const Eigen::Vector3d q = R * a + t;
    const Eigen::Vector3d r = q - b;
    const Eigen::Matrix3d C = cov(R * a.normalized(), a.z()) + cov(b.normalized(), b.z());
    const Eigen::Matrix3d W = C.inverse();
    const double m = std::sqrt(std::max(0.0, r.dot(W * r)));
    const double w = cell_weight[i] * (m <= huber_k ? 1.0 : huber_k / m);
    Eigen::Matrix<double, 3, 6> J;
    J.leftCols<3>() = -Skew(q);
    J.rightCols<3>() = Eigen::Matrix3d::Identity();
    *H += w * J.transpose() * W * J;
    *g6 += w * J.transpose() * W * r;
  }
}

// A pair's two ends as pixels: A's point and the sample's point (u_a, v_a, u_b, v_b).
using Ends = std::array<double, 4>;

Eigen::Vector2d Project(const Intrinsics& k, const Eigen::Vector3d& x) {
  if (!(x.z() > 0)) return Eigen::Vector2d(std::nan(""), std::nan(""));
  return Eigen::Vector2d(k.fx * x.x() / x.z() + k.cx, k.fy * x.y() / x.z() + k.cy);
}

// Near-duplicates across groups (FeatureRefineOptions::dedup_px): divides weight[g][i] by the
// number of groups (its own included) holding a pair within r of pair i of group g at both ends.
// Returns the total weight after, over the number of pairs. A grid of r-sized cells in A keeps it
// linear in the pairs for any spread of them.
double Deduplicate(const std::vector<std::vector<Ends>>& ends, double r,
                   const std::vector<std::vector<double>*>& weight) {
  using Cell = std::pair<long, long>;
  auto cell_of = [r](double u, double v) {
    return Cell(std::lround(std::floor(u / r)), std::lround(std::floor(v / r)));
  };
  std::map<Cell, std::vector<std::pair<std::size_t, std::size_t>>> grid;
  for (std::size_t g = 0; g < ends.size(); ++g)
    for (std::size_t i = 0; i < ends[g].size(); ++i)
      if (std::isfinite(ends[g][i][0]) && std::isfinite(ends[g][i][1]))
        grid[cell_of(ends[g][i][0], ends[g][i][1])].emplace_back(g, i);
  double total = 0;
  std::size_t n = 0;
  for (std::size_t g = 0; g < ends.size(); ++g)
    for (std::size_t i = 0; i < ends[g].size(); ++i) {
      const Ends& e = ends[g][i];
      ++n;
      if (!std::isfinite(e[0]) || !std::isfinite(e[1])) {
        total += (*weight[g])[i];
        continue;
      }
      std::set<std::size_t> finders = {g};
      const Cell c = cell_of(e[0], e[1]);
      for (long du = -1; du <= 1; ++du)
        for (long dv = -1; dv <= 1; ++dv) {
          const auto it = grid.find(Cell(c.first + du, c.second + dv));
          if (it == grid.end()) continue;
          for (const auto& [h, j] : it->second) {
            if (h == g || finders.count(h)) continue;
            const Ends& f = ends[h][j];
            if (std::hypot(e[0] - f[0], e[1] - f[1]) <= r && std::hypot(e[2] - f[2], e[3] - f[3]) <= r)
              finders.insert(h);
          }
        }
      (*weight[g])[i] /= static_cast<double>(finders.size());
      total += (*weight[g])[i];
    }
  return n ? total / static_cast<double>(n) : 1.0;
}

// The depth map's local slope at the pixel nearest x's projection (FeatureRefineOptions::depth_slope):
// the largest depth step to a valid 4-neighbour (m per px); 0 when x does not project into the
// frame or no neighbour is valid.
double DepthSlope(const Frame& f, const Eigen::Vector3d& x) {
  if (!(x.z() > 0)) return 0;
  const Intrinsics& k = f.intrinsics;
  const long u = std::lround(k.fx * x.x() / x.z() + k.cx), v = std::lround(k.fy * x.y() / x.z() + k.cy);
  if (u < 0 || v < 0 || u >= f.width || v >= f.height) return 0;
  const double z0 = f.Point(static_cast<int>(u), static_cast<int>(v))[2];
  if (!(std::isfinite(z0) && z0 > 0)) return 0;
  double slope = 0;
  const long du[4] = {1, -1, 0, 0}, dv[4] = {0, 0, 1, -1};
  for (int i = 0; i < 4; ++i) {
    const long un = u + du[i], vn = v + dv[i];
    if (un < 0 || vn < 0 || un >= f.width || vn >= f.height) continue;
    const double z = f.Point(static_cast<int>(un), static_cast<int>(vn))[2];
    if (std::isfinite(z) && z > 0) slope = std::max(slope, std::abs(z - z0));
  }
  return slope;
}
}  // namespace

Json FeatureRefineResult::ToJson() const {
  Json j = {{"ok", ok},
            {"given_2d", given_2d},
            {"given_3d", given_3d},
            {"kept_2d", kept_2d},
            {"kept_3d", kept_3d},
            {"scale_px", scale_px},
            {"scale_m", scale_m},
            {"scale_ray_px", scale_ray_px},
            {"scale_ray_z", scale_ray_z},
            {"dedup_ratio", dedup_ratio},
            {"slope_delta_px", slope_delta_px},
            {"slope_median_m", slope_median_m},
            {"sigma_deg", sigma_deg},
            {"sigma_m", sigma_m},
            {"iterations", iterations},
            {"seconds", seconds}};
  if (!ok) j["reason"] = reason;
  return j;
}

FeatureRefineResult RefineOnFeatures(const std::vector<const FeatureEvidence*>& evidence, const Intrinsics& k,
                                     const Eigen::Matrix4d& initial, const FeatureRefineOptions& o,
                                     const Frame* frame_a, const Frame* frame_b) {
  const auto t0 = std::chrono::steady_clock::now();
  FeatureRefineResult out;
  out.T_sample_from_a = initial;
  auto finish = [&](const std::string& why) {
    out.ok = why.empty();
    out.reason = why;
    out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return out;
  };
  // Residual groups, each at its own robust scale: per modality (2D reprojections or lifted 2D
  // pairs, 3D pairs), or per measure (scale_per_measure). A pair already in an earlier group is one
  // observation (the combinations repeat their inputs' matches exactly), so it is left out.
  struct Group {
    bool pixels = false;  // b is a pixel (u, v, 0): reprojection residuals; else point distances
    bool is3d = false;    // a 3D measure's keypoint pairs
    bool ray = false;     // lifted 2D pairs with ray-shaped noise (ray_noise_2d)
    std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> all, in;
    std::vector<double> cell_weight;           // per pair of `in`: 1 / its cell's count (bucket_px), else 1
    std::vector<std::array<double, 2>> slope;  // per pair of `in`: A's and the sample's depth slope (m/px)
    bool slopes = false;                       // depth_slope applies: lifted 2D pairs, both frames given
    double scale = 0;
    double scale_lat_px = 0, scale_ax = 0;  // ray: across the ray (px), along it (m at 1 m depth)
  };
  std::vector<Group> groups(o.scale_per_measure ? 0 : 3);
  if (!o.scale_per_measure) {  // 0: 2D pixels, 1: lifted 2D, 2: 3D
    groups[0].pixels = true;
    groups[2].is3d = true;
    groups[1].ray = o.lift_2d && o.ray_noise_2d;
  }
  std::set<std::array<double, 6>> seen;
  for (const FeatureEvidence* e : evidence) {
    if (!e) continue;
    const bool is2d = !e->b_px.empty();
    const bool pixels = is2d && !o.lift_2d;
    if (o.scale_per_measure) {
      groups.emplace_back();
      groups.back().pixels = pixels;
      groups.back().is3d = !is2d;
      groups.back().ray = is2d && !pixels && o.ray_noise_2d;
    }
    Group& g = o.scale_per_measure ? groups.back() : groups[pixels ? 0 : is2d ? 1 : 2];
    for (std::size_t i = 0; i < e->a_m.size(); ++i) {
      Eigen::Vector3d b(std::nan(""), 0, 0);
      if (pixels && i < e->b_px.size()) b << e->b_px[i], 0;
      if (!pixels && i < e->b_m.size()) b = e->b_m[i];
      if (!e->a_m[i].allFinite() || !b.allFinite()) continue;
      const std::array<double, 6> key = {e->a_m[i].x(), e->a_m[i].y(), e->a_m[i].z(), b.x(), b.y(), b.z()};
      if (!seen.insert(key).second) continue;
      g.all.emplace_back(e->a_m[i], b);
    }
  }
  for (Group& g : groups) {
    (g.is3d ? out.given_3d : out.given_2d) += g.all.size();
    g.slopes = o.depth_slope && frame_a && frame_b && !g.pixels && !g.is3d && !g.ray;
  }
  if (!initial.allFinite()) return finish("the initial pose is not finite");

  Eigen::Matrix3d R = initial.topLeftCorner<3, 3>();
  Eigen::Vector3d t = initial.topRightCorner<3, 1>();
  auto residual = [&](const Group& g, const std::pair<Eigen::Vector3d, Eigen::Vector3d>& p, Eigen::Vector3d* q) {
    *q = R * p.first + t;
    if (!g.pixels) return Eigen::Vector3d(*q - p.second);
    if (!(q->z() > 0)) return Eigen::Vector3d(o.inlier_px, 0, 0);
    return Eigen::Vector3d(k.fx * q->x() / q->z() + k.cx - p.second.x(), k.fy * q->y() / q->z() + k.cy - p.second.y(),
                           0);
  };
  // The pairs that agree with the pose (fixed while the pose moves within a round); the rounds
  // re-select them at the refined pose until the sets no longer change.
  auto select = [&]() {
    bool changed = false;
    for (Group& g : groups) {
      decltype(g.in) in;
      Eigen::Vector3d q;
      for (const auto& p : g.all)
        if (residual(g, p, &q).norm() <= (g.pixels ? o.inlier_px : o.inlier_m)) in.push_back(p);
      changed = changed || in != g.in;
      g.in.swap(in);
    }
    // Each pair's cell in A's image, counted over every group's pairs.
    std::map<std::pair<long, long>, int> count;
    auto cell = [&](const Eigen::Vector3d& a) {
      if (!(a.z() > 0)) return std::pair<long, long>(-1, -1);
      return std::pair<long, long>(std::lround(std::floor((k.fx * a.x() / a.z() + k.cx) / o.bucket_px)),
                                   std::lround(std::floor((k.fy * a.y() / a.z() + k.cy) / o.bucket_px)));
    };
    if (o.bucket_px > 0)
      for (const Group& g : groups)
        for (const auto& p : g.in) ++count[cell(p.first)];
    for (Group& g : groups) {
      g.cell_weight.assign(g.in.size(), 1.0);
      if (o.bucket_px > 0)
        for (std::size_t i = 0; i < g.in.size(); ++i) g.cell_weight[i] = 1.0 / count[cell(g.in[i].first)];
    }
    for (Group& g : groups) {
      g.slope.clear();
      if (g.slopes)
        for (const auto& [a, b] : g.in) g.slope.push_back({DepthSlope(*frame_a, a), DepthSlope(*frame_b, b)});
    }
    if (o.dedup_px > 0) {
      std::vector<std::vector<Ends>> ends(groups.size());
      std::vector<std::vector<double>*> weights;
      for (std::size_t gi = 0; gi < groups.size(); ++gi) {
        const Group& g = groups[gi];
        for (const auto& [a, b] : g.in) {
          const Eigen::Vector2d pa = Project(k, a);
          ends[gi].push_back(
              {pa.x(), pa.y(), g.pixels ? b.x() : Project(k, b).x(), g.pixels ? b.y() : Project(k, b).y()});
        }
        weights.push_back(&groups[gi].cell_weight);
      }
      out.dedup_ratio = Deduplicate(ends, o.dedup_px, weights);
    }
    return changed;
  };
  const double f = 0.5 * (k.fx + k.fy);
  Eigen::Matrix<double, 6, 6> H;
  select();
  for (int round = 0;; ++round) {
    std::size_t kept = 0;
    out.kept_2d = out.kept_3d = 0;
    for (const Group& g : groups) {
      kept += g.in.size();
      (g.is3d ? out.kept_3d : out.kept_2d) += g.in.size();
    }
    if (kept < o.min_pairs)
      return finish(std::to_string(kept) + " pairs agree with the " + (round ? "refined" : "fused") + " pose (" +
                    std::to_string(o.min_pairs) + " needed)");
    for (int it = 0; it < o.max_iterations; ++it) {
      H.setZero();
      Eigen::Matrix<double, 6, 1> g6 = Eigen::Matrix<double, 6, 1>::Zero();
      auto huber = [&](double u) { return u <= o.huber_k ? 1.0 : o.huber_k / u; };
      for (Group& g : groups) {
        if (g.in.empty()) continue;
        Eigen::Vector3d q;
        if (g.ray) {
          AddRayGroup(g.in, g.cell_weight, R, t, f, o.huber_k, &g.scale_lat_px, &g.scale_ax, &H, &g6);
          continue;
        }
        // Each group's robust per-axis scale at the current pose, from the median residual norm.
        std::vector<double> norms;
        for (const auto& p : g.in) norms.push_back(residual(g, p, &q).norm());
        g.scale = g.pixels ? std::max(Median(norms) / kMedianNorm2D, kMinScalePx)
                           : std::max(Median(norms) / kMedianNorm3D, kMinScaleM);
        // depth_slope: the group's keypoint error (px, per axis), from its reprojections.
        double delta = 0;
        if (g.slopes) {
          std::vector<double> px;
          for (const auto& [a, b] : g.in) {
            const Eigen::Vector2d pa = Project(k, R * a + t), pb = Project(k, b);
            if (pa.allFinite() && pb.allFinite()) px.push_back((pa - pb).norm());
          }
          delta = Median(px) / kMedianNorm2D;
          out.slope_delta_px = std::max(out.slope_delta_px, delta);
        }
        for (std::size_t i = 0; i < g.in.size(); ++i) {
          const Eigen::Vector3d r = residual(g, g.in[i], &q);
          if (g.slopes) {
            // Covariance of r: the group's isotropic scale plus each end's slope term along its ray.
            const Eigen::Vector3d ua = R * g.in[i].first.normalized(), ub = g.in[i].second.normalized();
            const double va = std::pow(delta * g.slope[i][0], 2), vb = std::pow(delta * g.slope[i][1], 2);
            const Eigen::Matrix3d C =
                g.scale * g.scale * Eigen::Matrix3d::Identity() + va * ua * ua.transpose() + vb * ub * ub.transpose();
            const Eigen::Matrix3d W = C.inverse();
            const double m = std::sqrt(std::max(0.0, r.dot(W * r)));
            const double w = g.cell_weight[i] * huber(m);
            Eigen::Matrix<double, 3, 6> J;
            J.leftCols<3>() = -Skew(q);
            J.rightCols<3>() = Eigen::Matrix3d::Identity();
            H += w * J.transpose() * W * J;
            g6 += w * J.transpose() * W * r;
            continue;
          }
          const double w = g.cell_weight[i] * huber(norms[i] / g.scale) / (g.scale * g.scale);
          if (g.pixels) {
            if (!(q.z() > 0)) continue;
            Eigen::Matrix<double, 2, 3> Jp;
            Jp << k.fx / q.z(), 0, -k.fx * q.x() / (q.z() * q.z()), 0, k.fy / q.z(), -k.fy * q.y() / (q.z() * q.z());
            Eigen::Matrix<double, 2, 6> J;
            J.leftCols<3>() = -Jp * Skew(q);  // d q / d omega = -[q]x (left perturbation)
            J.rightCols<3>() = Jp;
            H += w * J.transpose() * J;
            g6 += w * J.transpose() * r.head<2>();
          } else {
            Eigen::Matrix<double, 3, 6> J;
            J.leftCols<3>() = -Skew(q);
            J.rightCols<3>() = Eigen::Matrix3d::Identity();
            H += w * J.transpose() * J;
            g6 += w * J.transpose() * r;
          }
        }
      }
      Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(H);
      if (ldlt.info() != Eigen::Success || !(ldlt.rcond() > 1e-14))
        return finish("the pairs do not determine all six degrees of freedom (degenerate geometry)");
      const Eigen::Matrix<double, 6, 1> d = -ldlt.solve(g6);
      if (!d.allFinite()) return finish("the Gauss-Newton step is not finite");
      const Eigen::Vector3d w = d.head<3>();
      const Eigen::Matrix3d dR =
          w.norm() > 0 ? Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix() : Eigen::Matrix3d::Identity();
      R = dR * R;
      t = dR * t + d.tail<3>();
      ++out.iterations;
      if (w.norm() < kStepTolRad && d.tail<3>().norm() < kStepTolM) break;
    }
    if (round + 1 == kMaxRounds || !select()) break;
  }
  for (const Group& g : groups) {
    if (g.in.empty()) continue;
    if (g.ray) {
      out.scale_ray_px = std::max(out.scale_ray_px, g.scale_lat_px);
      out.scale_ray_z = std::max(out.scale_ray_z, g.scale_ax);
    } else if (g.pixels)
      out.scale_px = std::max(out.scale_px, g.scale);
    else
      out.scale_m = std::max(out.scale_m, g.scale);
  }
  if (o.depth_slope) {
    std::vector<double> terms;
    for (const Group& g : groups)
      for (const auto& sl : g.slope) terms.push_back(out.slope_delta_px * std::hypot(sl[0], sl[1]));
    out.slope_median_m = Median(terms);
  }
  // Re-orthonormalise against rounding over the steps.
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  R = svd.matrixU() * svd.matrixV().transpose();
  const Eigen::Matrix<double, 6, 6> cov = H.inverse();
  out.sigma_deg = std::sqrt(cov.topLeftCorner<3, 3>().trace()) * kDeg;
  out.sigma_m = std::sqrt(cov.bottomRightCorner<3, 3>().trace());
  out.T_sample_from_a.topLeftCorner<3, 3>() = R;
  out.T_sample_from_a.topRightCorner<3, 1>() = t;
  if (!out.T_sample_from_a.allFinite()) return finish("the refined pose is not finite");
  return finish("");
}

}  // namespace mdreg::eval
