// Robust 2D motion fit through OpenCV, and the per-descriptor and MD2dR pipelines.
#include <opencv2/calib3d.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>
#include <sstream>
#include <tuple>

#include "features2d/features2d.hpp"
#include "mdreg/error.hpp"

namespace mdreg::eval {
namespace {

constexpr double kPi = 3.14159265358979323846;

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

int MinimalSample(Model2D model) {
  switch (model) {
    case Model2D::kHomography:
      return 4;
    case Model2D::kAffine:
      return 3;
    case Model2D::kSimilarity:
      return 2;
  }
  return 4;
}

bool IsUsac(Method2D method) { return method == Method2D::kMagsac || method == Method2D::kProsac; }

int ClassicFlag(Method2D method) {
  if (method == Method2D::kRansac) return cv::RANSAC;
  if (method == Method2D::kLmeds) return cv::LMEDS;
  return cv::RHO;
}

cv::UsacParams MakeUsacParams(const Ransac2DOptions& o) {
  cv::UsacParams p;
  p.threshold = o.threshold_px;
  p.confidence = o.confidence;
  p.maxIterations = o.max_iterations;
  p.isParallel = false;  // the parallel variant's result depends on thread timing
  // The seed is an int in OpenCV: fold the 64 bits.
  p.randomGeneratorState = static_cast<int>((o.random_seed ^ (o.random_seed >> 32)) & 0x7fffffff);
  if (o.method == Method2D::kMagsac) {
    p.sampler = cv::SAMPLING_UNIFORM;
    p.score = cv::SCORE_METHOD_MAGSAC;
    p.loMethod = cv::LOCAL_OPTIM_SIGMA;
    p.loSampleSize = 75;  // as OpenCV's USAC_MAGSAC preset
    p.loIterations = 10;
  } else {  // prosac: the input is sorted by descriptor distance, best first
    p.sampler = cv::SAMPLING_PROSAC;
    p.score = cv::SCORE_METHOD_MSAC;
    p.loMethod = cv::LOCAL_OPTIM_INNER_LO;
    p.loSampleSize = 14;
    p.loIterations = 10;
  }
  return p;
}

// Least-squares similarity b = [a -b; b a] p + t over the flagged pairs (closed form).
bool FitSimilarity(const std::vector<cv::Point2f>& pa, const std::vector<cv::Point2f>& pb,
                   const std::vector<std::uint8_t>& use, Eigen::Matrix3d* H) {
  double n = 0, max = 0, may = 0, mbx = 0, mby = 0;
  for (std::size_t i = 0; i < pa.size(); ++i) {
    if (!use[i]) continue;
    n += 1;
    max += pa[i].x, may += pa[i].y, mbx += pb[i].x, mby += pb[i].y;
  }
  if (n < 2) return false;
  max /= n, may /= n, mbx /= n, mby /= n;
  double sxx = 0, dot = 0, cross = 0;
  for (std::size_t i = 0; i < pa.size(); ++i) {
    if (!use[i]) continue;
    const double px = pa[i].x - max, py = pa[i].y - may, qx = pb[i].x - mbx, qy = pb[i].y - mby;
    sxx += px * px + py * py;
    dot += px * qx + py * qy;
    cross += px * qy - py * qx;
  }
  if (!(sxx > 1e-9)) return false;
  const double a = dot / sxx, b = cross / sxx;
  *H << a, -b, mbx - (a * max - b * may), b, a, mby - (b * max + a * may), 0, 0, 1;
  return true;
}

double TransferError(const Eigen::Matrix3d& H, const cv::Point2f& p, const cv::Point2f& q) {
  const Eigen::Vector3d h = H * Eigen::Vector3d(p.x, p.y, 1.0);
  if (!(std::abs(h[2]) > 1e-12)) return std::numeric_limits<double>::infinity();
  return std::hypot(h[0] / h[2] - q.x, h[1] / h[2] - q.y);
}

Estimate Fail(Estimate e, const std::string& reason, std::chrono::steady_clock::time_point start) {
  e.ok = false;
  e.reason = reason;
  e.rotation_deg = std::numeric_limits<double>::quiet_NaN();
  e.seconds = SecondsSince(start);
  return e;
}

}  // namespace

bool Model2DSupports(Model2D model, Method2D method) {
  switch (model) {
    case Model2D::kHomography:
      return true;
    case Model2D::kSimilarity:
      return method == Method2D::kRansac || method == Method2D::kLmeds;
    case Model2D::kAffine:
      return method != Method2D::kRho;
  }
  return false;
}

Method2D MethodFor(Model2D model, Method2D method) {
  return Model2DSupports(model, method) ? method : Method2D::kRansac;
}

void Ransac2DOptions::Check() const {
  std::ostringstream msg;
  if (!Model2DSupports(model, method)) {
    std::string supported;
    for (const char* m : EnumNames<Method2D>::kNames)
      if (Model2DSupports(model, ParseEnum<Method2D>(m, "method")))
        supported += std::string(supported.empty() ? "" : ", ") + m;
    msg << "Ransac2DOptions.method = '" << ToString(method) << "': the " << ToString(model) << " model supports "
        << supported << " only (OpenCV)";
  } else if (!(threshold_px > 0 && std::isfinite(threshold_px))) {
    msg << "Ransac2DOptions.threshold_px = " << threshold_px << ": must be > 0";
  } else if (max_iterations < 1) {
    msg << "Ransac2DOptions.max_iterations = " << max_iterations << ": must be >= 1";
  } else if (!(confidence > 0 && confidence < 1)) {
    msg << "Ransac2DOptions.confidence = " << confidence << ": must be in (0, 1)";
  } else if (refine_iterations < 0 || refine_iterations > 100) {
    msg << "Ransac2DOptions.refine_iterations = " << refine_iterations << ": must be in 0..100";
  } else {
    return;
  }
  throw Error(msg.str());
}

Estimate EstimateMotion2D(const std::vector<cv::Point2f>& pts_a, const std::vector<cv::Point2f>& pts_b,
                          const Ransac2DOptions& options) {
  options.Check();
  if (pts_a.size() != pts_b.size()) {
    throw Error("EstimateMotion2D: " + std::to_string(pts_a.size()) + " a-points but " + std::to_string(pts_b.size()) +
                " b-points");
  }
  const auto start = std::chrono::steady_clock::now();
  Estimate e;
  e.correspondences = pts_a.size();
  e.details = Json{{"model", ToString(options.model)}, {"method", ToString(options.method)}};
  const std::size_t n = pts_a.size();
  const int min_sample = MinimalSample(options.model);
  if (n < static_cast<std::size_t>(min_sample)) {
    return Fail(e,
                "too few correspondences: " + std::to_string(n) + " < " + std::to_string(min_sample) + " for a " +
                    ToString(options.model),
                start);
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(pts_a[i].x) || !std::isfinite(pts_a[i].y) || !std::isfinite(pts_b[i].x) ||
        !std::isfinite(pts_b[i].y)) {
      return Fail(e, "non-finite point in correspondence " + std::to_string(i), start);
    }
  }
  {
    // All a-points (or b-points) on one spot: no motion can be read from them.
    auto extent = [](const std::vector<cv::Point2f>& pts) {
      float x0 = pts[0].x, x1 = x0, y0 = pts[0].y, y1 = y0;
      for (const cv::Point2f& p : pts) {
        x0 = std::min(x0, p.x), x1 = std::max(x1, p.x), y0 = std::min(y0, p.y), y1 = std::max(y1, p.y);
      }
      return (x1 - x0) + (y1 - y0);
    };
    if (extent(pts_a) < 1e-3f || extent(pts_b) < 1e-3f) {
      return Fail(e, "degenerate: all points coincide", start);
    }
  }

