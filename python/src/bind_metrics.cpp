// mdreg._core.metrics: the public metrics module (mdreg/metrics.hpp), bound as mdreg.metrics.
// Public headers only; matrices in and out as numpy arrays (convert.hpp).
#include <pybind11/stl.h>

#include <cmath>
#include <map>
#include <string>

#include "convert.hpp"
#include "mdreg/metrics.hpp"

namespace mdreg::py {

namespace {

Eigen::Matrix4d Pose(pyb::handle T, const char* what) { return MatrixFromNumpy(T, 4, 4, what); }

Eigen::Vector3d Vector3(pyb::handle v, const char* what) {
  pyb::buffer_info info;
  const pyb::object keep = ContiguousArray(v, "float64", {3}, what, &info);
  const double* p = static_cast<const double*>(info.ptr);
  return Eigen::Vector3d(p[0], p[1], p[2]);
}

std::vector<Eigen::Vector3d> Points(pyb::handle obj, const char* what) {
  pyb::buffer_info info;
  const pyb::object keep = ContiguousArray(obj, "float64", {-1, 3}, what, &info);
  const double* p = static_cast<const double*>(info.ptr);
  std::vector<Eigen::Vector3d> out(static_cast<std::size_t>(info.shape[0]));
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = Eigen::Vector3d(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
  return out;
}

// PairRecord's number fields by name (None reads as NaN).
const std::map<std::string, double metrics::PairRecord::*> kNumberFields = {
    {"overlap", &metrics::PairRecord::overlap},
    {"rre_deg", &metrics::PairRecord::rre_deg},
    {"rte_m", &metrics::PairRecord::rte_m},
    {"rmse_m", &metrics::PairRecord::rmse_m},
    {"superglue_error_deg", &metrics::PairRecord::superglue_error_deg},
    {"imc_error_deg", &metrics::PairRecord::imc_error_deg},
    {"info_error_m2", &metrics::PairRecord::info_error_m2},
    {"ir_gt", &metrics::PairRecord::ir_gt},
    {"ir_mutual", &metrics::PairRecord::ir_mutual},
};

// A pair's curve of fractions: [] or `width` values in [0, 1], else a ValueError naming it.
std::vector<double> Curve(pyb::handle value, std::size_t index, const std::string& key, std::size_t width,
                          const char* what) {
  std::vector<double> c = value.cast<std::vector<double>>();
  bool fractions = true;
  for (double v : c) fractions &= v >= 0 && v <= 1;
  if (!(c.empty() || c.size() == width) || !fractions)
    throw pyb::value_error("pairs[" + std::to_string(index) + "]['" + key + "']: expected [] or " +
                           std::to_string(width) + " fractions in [0, 1] " + what);
  return c;
}

// One pair from a dict with PairRecord's field names; an unknown key is an error naming it.
metrics::PairRecord PairFromDict(const pyb::dict& d, std::size_t index) {
  metrics::PairRecord r;
  for (const auto& [key, value] : d) {
    const std::string k = pyb::str(key);
    if (k == "scene")
      r.scene = value.cast<std::string>();
    else if (k == "modality") {
      const std::string m = value.cast<std::string>();
      if (m != "2d" && m != "3d" && m != "other")
        throw pyb::value_error("pairs[" + std::to_string(index) +
                               "]['modality']: expected '2d', '3d' or 'other', got '" + m + "'");
      r.modality = m == "2d" ? metrics::Modality::k2D : m == "3d" ? metrics::Modality::k3D : metrics::Modality::kOther;
    } else if (k == "ok")
      r.ok = value.cast<bool>();
    else if (k == "pose")
      r.pose = value.cast<bool>();
    else if (const auto field = kNumberFields.find(k); field != kNumberFields.end())
      r.*(field->second) = value.is_none() ? metrics::kNaN : value.cast<double>();
    else if (k == "bestk_fraction_px")
      r.bestk_fraction_px = value.cast<std::vector<double>>();
    else if (k == "mma_mutual_px")  // hpatches: none, or a fraction at each threshold
      r.mma_mutual_px = Curve(value, index, k, metrics::kHpatchesThresholdsPx.size(), "(1..10 px)");
    else if (k == "ir_mutual_tau1")  // 3dmatch: none, or the IR at each tau1
      r.ir_mutual_tau1 = Curve(value, index, k, metrics::kTau1GridCm, "(tau1 = 1..20 cm)");
    else
      throw pyb::value_error("pairs[" + std::to_string(index) + "]: unknown key '" + k +
                             "' (expected the fields of mdreg::metrics::PairRecord)");
  }
  return r;
}

}  // namespace

void DefineMetrics(pyb::module_& parent) {
  pyb::module_ m =
      parent.def_submodule("metrics", "The registration metrics and the field's protocols (eval/METRICS.md).");
  m.attr("version") = metrics::kVersion;
  m.def(
      "rotation_error_deg",
      [](pyb::handle R_est, pyb::handle R_gt) {
        return metrics::RotationErrorDeg(MatrixFromNumpy(R_est, 3, 3, "R_est"), MatrixFromNumpy(R_gt, 3, 3, "R_gt"));
      },
      pyb::arg("R_est"), pyb::arg("R_gt"), "Geodesic rotation error (deg).");
  m.def(
      "translation_error_m",
      [](pyb::handle t_est, pyb::handle t_gt) {
        return metrics::TranslationErrorM(Vector3(t_est, "t_est"), Vector3(t_gt, "t_gt"));
      },
      pyb::arg("t_est"), pyb::arg("t_gt"));
  m.def(
      "point_rmse_m",
      [](pyb::handle points, pyb::handle T_est, pyb::handle T_gt) {
        return metrics::PointRmseM(Points(points, "points"), Pose(T_est, "T_est"), Pose(T_gt, "T_gt"));
      },
      pyb::arg("points"), pyb::arg("T_est"), pyb::arg("T_gt"),
      "Exact RMSE of points (N, 3) under T_est against T_gt (m).");
  m.def(
      "superglue_pose_error_deg",
      [](pyb::handle T_est, pyb::handle T_gt) {
        return metrics::SuperGluePoseErrorDeg(Pose(T_est, "T_est"), Pose(T_gt, "T_gt"));
      },
      pyb::arg("T_est"), pyb::arg("T_gt"), "auc: max(angle_R, angle_t folded), deg; NaN for a zero translation.");
  m.def(
      "imc_pose_error_deg",
      [](pyb::handle T_est, pyb::handle T_gt) {
        return metrics::ImcPoseErrorDeg(Pose(T_est, "T_est"), Pose(T_gt, "T_gt"));
      },
      pyb::arg("T_est"), pyb::arg("T_gt"), "imc: max(err_q, err_t) as evaluate_R_t, deg.");
  m.def(
      "information_matrix",
      [](pyb::handle correspondences) {
        return MatrixToNumpy(metrics::InformationMatrix(Points(correspondences, "correspondences")));
      },
      pyb::arg("correspondences"), "3dmatch: sum of G^T G over ground-truth correspondences (N, 3), (6, 6).");
  m.def(
      "information_error_m2",
      [](pyb::handle T_est, pyb::handle T_gt, pyb::handle info) {
        return metrics::InformationErrorM2(Pose(T_est, "T_est"), Pose(T_gt, "T_gt"),
                                           MatrixFromNumpy(info, 6, 6, "info"));
      },
      pyb::arg("T_est"), pyb::arg("T_gt"), pyb::arg("info"), "3dmatch: the toolbox's transformation error (m^2).");
  m.def("pose_auc", &metrics::PoseAuc, pyb::arg("errors_deg"), pyb::arg("thresholds_deg"));
  m.def("imc_accuracy", &metrics::ImcAccuracy, pyb::arg("errors_deg"), pyb::arg("max_threshold_deg") = 10);
  m.def("fraction_within", &metrics::FractionWithin, pyb::arg("values"), pyb::arg("threshold"));
  m.def("fraction_below", &metrics::FractionBelow, pyb::arg("values"), pyb::arg("threshold"));
  m.def("registration_recall", &metrics::RegistrationRecall, pyb::arg("rre_deg"), pyb::arg("rte_m"),
        pyb::arg("max_rre_deg"), pyb::arg("max_rte_m"));
  m.def("rotation_accuracy_10deg", &metrics::RotationAccuracy10Deg, pyb::arg("rre_deg"));
  m.def("inlier_ratio", &metrics::InlierRatio, pyb::arg("distances_m"), pyb::arg("tau1_m") = metrics::kInlierDistanceM);
  m.def("match_accuracy", &metrics::MatchAccuracy, pyb::arg("errors_px"), pyb::arg("thresholds_px"));
  m.def(
      "protocols",
      [] {
        pyb::list out;
        for (const metrics::Protocol& p : metrics::Protocols()) {
          pyb::dict params;
          for (const metrics::Parameter& q : p.parameters) params[q.name.c_str()] = q.values;
          pyb::dict d;
          d["name"] = p.name;
          d["reference"] = p.reference;
          d["parameters"] = params;
          d["columns"] = p.columns;
          out.append(d);
        }
        return out;
      },
      "Every protocol: name, reference, parameters and the summary's column names.");
  m.def(
      "summarize",
      [](const std::string& protocol, const pyb::list& pairs) {
        const metrics::Protocol& p = metrics::FindProtocol(protocol);
        std::vector<metrics::PairRecord> records;
        for (std::size_t i = 0; i < pairs.size(); ++i) records.push_back(PairFromDict(pairs[i].cast<pyb::dict>(), i));
        pyb::dict out;
        for (const metrics::Column& c : p.summarize(records)) out[c.name.c_str()] = c.value;
        return out;
      },
      pyb::arg("protocol"), pyb::arg("pairs"),
      "One protocol's summary of a group of pairs (dicts with PairRecord's fields), as {column: value}.");
}

}  // namespace mdreg::py
