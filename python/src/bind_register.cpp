// Bindings of the registration call (eval/include/mdreg/register.hpp); mdreg.register and
// mdreg.Registrar (python/mdreg/register.py) are the public face. Every call releases the GIL.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "convert.hpp"
#include "mdreg/error.hpp"
#include "mdreg/register.hpp"
#include "mdreg/score.hpp"

namespace mdreg::py {

namespace {

using pyb::arg;

pyb::object Points(const std::vector<Eigen::Vector2f>& p) {
  void* data = nullptr;
  pyb::object a = NewArray({static_cast<pyb::ssize_t>(p.size()), 2}, "float32", &data);
  auto* f = static_cast<float*>(data);
  for (std::size_t i = 0; i < p.size(); ++i) {
    f[2 * i] = p[i].x();
    f[2 * i + 1] = p[i].y();
  }
  return a;
}
pyb::object Points(const std::vector<Eigen::Vector3f>& p) {
  void* data = nullptr;
  pyb::object a = NewArray({static_cast<pyb::ssize_t>(p.size()), 3}, "float32", &data);
  auto* f = static_cast<float*>(data);
  for (std::size_t i = 0; i < p.size(); ++i)
    for (int k = 0; k < 3; ++k) f[3 * i + k] = p[i][k];
  return a;
}

PairOptions Pair(const std::string& seed_key, const std::string& motion, pyb::object image_mask, const Frame& b) {
  PairOptions p;
  p.seed_key = seed_key;
  if (motion == "6dof")
    p.motion = MotionModel::kSixDof;
  else if (motion == "in-plane")
    p.motion = MotionModel::kInPlane;
  else
    throw Error("motion: '" + motion + "' is not 6dof or in-plane");
  if (!image_mask.is_none()) {
    // Only bool or uint8: a cast from another dtype would wrap 256 to 0 or truncate 0.5 to 0.
    const std::string dtype = pyb::str(pyb::getattr(image_mask, "dtype", pyb::str("?")));
    if (dtype != "bool" && dtype != "uint8")
      throw Error("image_mask: expected a bool or uint8 (H, W) array, got dtype " + dtype);
    pyb::buffer_info info;
    pyb::object arr = ContiguousArray(image_mask, "uint8", {b.height, b.width}, "image_mask", &info);
    const auto* d = static_cast<const std::uint8_t*>(info.ptr);
    p.image_mask.assign(d, d + b.Pixels());
  }
  return p;
}

std::string Repr(const Registration& r) {
  char text[512];
  if (r.ok) {
    const Eigen::Vector3d t = r.T_b_from_a.topRightCorner<3, 1>();
    const double angle =
        std::acos(std::max(-1.0, std::min(1.0, (r.T_b_from_a.topLeftCorner<3, 3>().trace() - 1) / 2))) * 180 / M_PI;
    std::snprintf(text, sizeof(text),
                  "Registration(ok, %s: rotation %.3f deg, translation (%.4f, %.4f, %.4f) m; %zu measures, %.2f s)",
                  r.pose_from.c_str(), angle, t.x(), t.y(), t.z(), r.measures.size(), r.seconds);
  } else {
    std::snprintf(text, sizeof(text), "Registration(failed, %s: %s; %zu measures, %.2f s)", r.pose_from.c_str(),
                  r.reason.c_str(), r.measures.size(), r.seconds);
  }
  return text;
}

}  // namespace

void DefineRegister(pyb::module_& m) {
  pyb::class_<MeasureEstimate>(m, "MeasureEstimate",
                               "One measure's estimate of the motion A -> B: what it was given, what it kept, "
                               "its iterations and time, and its pose or why it has none.")
      .def_readonly("measure_id", &MeasureEstimate::measure_id)
      .def_readonly("measure", &MeasureEstimate::measure)
      .def_property_readonly("modality", [](const MeasureEstimate& e) { return ToString(e.modality); })
      .def_readonly("ok", &MeasureEstimate::ok)
      .def_readonly("reason", &MeasureEstimate::reason)
      .def_readonly("has_pose", &MeasureEstimate::has_pose)
      .def_property_readonly("T_b_from_a", [](const MeasureEstimate& e) { return MatrixToNumpy(e.T_b_from_a); })
      .def_property_readonly("H_b_from_a", [](const MeasureEstimate& e) { return MatrixToNumpy(e.H_b_from_a); })
      .def_readonly("rotation_deg", &MeasureEstimate::rotation_deg)
      .def_readonly("keypoints_a", &MeasureEstimate::keypoints_a)
      .def_readonly("keypoints_b", &MeasureEstimate::keypoints_b)
      .def_readonly("correspondences", &MeasureEstimate::correspondences)
      .def_readonly("inliers", &MeasureEstimate::inliers)
      .def_readonly("inlier_rate", &MeasureEstimate::inlier_rate)
      .def_readonly("iterations", &MeasureEstimate::iterations)
      .def_readonly("seconds", &MeasureEstimate::seconds)
      .def_readonly("residual_rms", &MeasureEstimate::residual_rms)
      .def_readonly("inlier_spread", &MeasureEstimate::inlier_spread)
      .def_readonly("random_seed", &MeasureEstimate::random_seed)
      .def_property_readonly(
          "matches_px",
          [](const MeasureEstimate& e) { return pyb::make_tuple(Points(e.match_px_a), Points(e.match_px_b)); },
          "2D measures: the matched pixels in A and B, two (N, 2) float32 arrays")
      .def_property_readonly(
          "matches_m",
          [](const MeasureEstimate& e) { return pyb::make_tuple(Points(e.match_m_a), Points(e.match_m_b)); },
          "3D measures: the matched keypoints' positions in A and B (m), two (N, 3) float32 arrays")
      .def_property_readonly("details", [](const MeasureEstimate& e) { return JsonToPython(e.details); })
      .def("__repr__", [](const MeasureEstimate& e) {
        char text[384];
        if (e.ok)
          std::snprintf(text, sizeof(text), "MeasureEstimate(%s, %zu/%zu inliers, %d iterations, %.3f s)",
                        e.measure.c_str(), e.inliers, e.correspondences, e.iterations, e.seconds);
        else
          std::snprintf(text, sizeof(text), "MeasureEstimate(%s, failed: %s)", e.measure.c_str(), e.reason.c_str());
        return std::string(text);
      });

  pyb::class_<Registration>(m, "Registration",
                            "The registration of frame B against frame A: the pose T_b_from_a of `pose_from` "
                            "(MDv+ by default), or ok = False and the reason; every measure's estimate.")
      .def_readonly("ok", &Registration::ok)
      .def_readonly("reason", &Registration::reason)
      .def_readonly("pose_from", &Registration::pose_from)
      .def_property_readonly("T_b_from_a", [](const Registration& r) { return MatrixToNumpy(r.T_b_from_a); })
      .def_property_readonly(
          "measures",
          [](const Registration& r) {
            pyb::dict d;
            for (const MeasureEstimate& e : r.measures) d[pyb::str(e.measure)] = pyb::cast(e);
            return d;
          },
          "{name: MeasureEstimate}, in measure id order")
      .def_readonly("seed_key", &Registration::seed_key)
      .def_readonly("random_seed", &Registration::random_seed)
      .def_property_readonly("motion", [](const Registration& r) { return ToString(r.motion); })
      .def_property_readonly("provenance", [](const Registration& r) { return JsonToPython(r.provenance); })
      .def_readonly("seconds", &Registration::seconds)
      .def(
          "to_json", [](const Registration& r) { return ToJson(r).dump(); },
          "The whole result as JSON text, as `mdreg-eval register --json` prints it.")
      .def("__getitem__",
           [](const Registration& r, const std::string& name) {
             const MeasureEstimate* e = r.Find(name);
             if (!e) throw pyb::key_error("no measure '" + name + "' in this registration");
             return *e;
           })
      .def("__repr__", &Repr);

  pyb::class_<PreparedModel>(m, "PreparedModel", "Frame A's side, prepared once by a Registrar.")
      .def_property_readonly("frame", &PreparedModel::frame)
      .def_property_readonly("seconds", &PreparedModel::seconds);

  pyb::class_<Registrar>(m, "NativeRegistrar",
                         "Native twin of mdreg.Registrar: registers frames with one configuration; prepare A once, "
                         "register many Bs.")
      .def(pyb::init([](const EvalConfig& options, int threads, const std::string& pose_from) {
             RegisterOptions o;
             o.config = options;
             o.threads = threads;
             o.pose_from = pose_from;
             auto r = std::make_unique<Registrar>(o);
             SetLibraryThreads(threads);  // OpenCV's threads too, as mdreg-eval: no oversubscribed cores
             return r;
           }),
           arg("options"), arg("threads") = 1, arg("pose_from") = "")
      .def(
          "prepare",
          [](const Registrar& r, const Frame& a) {
            pyb::gil_scoped_release release;
            return r.PrepareModel(a);
          },
          arg("a"))
      .def(
          "register",
          [](const Registrar& r, const PreparedModel& model, const Frame& b, const std::string& seed_key,
             const std::string& motion, pyb::object image_mask) {
            const PairOptions pair = Pair(seed_key, motion, image_mask, b);
            pyb::gil_scoped_release release;
            return r.Register(model, b, pair);
          },
          arg("model"), arg("b"), arg("seed_key") = "register", arg("motion") = "6dof", arg("image_mask") = pyb::none())
      .def_property_readonly("measures", &Registrar::Measures);

  m.def(
      "sample_motion", [](const std::string& kind) { return ToString(SampleMotion(ParseSampleKind(kind))); },
      arg("kind"), "The motion model a sample kind calls for: '6dof' or 'in-plane' (dataset/SCHEMA.md).");
}

}  // namespace mdreg::py