  cv::Mat model, mask;
  try {
    if (options.model == Model2D::kHomography) {
      if (IsUsac(options.method)) {
        model = cv::findHomography(pts_a, pts_b, mask, MakeUsacParams(options));
      } else {
        model = cv::findHomography(pts_a, pts_b, ClassicFlag(options.method), options.threshold_px, mask,
                                   options.max_iterations, options.confidence);
      }
    } else if (options.model == Model2D::kAffine) {
      if (IsUsac(options.method)) {
        model = cv::estimateAffine2D(pts_a, pts_b, mask, MakeUsacParams(options));
      } else {
        model = cv::estimateAffine2D(pts_a, pts_b, mask, ClassicFlag(options.method), options.threshold_px,
                                     options.max_iterations, options.confidence, 10);
      }
    } else {
      model = cv::estimateAffinePartial2D(pts_a, pts_b, mask, ClassicFlag(options.method), options.threshold_px,
                                          options.max_iterations, options.confidence, 10);
    }
  } catch (const cv::Exception& ex) {
    // USAC throws on some degenerate inputs; that is a failed estimate, not an error.
    return Fail(e, std::string("OpenCV could not fit a ") + ToString(options.model) + ": " + ex.what(), start);
  }
  if (model.empty() || mask.empty()) {
    return Fail(
        e,
        "no " + std::string(ToString(options.model)) + " found by " + ToString(options.method) + " (degenerate input?)",
        start);
  }
  Eigen::Matrix3d H = Eigen::Matrix3d::Identity();
  model.convertTo(model, CV_64F);
  for (int r = 0; r < model.rows; ++r)
    for (int c = 0; c < 3; ++c) H(r, c) = model.at<double>(r, c);
  std::vector<std::uint8_t> inlier(n, 0);
  mask.reshape(1, 1).convertTo(mask, CV_8U);
  for (std::size_t i = 0; i < n; ++i) inlier[i] = mask.at<std::uint8_t>(0, static_cast<int>(i)) ? 1 : 0;

