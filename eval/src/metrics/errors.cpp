// The per-pair errors and fractions every protocol is built on (mdreg/metrics.hpp).
#include <algorithm>
#include <cmath>

#include "mdreg/metrics.hpp"

namespace mdreg::metrics {

namespace {
constexpr double kPi = 3.14159265358979323846;
}  // namespace

double RotationErrorDeg(const Eigen::Matrix3d& R_est, const Eigen::Matrix3d& R_gt) {
  const double trace = (R_est.transpose() * R_gt).trace();
  if (!std::isfinite(trace)) return kNaN;
  const double c = std::clamp((trace - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c) * 180.0 / kPi;
}

double TranslationErrorM(const Eigen::Vector3d& t_est, const Eigen::Vector3d& t_gt) { return (t_est - t_gt).norm(); }

double PointRmseM(const std::vector<Eigen::Vector3d>& points, const Eigen::Matrix4d& T_est,
                  const Eigen::Matrix4d& T_gt) {
  if (points.empty()) return kNaN;
  const Eigen::Matrix3d dR = T_est.topLeftCorner<3, 3>() - T_gt.topLeftCorner<3, 3>();
  const Eigen::Vector3d dt = T_est.topRightCorner<3, 1>() - T_gt.topRightCorner<3, 1>();
  double sum = 0;
  for (const Eigen::Vector3d& p : points) sum += (dR * p + dt).squaredNorm();
  return std::sqrt(sum / static_cast<double>(points.size()));
}

double FractionWithin(const std::vector<double>& values, double threshold) {
  if (values.empty()) return kNaN;
  std::size_t ok = 0;
  for (double v : values) ok += v <= threshold;  // NaN: false
  return static_cast<double>(ok) / static_cast<double>(values.size());
}

double FractionBelow(const std::vector<double>& values, double threshold) {
  if (values.empty()) return kNaN;
  std::size_t ok = 0;
  for (double v : values) ok += v < threshold;  // NaN: false
  return static_cast<double>(ok) / static_cast<double>(values.size());
}

double RegistrationRecall(const std::vector<double>& rre_deg, const std::vector<double>& rte_m, double max_rre_deg,
                          double max_rte_m) {
  const std::size_t n = std::min(rre_deg.size(), rte_m.size());
  if (n == 0) return kNaN;
  std::size_t ok = 0;
  for (std::size_t i = 0; i < n; ++i) ok += rre_deg[i] <= max_rre_deg && rte_m[i] <= max_rte_m;  // NaN: false
  return static_cast<double>(ok) / static_cast<double>(n);
}

}  // namespace mdreg::metrics
