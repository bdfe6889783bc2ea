// Seeded RANSAC rigid fit (own sampler; PCL's SVD estimation for every model), least-squares
// refit on the inliers, optional point-to-plane ICP on the organized frames.
#include <pcl/registration/transformation_estimation_svd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <random>

#include "features3d/features3d_internal.hpp"
#include "mdreg/error.hpp"

namespace mdreg::eval {
namespace {

using Clock = std::chrono::steady_clock;
using Svd = pcl::registration::TransformationEstimationSVD<pcl::PointXYZ, pcl::PointXYZ, double>;

constexpr double kRadToDeg = 180.0 / M_PI;

pcl::PointCloud<pcl::PointXYZ> ToCloud(const std::vector<Eigen::Vector3f>& v) {
  pcl::PointCloud<pcl::PointXYZ> c;
  c.reserve(v.size());
  for (const auto& p : v) c.push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  return c;
}

struct Scored {
  std::size_t inliers = 0;
  double cost = 0;  // sum of squared residuals truncated at the threshold (tie-break)
};

Scored Score(const Eigen::Matrix4d& T, const std::vector<Eigen::Vector3f>& a, const std::vector<Eigen::Vector3f>& b,
             double thr2, std::vector<int>* inliers) {
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = T.topRightCorner<3, 1>();
  Scored s;
  if (inliers) inliers->clear();
  for (std::size_t i = 0; i < a.size(); ++i) {
    const double r2 = (R * a[i].cast<double>() + t - b[i].cast<double>()).squaredNorm();
    if (r2 < thr2) {
      ++s.inliers;
      s.cost += r2;
      if (inliers) inliers->push_back(static_cast<int>(i));
    } else {
      s.cost += thr2;
    }
  }
  return s;
}

bool Better(const Scored& x, const Scored& y) {
  return x.inliers > y.inliers || (x.inliers == y.inliers && x.cost < y.cost);
}

// Samples needed to draw one all-inlier triple with the given confidence.
double RequiredSamples(double inlier_fraction, double confidence) {
  const double w3 = inlier_fraction * inlier_fraction * inlier_fraction;
  if (w3 >= 1.0) return 1.0;
  if (w3 <= 0.0) return std::numeric_limits<double>::infinity();
  return std::log(1.0 - confidence) / std::log(1.0 - w3);
}

}  // namespace

Estimate EstimateRigidFromPairs(const std::vector<Eigen::Vector3f>& a, const std::vector<Eigen::Vector3f>& b,
                                double threshold_m, const Ransac3DOptions& options) {
  const auto t0 = Clock::now();
  options.Check();
  if (!(threshold_m > 0)) throw Error("EstimateRigidFromPairs: threshold_m must be > 0");
  if (a.size() != b.size()) throw Error("EstimateRigidFromPairs: a and b differ in size");
  Estimate e;
  e.correspondences = a.size();
  auto finish = [&](const std::string& reason) {
    e.reason = reason;
    e.ok = reason.empty();
    e.has_pose = e.ok;  // a rigid fit is a 6-DoF pose
    if (!e.ok) e.T_sample_from_a.setConstant(std::numeric_limits<double>::quiet_NaN());
    e.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    return e;
  };
  const std::size_t n = a.size();
  if (n < 3) return finish("only " + std::to_string(n) + " correspondences (3 needed)");
  const double thr2 = threshold_m * threshold_m;
  const pcl::PointCloud<pcl::PointXYZ> ca = ToCloud(a), cb = ToCloud(b);
  const Svd svd;

  std::mt19937_64 rng(options.random_seed);
  std::uniform_int_distribution<std::size_t> pick(0, n - 1);
  Eigen::Matrix4d best_T = Eigen::Matrix4d::Identity();
  Scored best;
  bool have = false;
  double needed = std::numeric_limits<double>::infinity();
  int it = 0;
  pcl::Indices s(3);
  for (; it < options.max_iterations && it < needed; ++it) {
    s[0] = static_cast<int>(pick(rng));
    do s[1] = static_cast<int>(pick(rng));
    while (s[1] == s[0]);
    do s[2] = static_cast<int>(pick(rng));
    while (s[2] == s[0] || s[2] == s[1]);
    // A rigid motion keeps distances: reject inconsistent triples before fitting them, and
    // degenerate (nearly collinear) ones that fix no rotation.
    bool consistent = true;
    for (int k = 0; k < 3 && consistent; ++k) {
      const int i = s[k], j = s[(k + 1) % 3];
      const double la = (a[i] - a[j]).norm(), lb = (b[i] - b[j]).norm();
      consistent = std::abs(la - lb) < 2 * threshold_m && la > 2 * threshold_m;
    }
    if (!consistent) continue;
    const Eigen::Vector3f e1 = a[s[1]] - a[s[0]], e2 = a[s[2]] - a[s[0]];
    if (e1.cross(e2).norm() < 2 * threshold_m * std::max(e1.norm(), e2.norm())) continue;
    Eigen::Matrix4d T;
    svd.estimateRigidTransformation(ca, s, cb, s, T);
    if (!T.allFinite()) continue;
    const Scored sc = Score(T, a, b, thr2, nullptr);
    if (sc.inliers >= 3 && (!have || Better(sc, best))) {
      have = true;
      best = sc;
      best_T = T;
      needed = RequiredSamples(static_cast<double>(sc.inliers) / n, options.confidence);
    }
  }
  e.iterations = it;
  if (!have) return finish("no rigid model with 3 inliers in " + std::to_string(it) + " samples");

  // Least-squares refit on the inliers until the set is stable.
  std::vector<int> inliers;
  Score(best_T, a, b, thr2, &inliers);
  for (int round = 0; round < options.refit_rounds; ++round) {
    Eigen::Matrix4d T;
    const pcl::Indices idx(inliers.begin(), inliers.end());
    svd.estimateRigidTransformation(ca, idx, cb, idx, T);
    if (!T.allFinite()) break;
    std::vector<int> next;
    const Scored sc = Score(T, a, b, thr2, &next);
    if (sc.inliers < 3) break;
    best_T = T;
    const bool stable = next == inliers;
    inliers = std::move(next);
    if (stable) break;
  }

  e.T_sample_from_a = best_T;
  e.rotation_deg = std::atan2(best_T(1, 0), best_T(0, 0)) * kRadToDeg;
  e.inliers = inliers.size();
  e.inlier_rate = static_cast<double>(inliers.size()) / n;
  {
    const Eigen::Matrix3d R = best_T.topLeftCorner<3, 3>();
    const Eigen::Vector3d t = best_T.topRightCorner<3, 1>();
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    double r2 = 0;
    for (int i : inliers) {
      centroid += a[i].cast<double>();
      r2 += (R * a[i].cast<double>() + t - b[i].cast<double>()).squaredNorm();
    }
    centroid /= static_cast<double>(inliers.size());
    double s2 = 0;
    for (int i : inliers) s2 += (a[i].cast<double>() - centroid).squaredNorm();
    e.residual_rms = std::sqrt(r2 / inliers.size());
    e.inlier_spread = std::sqrt(s2 / inliers.size());
    e.translation_sigma_m = e.residual_rms / std::sqrt(static_cast<double>(inliers.size()));
  }
  e.details["threshold_m"] = threshold_m;
  e.details["inlier_indices"] = inliers;
  e.details["random_seed"] = options.random_seed;
  return finish("");
}

Estimate EstimateRigid3D(const Prepared3D& a, const Prepared3D& b, const std::vector<Correspondence>& correspondences,
                         const Ransac3DOptions& options, const Derived3D& derived) {
  const auto t0 = Clock::now();
  std::vector<Eigen::Vector3f> pa, pb;
  pa.reserve(correspondences.size());
  pb.reserve(correspondences.size());
  const int na = static_cast<int>(a.keypoint_indices.size());
  const int nb = static_cast<int>(b.keypoint_indices.size());
  for (const auto& c : correspondences) {
    if (c.a < 0 || c.a >= na || c.b < 0 || c.b >= nb)
      throw Error("EstimateRigid3D: correspondence (" + std::to_string(c.a) + ", " + std::to_string(c.b) +
                  ") outside the keypoints (" + std::to_string(na) + ", " + std::to_string(nb) + ")");
    pa.push_back(a.Keypoint(c.a));
    pb.push_back(b.Keypoint(c.b));
  }
  const double threshold = derived.ransac_threshold_m > 0 ? derived.ransac_threshold_m : options.threshold_m;
  Estimate e = EstimateRigidFromPairs(pa, pb, threshold, options);
  e.keypoints_a = a.keypoint_indices.size();
  e.keypoints_b = b.keypoint_indices.size();
  if (correspondences.size() < 3) {
    const std::string why = !a.info.reason.empty()   ? "model side: " + a.info.reason
                            : !b.info.reason.empty() ? "sample side: " + b.info.reason
                                                     : std::string();
    if (!why.empty()) e.reason = why + "; " + e.reason;
  }
  e.details["derived"] = derived.ToJson();
  if (e.ok && options.refine_icp) {
    // Association radii no narrower than the scene's noise allows (far scenes: sigma_z of
    // several cm); near scenes keep the options' values.
    IcpOptions icp_options = options.icp;
    icp_options.max_correspondence_m = std::max(icp_options.max_correspondence_m, 2 * derived.leaf_size_m);
    if (icp_options.coarse_correspondence_m > 0)
      icp_options.coarse_correspondence_m =
          std::max(icp_options.coarse_correspondence_m, 2 * icp_options.max_correspondence_m);
    const IcpResult icp = PointToPlaneIcp(a.frame, b.frame, icp_options, e.T_sample_from_a);
    Json j{{"converged", icp.converged}, {"reason", icp.reason},
           {"fitness", icp.fitness},     {"max_correspondence_m", icp_options.max_correspondence_m},
           {"rmse_m", icp.rmse_m},       {"iterations", icp.iterations},
           {"seconds", icp.seconds},     {"ransac_rotation_deg", e.rotation_deg}};
    // Accept a refinement that found partners for most model points; keep RANSAC's otherwise.
    const bool accept = icp.converged && icp.fitness >= 0.3;
    j["accepted"] = accept;
    if (accept) {
      e.T_sample_from_a = icp.T_target_from_source;
      e.rotation_deg = std::atan2(e.T_sample_from_a(1, 0), e.T_sample_from_a(0, 0)) * kRadToDeg;
    }
    e.details["icp"] = j;
  }
  e.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return e;
}

}  // namespace mdreg::eval