  if (options.model == Model2D::kSimilarity && options.refine_iterations > 0) {
    // OpenCV's LM refinement stops early; the similarity has a closed-form least-squares fit.
    // Re-classify with the refit and repeat until the inlier set is stable.
    int rounds = 0;
    for (; rounds < options.refine_iterations; ++rounds) {
      Eigen::Matrix3d refit;
      if (!FitSimilarity(pts_a, pts_b, inlier, &refit)) break;
      H = refit;
      std::vector<std::uint8_t> next(n, 0);
      for (std::size_t i = 0; i < n; ++i) next[i] = TransferError(H, pts_a[i], pts_b[i]) <= options.threshold_px;
      if (next == inlier) break;
      if (std::count(next.begin(), next.end(), 1) < min_sample) break;
      inlier.swap(next);
    }
    e.details["refine_rounds"] = rounds;
  }

  if (!H.allFinite() || !(std::abs(H(2, 2)) > 1e-12)) {
    return Fail(e, "degenerate " + std::string(ToString(options.model)) + " (H22 = 0 or not finite)", start);
  }
  H /= H(2, 2);
  const double det = H(0, 0) * H(1, 1) - H(0, 1) * H(1, 0);
  if (!(det > 1e-6)) {
    return Fail(
        e, "degenerate " + std::string(ToString(options.model)) + ": det of the linear part " + std::to_string(det),
        start);
  }
  e.H_sample_from_a = H;
  e.rotation_deg = std::atan2(H(1, 0), H(0, 0)) * 180.0 / kPi;

  double sx = 0, sy = 0, res2 = 0;
  std::size_t count = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!inlier[i]) continue;
    ++count;
    sx += pts_a[i].x, sy += pts_a[i].y;
    const double r = TransferError(H, pts_a[i], pts_b[i]);
    res2 += r * r;
  }
  e.inliers = count;
  e.inlier_rate = static_cast<double>(count) / static_cast<double>(n);
  if (count < static_cast<std::size_t>(min_sample)) {
    return Fail(e, "too few inliers: " + std::to_string(count) + " < " + std::to_string(min_sample), start);
  }
  sx /= count, sy /= count;
  double spread2 = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!inlier[i]) continue;
    spread2 += (pts_a[i].x - sx) * (pts_a[i].x - sx) + (pts_a[i].y - sy) * (pts_a[i].y - sy);
  }
  e.residual_rms = std::sqrt(res2 / count);
  e.inlier_spread = std::sqrt(spread2 / count);
  e.details["scale"] = std::sqrt(det);
  // Diagnostic: the rotation of the homography's local Jacobian at the inliers' centroid. The
  // report's atan2(H10, H00) is that Jacobian at pixel (0, 0), a corner of the image, where
  // noise in the perspective row moves it most.
  {
    const double u = H(0, 0) * sx + H(0, 1) * sy + H(0, 2);
    const double v = H(1, 0) * sx + H(1, 1) * sy + H(1, 2);
    const double w = H(2, 0) * sx + H(2, 1) * sy + H(2, 2);
    const double at_centroid = std::atan2(H(1, 0) * w - H(2, 0) * v, H(0, 0) * w - H(2, 0) * u) * 180.0 / kPi;
    e.details["rotation_at_centroid_deg"] = at_centroid;
    e.details["rotation_at_origin_deg"] = e.rotation_deg;
    if (options.angle_reading == AngleReading::kCentroid) e.rotation_deg = at_centroid;
  }
  e.ok = true;
  e.seconds = SecondsSince(start);
  return e;
}

Estimate FitDescriptor2D(int measure_id, const Features2D& a, const Features2D& b,
                         const std::vector<Correspondence>& matches, const Ransac2DOptions& ransac_options) {
  const auto start = std::chrono::steady_clock::now();
  std::vector<cv::Point2f> pa, pb;
  pa.reserve(matches.size());
  pb.reserve(matches.size());
  for (const Correspondence& c : matches) {
    pa.push_back(a.keypoints[c.a].pt);
    pb.push_back(b.keypoints[c.b].pt);
  }
  Estimate e = EstimateMotion2D(pa, pb, ransac_options);
  e.measure_id = measure_id;
  e.keypoints_a = a.keypoints.size();
  e.keypoints_b = b.keypoints.size();
  e.details["fit_seconds"] = e.seconds;
  e.details["features_seconds_b"] = b.seconds;
  e.details["matches"] = matches.size();
  if (!e.ok && a.keypoints.empty()) e.reason = "no keypoints in the model image; " + e.reason;
  if (!e.ok && b.keypoints.empty()) e.reason = "no keypoints in the sample image; " + e.reason;
  e.seconds = SecondsSince(start);
  return e;
}

