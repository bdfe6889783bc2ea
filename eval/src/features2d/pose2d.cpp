// 6-DoF pose from 2D matches: PnP (OpenCV USAC MAGSAC++, seeded) or rigid RANSAC on lifted points.
#include "features2d/pose2d.hpp"

#include <opencv2/calib3d.hpp>

#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>

#include "features3d/features3d.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"

namespace mdreg::eval {
namespace {

using Clock = std::chrono::steady_clock;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// PnP's minimal sample is 3 points plus one to choose among P3P's solutions.
constexpr std::size_t kMinPnp = 4;
constexpr std::size_t kMinRigid = 3;

Eigen::Matrix4d PoseFromRvecTvec(const cv::Mat& rvec, const cv::Mat& tvec) {
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T(r, c) = R.at<double>(r, c);
    T(r, 3) = tvec.at<double>(r);
  }
  return T;
}

double Reprojection(const Eigen::Matrix4d& T, const Intrinsics& k, const Eigen::Vector3d& X, const cv::Point2f& p) {
  const Eigen::Vector3d q = T.topLeftCorner<3, 3>() * X + T.topRightCorner<3, 1>();
  if (!(q.z() > 0)) return std::numeric_limits<double>::infinity();
  return std::hypot(k.fx * q.x() / q.z() + k.cx - p.x, k.fy * q.y() / q.z() + k.cy - p.y);
}

}  // namespace

void Pose2DOptions::Check() const {
  std::ostringstream msg;
  if (!(threshold_px > 0 && std::isfinite(threshold_px))) {
    msg << "pose2d.threshold_px = " << threshold_px << ": must be > 0";
  } else if (!(rigid_threshold_m >= 0 && std::isfinite(rigid_threshold_m))) {
    msg << "pose2d.rigid_threshold_m = " << rigid_threshold_m << ": must be >= 0 (0: the scene's 3D threshold)";
  } else if (max_iterations < 1) {
    msg << "pose2d.max_iterations = " << max_iterations << ": must be >= 1";
  } else if (!(confidence > 0 && confidence < 1)) {
    msg << "pose2d.confidence = " << confidence << ": must be in (0, 1)";
  } else {
    return;
  }
  throw Error(msg.str());
}

Eigen::Vector3d LiftPixel(const Frame& frame, const cv::Point2f& p) {
  const Eigen::Vector3d none(kNaN, kNaN, kNaN);
  if (!std::isfinite(p.x) || !std::isfinite(p.y)) return none;
  const int u = static_cast<int>(std::lround(p.x)), v = static_cast<int>(std::lround(p.y));
  if (u < 0 || v < 0 || u >= frame.width || v >= frame.height) return none;
  const float z = frame.Point(u, v)[2];
  if (!(std::isfinite(z) && z > 0)) return none;
  const Intrinsics& k = frame.intrinsics;
  return {(p.x - k.cx) * z / k.fx, (p.y - k.cy) * z / k.fy, static_cast<double>(z)};
}

