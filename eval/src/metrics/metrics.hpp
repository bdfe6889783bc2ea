// The field's standard registration metrics, defined once (eval/METRICS.md, metrics_version 1).
// Internal to eval; every function is pure and deterministic.
#pragma once
#include <Eigen/Core>
#include <vector>

namespace mdreg::eval {

// metrics_version: mdreg::kResultsMetricsVersion (mdreg/results.hpp), stored with every result.

// Geodesic rotation error: the angle of R_est^T R_gt, in degrees, in [0, 180]. The trace is
// clamped to [-1, 3] so that rounding never gives NaN.
double RotationErrorDeg(const Eigen::Matrix3d& R_est, const Eigen::Matrix3d& R_gt);
// |t_est - t_gt|, metres.
double TranslationErrorM(const Eigen::Vector3d& t_est, const Eigen::Vector3d& t_gt);
// sqrt(mean over points p of |T_est p - T_gt p|^2), metres: the true RMSE of the points (A's
// valid points, in A's camera frame) under the estimate against the ground truth. NaN for no point.
double PointRmseM(const std::vector<Eigen::Vector3d>& points, const Eigen::Matrix4d& T_est,
                  const Eigen::Matrix4d& T_gt);

// Registration recall of a set of pairs: the fraction with rre <= max_rre_deg and rte <= max_rte_m
// (thresholds inclusive; a failed pair, NaN errors, counts as not registered). NaN for no pair.
double RegistrationRecall(const std::vector<double>& rre_deg, const std::vector<double>& rte_m, double max_rre_deg,
                          double max_rte_m);
// The fraction of values <= threshold (inclusive; NaN counts as above). NaN for no value.
double FractionWithin(const std::vector<double>& values, double threshold);
// The fraction of values < threshold (strict; NaN counts as above). NaN for no value.
double FractionBelow(const std::vector<double>& values, double threshold);
// Rotation-only mean average accuracy: the mean over thresholds 1, 2, ..., 10 deg of
// FractionWithin(rre_deg, threshold); a failure (NaN) is wrong at every threshold.
double RotationMaa10Deg(const std::vector<double>& rre_deg);

}  // namespace mdreg::eval
