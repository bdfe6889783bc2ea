// Bindings of the descriptor registry (eval/include/mdreg/measures.hpp): Python functions as 2D
// and 3D descriptors, C++ plugins, and the list of measures. The pinned Python signatures:
//   2D: fn(rgb (H, W, 3) uint8, mask (H, W) bool) -> (keypoints (N, 2) float32,
//                                                     descriptors (N, D) float32 | uint8)
//   3D: fn(xyz (H, W, 3) float32, rgb (H, W, 3) uint8, keypoints (K, 3) float32) -> (K, D) float32
// Anything else a function returns, and anything it raises, becomes an mdreg::Error whose
// message is the measure's failure reason; the evaluation goes on.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstring>
#include <string>
#include <vector>

#include "convert.hpp"
#include "mdreg/error.hpp"
#include "mdreg/measures.hpp"
#include "plugin_host/protocol.hpp"

namespace mdreg::py {

namespace {

bool Finalizing() {
#if PY_VERSION_HEX >= 0x030D0000
  return Py_IsFinalizing();
#else
  return _Py_IsFinalizing();
#endif
}

// Keeps a Python callable; copies and destruction happen with the GIL held.
class PyCallable {
 public:
  explicit PyCallable(pyb::object fn) : fn_(new pyb::object(std::move(fn))) {}
  ~PyCallable() {
    // The registry is a static: it may be destroyed at process exit, after the interpreter, when
    // taking the GIL would wait for ever. Then the reference is left to the dying process.
    if (!Py_IsInitialized() || Finalizing()) {
      fn_->release();
    } else {
      pyb::gil_scoped_acquire gil;
      fn_->release().dec_ref();
    }
    delete fn_;
  }
  PyCallable(const PyCallable&) = delete;
  PyCallable& operator=(const PyCallable&) = delete;
  const pyb::object& fn() const { return *fn_; }

 private:
  pyb::object* fn_;
};

std::vector<pyb::ssize_t> ShapeOf(const pyb::object& array) {
  std::vector<pyb::ssize_t> shape;
  for (auto d : pyb::tuple(array.attr("shape"))) shape.push_back(d.cast<pyb::ssize_t>());
  return shape;
}

std::string ShapeText(const std::vector<pyb::ssize_t>& shape) {
  std::string s = "(";
  for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + (shape.size() == 1 ? ",)" : ")");
}

// numpy.asarray(value) with its dtype name and shape; `what` names it in errors.
pyb::object AsArray(pyb::handle value, const std::string& what, std::string* dtype) {
  pyb::object array;
  try {
    array = pyb::module_::import("numpy").attr("asarray")(value);
  } catch (const pyb::error_already_set& e) {
    throw Error(what + " is not an array: " + e.what());
  }
  *dtype = pyb::str(array.attr("dtype").attr("name")).cast<std::string>();
  return array;
}

// Runs the callable; a Python exception becomes mdreg::Error "<Type>: <message>".
pyb::object Call(const std::string& name, const pyb::object& fn, const pyb::args& args) {
  try {
    return fn(*args);
  } catch (pyb::error_already_set& e) {
    const std::string type = pyb::str(e.type().attr("__name__")).cast<std::string>();
    const std::string message = pyb::str(e.value()).cast<std::string>();
    throw Error(name + " raised " + type + ": " + message);
  }
}

class PyDescriptor2D final : public Descriptor2D {
 public:
  PyDescriptor2D(std::string name, std::shared_ptr<PyCallable> fn) : name_(std::move(name)), fn_(std::move(fn)) {}