Estimate EstimatePose2D(const std::vector<cv::Point2f>& pts_a, const std::vector<cv::Point2f>& pts_b, const Frame& a,
                        const Frame& b, const Pose2DOptions& options, double rigid_threshold_m) {
  options.Check();
  if (pts_a.size() != pts_b.size())
    throw Error("EstimatePose2D: " + std::to_string(pts_a.size()) + " a-points but " + std::to_string(pts_b.size()) +
                " b-points");
  const auto t0 = Clock::now();
  Estimate e;
  e.details = Json{{"method", ToString(options.method)}};
  auto fail = [&](const std::string& why) {
    e.ok = false;
    e.has_pose = false;
    e.reason = why;
    e.T_sample_from_a.setConstant(kNaN);
    e.rotation_deg = kNaN;
    e.seconds = Since(t0);
    return e;
  };
  // Lift A's side (both sides for rigid); a pair whose point has no depth is left out.
  std::vector<Eigen::Vector3d> xa, xb;
  std::vector<cv::Point2f> pa, pb;
  std::size_t without_depth = 0;
  for (std::size_t i = 0; i < pts_a.size(); ++i) {
    const Eigen::Vector3d la = LiftPixel(a, pts_a[i]);
    const Eigen::Vector3d lb = options.method == Pose2D::kRigid ? LiftPixel(b, pts_b[i]) : Eigen::Vector3d::Zero();
    if (!la.allFinite() || !lb.allFinite() || !std::isfinite(pts_b[i].x) || !std::isfinite(pts_b[i].y)) {
      ++without_depth;
      continue;
    }
    xa.push_back(la);
    xb.push_back(lb);
    pa.push_back(pts_a[i]);
    pb.push_back(pts_b[i]);
  }
  e.details["pairs_without_depth"] = without_depth;
  e.correspondences = xa.size();

  if (options.method == Pose2D::kRigid) {
    const double thr = options.rigid_threshold_m > 0 ? options.rigid_threshold_m : rigid_threshold_m;
    if (!(thr > 0)) throw Error("EstimatePose2D: no rigid threshold (pose2d.rigid_threshold_m and the scene's are 0)");
    if (xa.size() < kMinRigid)
      return fail("too few pairs with depth on both sides: " + std::to_string(xa.size()) + " < 3");
    std::vector<Eigen::Vector3f> fa, fb;
    for (std::size_t i = 0; i < xa.size(); ++i) {
      fa.push_back(xa[i].cast<float>());
      fb.push_back(xb[i].cast<float>());
    }
    Ransac3DOptions r;
    r.max_iterations = options.max_iterations;
    r.confidence = options.confidence;
    r.random_seed = options.random_seed;
    Estimate rigid = EstimateRigidFromPairs(fa, fb, thr, r);
    rigid.details["method"] = "rigid";
    rigid.details["pairs_without_depth"] = without_depth;
    if (!rigid.ok) return fail(rigid.reason);
    rigid.has_pose = true;
    rigid.rotation_deg = AngleFromRigidDeg(rigid.T_sample_from_a);
    rigid.translation_sigma_m = rigid.residual_rms / std::sqrt(static_cast<double>(rigid.inliers));
    rigid.seconds = Since(t0);
    return rigid;
  }

  if (xa.size() < kMinPnp) return fail("too few pairs with depth in the model: " + std::to_string(xa.size()) + " < 4");
  std::vector<cv::Point3f> object;
  for (const Eigen::Vector3d& x : xa)
    object.emplace_back(static_cast<float>(x.x()), static_cast<float>(x.y()), static_cast<float>(x.z()));
  cv::Mat K =
      (cv::Mat_<double>(3, 3) << b.intrinsics.fx, 0, b.intrinsics.cx, 0, b.intrinsics.fy, b.intrinsics.cy, 0, 0, 1);
  cv::Mat rvec, tvec, inlier_idx;
  cv::UsacParams p;
  p.threshold = options.threshold_px;
  p.confidence = options.confidence;
  p.maxIterations = options.max_iterations;
  p.isParallel = false;  // the parallel variant depends on thread timing
  p.randomGeneratorState = static_cast<int>((options.random_seed ^ (options.random_seed >> 32)) & 0x7fffffff);
  p.sampler = cv::SAMPLING_UNIFORM;
  p.score = cv::SCORE_METHOD_MAGSAC;
  p.loMethod = cv::LOCAL_OPTIM_SIGMA;
  p.loSampleSize = 75;
  p.loIterations = 10;
  bool found = false;
  try {
    found = cv::solvePnPRansac(object, pb, K, cv::noArray(), rvec, tvec, inlier_idx, p);
  } catch (const cv::Exception& ex) {
    return fail(std::string("OpenCV PnP failed: ") + ex.what());
  }
  if (!found || rvec.empty() || tvec.empty() || inlier_idx.empty()) return fail("PnP RANSAC found no pose");
  rvec.convertTo(rvec, CV_64F);
  tvec.convertTo(tvec, CV_64F);
  std::vector<int> inliers(inlier_idx.begin<int>(), inlier_idx.end<int>());
  if (options.refine && inliers.size() >= kMinPnp) {
    std::vector<cv::Point3f> oi;
    std::vector<cv::Point2f> ii;
    for (int i : inliers) {
      oi.push_back(object[i]);
      ii.push_back(pb[i]);
    }
    try {
      cv::solvePnPRefineLM(oi, ii, K, cv::noArray(), rvec, tvec);
    } catch (const cv::Exception& ex) {
      e.details["refine_error"] = ex.what();
    }
  }
  Eigen::Matrix4d T = PoseFromRvecTvec(rvec, tvec);
  if (!T.allFinite()) return fail("PnP gave a non-finite pose");
  // Re-classify at the threshold under the final pose: the reported inliers are the refined pose's.
  inliers.clear();
  double r2 = 0, t2 = 0, sx = 0, sy = 0;
  for (std::size_t i = 0; i < xa.size(); ++i) {
    const double r = Reprojection(T, b.intrinsics, xa[i], pb[i]);
    if (!(r <= options.threshold_px)) continue;
    inliers.push_back(static_cast<int>(i));
    r2 += r * r;
    const double z = (T.topLeftCorner<3, 3>() * xa[i] + T.topRightCorner<3, 1>()).z();
    t2 += (r * z / b.intrinsics.fx) * (r * z / b.intrinsics.fx);
    sx += pa[i].x;
    sy += pa[i].y;
  }
  if (inliers.size() < kMinPnp) return fail("PnP pose has " + std::to_string(inliers.size()) + " inliers (4 needed)");
  const double n = static_cast<double>(inliers.size());
  sx /= n;
  sy /= n;
  double s2 = 0;
  for (int i : inliers) s2 += (pa[i].x - sx) * (pa[i].x - sx) + (pa[i].y - sy) * (pa[i].y - sy);
  e.ok = true;
  e.has_pose = true;
  e.T_sample_from_a = T;
  e.rotation_deg = AngleFromRigidDeg(T);
  e.inliers = inliers.size();
  e.inlier_rate = n / static_cast<double>(xa.size());
  e.residual_rms = std::sqrt(r2 / n);
  e.inlier_spread = std::sqrt(s2 / n);
  e.translation_sigma_m = std::sqrt(t2 / n) / std::sqrt(n);
  e.details["threshold_px"] = options.threshold_px;
  e.seconds = Since(t0);
  return e;
}

}  // namespace mdreg::eval