Estimate RunDescriptor2D(int measure_id, const Features2D& a, const Features2D& b, const Match2DOptions& match_options,
                         const Ransac2DOptions& ransac_options) {
  const auto start = std::chrono::steady_clock::now();
  const std::vector<Correspondence> matches = MatchFeatures2D(a, b, match_options);
  const double match_seconds = SecondsSince(start);
  Estimate e = FitDescriptor2D(measure_id, a, b, matches, ransac_options);
  e.details["match_seconds"] = match_seconds;
  e.seconds = SecondsSince(start);
  return e;
}

namespace {
// Each descriptor's best-K matches, one set per position of a and b.
std::vector<std::vector<Correspondence>> MatchEach(const std::vector<const Features2D*>& a,
                                                   const std::vector<const Features2D*>& b,
                                                   const Match2DOptions& match_options) {
  if (a.size() != b.size()) {
    throw Error("Md2dRInput: " + std::to_string(a.size()) + " model feature sets but " + std::to_string(b.size()) +
                " sample feature sets");
  }
  std::vector<std::vector<Correspondence>> matches;
  for (std::size_t d = 0; d < a.size(); ++d) {
    if (!a[d] || !b[d]) throw Error("Md2dRInput: null feature set at position " + std::to_string(d));
    matches.push_back(MatchFeatures2D(*a[d], *b[d], match_options));
  }
  return matches;
}
}  // namespace

std::vector<PointPair2D> Md2dRInput(const std::vector<const Features2D*>& a, const std::vector<const Features2D*>& b,
                                    const std::vector<std::vector<Correspondence>>& matches) {
  if (a.size() != b.size() || a.size() != matches.size()) {
    throw Error("Md2dRInput: " + std::to_string(a.size()) + " model feature sets, " + std::to_string(b.size()) +
                " sample feature sets and " + std::to_string(matches.size()) + " match sets");
  }
  std::vector<PointPair2D> out;
  std::set<std::tuple<float, float, float, float>> seen;
  for (std::size_t d = 0; d < a.size(); ++d) {
    if (!a[d] || !b[d]) throw Error("Md2dRInput: null feature set at position " + std::to_string(d));
    // Distances of different descriptors are not comparable: sort within each, then concatenate.
    for (const Correspondence& c : matches[d]) {
      const cv::Point2f pa = a[d]->keypoints[c.a].pt, pb = b[d]->keypoints[c.b].pt;
      if (!seen.insert({pa.x, pa.y, pb.x, pb.y}).second) continue;
      out.push_back({pa, pb, c.distance, static_cast<int>(d)});
    }
  }
  return out;
}

std::vector<PointPair2D> Md2dRInput(const std::vector<const Features2D*>& a, const std::vector<const Features2D*>& b,
                                    const Match2DOptions& match_options) {
  return Md2dRInput(a, b, MatchEach(a, b, match_options));
}

Estimate FitMd2dR(const std::vector<const Features2D*>& a, const std::vector<const Features2D*>& b,
                  const std::vector<std::vector<Correspondence>>& matches, const Ransac2DOptions& ransac_options) {
  const auto start = std::chrono::steady_clock::now();
  const std::vector<PointPair2D> pairs = Md2dRInput(a, b, matches);
  std::vector<cv::Point2f> pa, pb;
  std::vector<std::size_t> counts(a.size(), 0);
  for (const PointPair2D& p : pairs) {
    pa.push_back(p.a);
    pb.push_back(p.b);
    ++counts[p.source];
  }
  Estimate e = EstimateMotion2D(pa, pb, ransac_options);
  e.measure_id = kMd2dR;
  for (std::size_t d = 0; d < a.size(); ++d) {
    e.keypoints_a += a[d]->keypoints.size();
    e.keypoints_b += b[d]->keypoints.size();
  }
  e.details["pairs_per_descriptor"] = counts;
  e.details["fit_seconds"] = e.seconds;
  e.seconds = SecondsSince(start);
  return e;
}

Estimate RunMd2dR(const std::vector<const Features2D*>& a, const std::vector<const Features2D*>& b,
                  const Match2DOptions& match_options, const Ransac2DOptions& ransac_options) {
  const auto start = std::chrono::steady_clock::now();
  Estimate e = FitMd2dR(a, b, MatchEach(a, b, match_options), ransac_options);
  e.seconds = SecondsSince(start);
  return e;
}

}  // namespace mdreg::eval