  Features2DOut Compute(const Image2D& image) const override {
    pyb::gil_scoped_acquire gil;
    const pyb::ssize_t h = image.height, w = image.width;
    void* data = nullptr;
    pyb::object rgb = NewArray({h, w, 3}, "uint8", &data);
    std::memcpy(data, image.rgb, static_cast<std::size_t>(h * w * 3));
    pyb::object mask = NewArray({h, w}, "bool", &data);
    auto* m = static_cast<bool*>(data);
    for (pyb::ssize_t i = 0; i < h * w; ++i) m[i] = image.mask ? image.mask[i] != 0 : true;
    pyb::object result = Call(name_, fn_->fn(), pyb::make_tuple(rgb, mask));
    if (!pyb::isinstance<pyb::tuple>(result) && !pyb::isinstance<pyb::list>(result))
      throw Error(name_ + " returned " + pyb::str(result.get_type().attr("__name__")).cast<std::string>() +
                  "; expected a tuple (keypoints (N, 2) float32, descriptors (N, D) float32 or uint8)");
    pyb::sequence pair = result;
    if (pair.size() != 2)
      throw Error(name_ + " returned " + std::to_string(pair.size()) +
                  " values; expected 2 (keypoints (N, 2) float32, descriptors (N, D) float32 or uint8)");
    std::string kdtype, ddtype;
    pyb::object kp = AsArray(pair[0], name_ + ": keypoints", &kdtype);
    pyb::object desc = AsArray(pair[1], name_ + ": descriptors", &ddtype);
    const auto ks = ShapeOf(kp), ds = ShapeOf(desc);
    if (kdtype != "float32" || ks.size() != 2 || ks[1] != 2)
      throw Error(name_ + ": keypoints must be (N, 2) float32, got " + ShapeText(ks) + " " + kdtype);
    if ((ddtype != "float32" && ddtype != "uint8") || ds.size() != 2 || ds[0] != ks[0] || (ds[0] > 0 && ds[1] < 1))
      throw Error(name_ + ": descriptors must be (N, D) float32 or uint8 with N = " + std::to_string(ks[0]) +
                  " keypoints and D >= 1, got " + ShapeText(ds) + " " + ddtype);
    Features2DOut out;
    const pyb::ssize_t n = ks[0];
    pyb::buffer_info kinfo, dinfo;
    pyb::object kc = ContiguousArray(kp, "float32", {n, 2}, name_ + ": keypoints", &kinfo);
    const auto* k = static_cast<const float*>(kinfo.ptr);
    for (pyb::ssize_t i = 0; i < n; ++i) {
      if (!std::isfinite(k[2 * i]) || !std::isfinite(k[2 * i + 1]))
        throw Error(name_ + ": keypoint " + std::to_string(i) + " is not finite (" + std::to_string(k[2 * i]) + ", " +
                    std::to_string(k[2 * i + 1]) + ")");
      Keypoint2D p;
      p.x = k[2 * i];
      p.y = k[2 * i + 1];
      out.keypoints.push_back(p);
    }
    out.dims = static_cast<int>(ds[1]);
    pyb::object dc = ContiguousArray(desc, ddtype.c_str(), {n, ds[1]}, name_ + ": descriptors", &dinfo);
    if (ddtype == "float32") {
      out.norm = DescriptorNorm::kL2;
      const auto* d = static_cast<const float*>(dinfo.ptr);
      out.f32.assign(d, d + n * ds[1]);
      for (float v : out.f32)
        if (!std::isfinite(v)) throw Error(name_ + ": descriptors hold a non-finite value");
    } else {
      out.norm = DescriptorNorm::kHamming;
      const auto* d = static_cast<const std::uint8_t*>(dinfo.ptr);
      out.u8.assign(d, d + n * ds[1]);
    }
    return out;
  }

 private:
  std::string name_;
  std::shared_ptr<PyCallable> fn_;
};

class PyDescriptor3D final : public Descriptor3D {
 public:
  PyDescriptor3D(std::string name, std::shared_ptr<PyCallable> fn) : name_(std::move(name)), fn_(std::move(fn)) {}

  Descriptors3DOut Compute(const Cloud3D& cloud) const override {
    pyb::gil_scoped_acquire gil;
    const pyb::ssize_t h = cloud.height, w = cloud.width, k = static_cast<pyb::ssize_t>(cloud.keypoints);
    void* data = nullptr;
    pyb::object xyz = NewArray({h, w, 3}, "float32", &data);
    std::memcpy(data, cloud.frame_xyz, static_cast<std::size_t>(h * w * 3) * sizeof(float));
    pyb::object rgb = NewArray({h, w, 3}, "uint8", &data);
    std::memcpy(data, cloud.frame_rgb, static_cast<std::size_t>(h * w * 3));
    pyb::object kp = NewArray({k, 3}, "float32", &data);
    auto* p = static_cast<float*>(data);
    for (pyb::ssize_t i = 0; i < k; ++i)
      for (int j = 0; j < 3; ++j) p[3 * i + j] = cloud.xyz[3 * static_cast<std::size_t>(cloud.keypoint_indices[i]) + j];
    pyb::object result = Call(name_, fn_->fn(), pyb::make_tuple(xyz, rgb, kp));
    std::string dtype;
    pyb::object desc = AsArray(result, name_ + ": descriptors", &dtype);
    const auto ds = ShapeOf(desc);
    if (dtype != "float32" || ds.size() != 2 || ds[0] != k || ds[1] < 1)
      throw Error(name_ + ": descriptors must be (K, D) float32 with K = " + std::to_string(k) +
                  " keypoints and D >= 1, got " + ShapeText(ds) + " " + dtype);
    pyb::buffer_info info;
    pyb::object dc = ContiguousArray(desc, "float32", {k, ds[1]}, name_ + ": descriptors", &info);
    Descriptors3DOut out;
    out.dims = static_cast<int>(ds[1]);
    const auto* d = static_cast<const float*>(info.ptr);
    out.data.assign(d, d + k * ds[1]);  // a row with NaN: no descriptor there (mdreg drops it)
    return out;
  }

 private:
  std::string name_;
  std::shared_ptr<PyCallable> fn_;
};

pyb::object MeasureToPython(const MeasureInfo& m) {
  pyb::dict d;
  d["id"] = m.id;
  d["name"] = m.name;
  d["modality"] = ToString(m.modality);
  d["kind"] = m.kind == MeasureKind::kDescriptor    ? "descriptor"
              : m.kind == MeasureKind::kCombination ? "combination"
                                                    : "fusion";
  d["builtin"] = m.builtin;
  d["provenance"] = JsonToPython(m.provenance);
  return std::move(d);
}

}  // namespace

void DefinePlugins(pyb::module_& m) {
  using pyb::arg;
  m.def(
      "register_descriptor2d",
      [](const std::string& name, pyb::object fn, pyb::object provenance, int id) {
        if (!PyCallable_Check(fn.ptr())) throw Error("register_descriptor2d(" + name + "): fn is not callable");
        auto callable = std::make_shared<PyCallable>(fn);
        return RegisterDescriptor2D(
            name, [name, callable](const EvalConfig&) { return std::make_shared<PyDescriptor2D>(name, callable); },
            provenance.is_none() ? Json::object() : JsonFromPython(provenance), id);
      },
      arg("name"), arg("fn"), arg("provenance") = pyb::none(), arg("id") = -1,
      "Registers fn(rgb, mask) -> (keypoints, descriptors) as a 2D descriptor measure; returns its id "
      "(from 100, or `id`). Use mdreg.register_descriptor2d, which records the provenance.");
  m.def(
      "register_descriptor3d",
      [](const std::string& name, pyb::object fn, pyb::object provenance, int id) {
        if (!PyCallable_Check(fn.ptr())) throw Error("register_descriptor3d(" + name + "): fn is not callable");
        auto callable = std::make_shared<PyCallable>(fn);
        return RegisterDescriptor3D(
            name, [name, callable](const EvalConfig&) { return std::make_shared<PyDescriptor3D>(name, callable); },
            provenance.is_none() ? Json::object() : JsonFromPython(provenance), id);
      },
      arg("name"), arg("fn"), arg("provenance") = pyb::none(), arg("id") = -1,
      "Registers fn(xyz, rgb, keypoints) -> descriptors as a 3D descriptor measure; returns its id.");
  m.def(
      "register_isolated_descriptor",
      [](const std::string& name, const std::string& modality, std::vector<std::string> command, pyb::object provenance,
         int id) {
        if (modality != "2D" && modality != "3D")
          throw Error("register_isolated_descriptor(" + name + "): modality must be '2D' or '3D', got '" + modality +
                      "'");
        return RegisterIsolatedDescriptor(name, modality == "2D" ? Modality::k2D : Modality::k3D, std::move(command),
                                          provenance.is_none() ? Json::object() : JsonFromPython(provenance), id);
      },
      arg("name"), arg("modality"), arg("command"), arg("provenance") = pyb::none(), arg("id") = -1,
      "Registers a descriptor computed in worker processes started with `command` (mdreg._plugin_worker); "
      "returns its id. A call that crashes, exits or overruns run.plugin_timeout_s fails that row only.");
  m.def(
      "_serve_descriptor",
      [](const std::string& name, const std::string& modality, pyb::object fn) {
        auto callable = std::make_shared<PyCallable>(fn);
        plugin::Served served{name, nullptr, nullptr};
        if (modality == "2D")
          served.d2 = std::make_shared<PyDescriptor2D>(name, callable);
        else
          served.d3 = std::make_shared<PyDescriptor3D>(name, callable);
        return plugin::Serve(plugin::kWorkerFd, {served});
      },
      arg("name"), arg("modality"), arg("fn"),
      "In a plugin worker process (mdreg._plugin_worker): serves fn on fd 3 until mdreg closes it; the exit code.");
  m.def(
      "_serve_error", [](const std::string& message) { return plugin::ServeError(plugin::kWorkerFd, message); },
      arg("message"), "In a plugin worker process: tells mdreg it cannot serve, and why; the exit code.");
  m.def("load_plugin", &LoadDescriptorPlugin, arg("path"),
        "Loads a C++ descriptor plugin (eval/PLUGINS.md); returns the ids it registered.");
  m.def(
      "measures",
      [] {
        pyb::list out;
        for (const MeasureInfo& mi : RegisteredMeasures()) out.append(MeasureToPython(mi));
        return out;
      },
      "Every registered measure in id order: dicts with id, name, modality, kind, builtin, provenance.");
  m.attr("descriptor_api_version") = kDescriptorApiVersion;
}

}  // namespace mdreg::py
