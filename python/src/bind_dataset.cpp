// Bindings of the data model (dataset/include/mdreg): intrinsics, frames, PCD I/O, the catalogue.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <tuple>
#include <vector>

#include "convert.hpp"
#include "mdreg/catalogue.hpp"
#include "mdreg/commands.hpp"
#include "mdreg/error.hpp"
#include "mdreg/frame.hpp"
#include "mdreg/pcd_io.hpp"
#include "mdreg/tum.hpp"

namespace mdreg::py {

namespace {

std::string IntrinsicsRepr(const Intrinsics& k) {
  char text[160];
  std::snprintf(text, sizeof(text), "Intrinsics(fx=%.6g, fy=%.6g, cx=%.6g, cy=%.6g)", k.fx, k.fy, k.cx, k.cy);
  return text;
}

// Options from a Python dict ({"intrinsics": "fit", "noise": {"random_seed": 3}}): every key
// one of the struct's fields (mdreg/fields.hpp), strictly typed; the rest keeps the struct's
// defaults.
template <class T>
T OptionsFromDict(pyb::handle config, const std::string& section, T options) {
  const std::vector<std::string> keys = FieldKeys(options, "");
  for (const auto& [key, value] : FlattenConfig(JsonFromPython(config))) {
    if (value.is_object() && IsKnownTable(key, keys)) continue;  // an empty section: noise={}
    if (!SetField(options, "", key, value))
      throw Error(section + ": unknown option '" + key + "' (mdreg-dataset " + section + " --dump-config lists them)");
  }
  options.Check();
  return options;
}

// A Python error (KeyboardInterrupt, or one raised by the callback) met while the work runs
// without the GIL: the work stops after the current item, then the error is raised again.
class PyProgress {
 public:
  explicit PyProgress(pyb::handle fn) : fn_(fn) {}
  ~PyProgress() {
    if (type_) {
      pyb::gil_scoped_acquire gil;
      Py_XDECREF(type_), Py_XDECREF(value_), Py_XDECREF(tb_);
    }
  }
  // Called without the GIL, from the thread that called the work.
  Progress Callback() {
    return [this](std::size_t done, std::size_t total) {
      pyb::gil_scoped_acquire gil;
      if (PyErr_CheckSignals() != 0) return Stash();
      if (fn_.is_none()) return true;
      try {
        pyb::object keep_going = fn_(done, total);
        if (keep_going.is_none()) return true;
        const int truth = PyObject_IsTrue(keep_going.ptr());  // any object's truth, as `if` reads it
        if (truth < 0) return Stash();                        // its __bool__ raised: stopped, the error re-raised after
        return truth == 1;
      } catch (pyb::error_already_set& e) {
        e.restore();
        return Stash();
      }
    };
  }
  // Runs work(progress) without the GIL and returns what it returns; then, with the GIL, raises
  // the Python error that stopped it, if any (also when the work threw after it).
  template <class Work>
  auto Run(Work&& work) {
    decltype(work(Progress{})) result;
    try {
      pyb::gil_scoped_release release;
      result = work(Callback());
    } catch (...) {
      RaiseIfStopped();
      throw;
    }
    RaiseIfStopped();
    return result;
  }
  // With the GIL: raises the stashed error, if any.
  void RaiseIfStopped() {
    if (!type_) return;
    PyErr_Restore(type_, value_, tb_);
    type_ = value_ = tb_ = nullptr;
    throw pyb::error_already_set();
  }

 private:
  bool Stash() {
    PyErr_Fetch(&type_, &value_, &tb_);
    return false;
  }
  pyb::handle fn_;
  PyObject *type_ = nullptr, *value_ = nullptr, *tb_ = nullptr;
};

pyb::dict IngestedSceneDict(const IngestedScene& s) {
  pyb::dict d;
  d["name"] = s.name, d["width"] = s.width, d["height"] = s.height, d["valid_points"] = s.valid_points;
  d["b_origin"] = s.b_origin, d["gt"] = std::string(ToString(s.gt)), d["is_static"] = s.is_static;
  d["intrinsics"] = s.intrinsics, d["intrinsics_source"] = s.intrinsics_source;
  d["measured"] = s.measured;
  if (s.measured) {
    d["residual_rotation_deg"] = s.residual_rotation_deg, d["residual_about_axis_deg"] = s.residual_about_axis_deg;
    d["residual_translation_m"] = s.residual_translation_m, d["fitness"] = s.fitness, d["rmse_m"] = s.rmse_m;
    d["static_by"] = s.static_by;
  }
  d["warnings"] = s.warnings, d["seconds"] = s.seconds;
  return d;
}

}  // namespace

void DefineDataset(pyb::module_& m) {
  using pyb::arg;

  pyb::class_<Intrinsics>(m, "NativeIntrinsics", "Pinhole intrinsics of the colour camera, in pixels.")
      .def(pyb::init([](double fx, double fy, double cx, double cy) {
             Intrinsics k;
             k.fx = fx, k.fy = fy, k.cx = cx, k.cy = cy;
             k.Check();
             return k;
           }),
           arg("fx") = Intrinsics{}.fx, arg("fy") = Intrinsics{}.fy, arg("cx") = Intrinsics{}.cx,
           arg("cy") = Intrinsics{}.cy,
           "Defaults are mdreg::Intrinsics' (Kinect v1). Raises mdreg.Error on a bad value.")
      .def_readwrite("fx", &Intrinsics::fx, "focal length along u (px)")
      .def_readwrite("fy", &Intrinsics::fy, "focal length along v (px)")
      .def_readwrite("cx", &Intrinsics::cx, "principal point u (px)")
      .def_readwrite("cy", &Intrinsics::cy, "principal point v (px)")
      .def_property_readonly(
          "K", [](const Intrinsics& k) { return MatrixToNumpy(k.K()); }, "3x3 camera matrix (float64)")
      .def("check", &Intrinsics::Check, "Raises mdreg.Error naming the bad field.")
      .def("__repr__", &IntrinsicsRepr)
      .def(pyb::pickle([](const Intrinsics& k) { return pyb::make_tuple(k.fx, k.fy, k.cx, k.cy); },
                       [](const pyb::tuple& t) {
                         Intrinsics k;
                         k.fx = t[0].cast<double>(), k.fy = t[1].cast<double>();
                         k.cx = t[2].cast<double>(), k.cy = t[3].cast<double>();
                         return k;
                       }));

  pyb::class_<Frame>(m, "NativeFrame",
                     "Native twin of mdreg.Frame (the public name), for the evaluator. An organized RGB-D frame. `xyz` "
                     "and `rgb` return numpy copies: (H, W, 3) "
                     "float32 metres with NaN where invalid, and (H, W, 3) uint8 R, G, B.")
      .def(pyb::init([](pyb::object xyz, pyb::object rgb, const Intrinsics& intrinsics) {
             Frame frame = FrameFromNumpy(xyz, rgb, intrinsics);
             frame.Check("frame");
             return frame;
           }),
           arg("xyz"), arg("rgb") = pyb::none(), arg("intrinsics") = Intrinsics{})
      .def_readonly("width", &Frame::width)
      .def_readonly("height", &Frame::height)
      .def_readwrite("intrinsics", &Frame::intrinsics)
      .def_property("xyz", &XyzToNumpy,
                    [](Frame& f, pyb::object xyz) {
                      Frame g = FrameFromNumpy(xyz, pyb::none(), f.intrinsics);
                      if (g.width != f.width || g.height != f.height)
                        throw Error("xyz: the frame is " + std::to_string(f.height) + "x" + std::to_string(f.width) +
                                    ", the array is not");
                      f.xyz = std::move(g.xyz);
                    })
      .def_property("rgb", &RgbToNumpy,
                    [](Frame& f, pyb::object rgb) {
                      pyb::buffer_info info;
                      pyb::object keep = ContiguousArray(rgb, "uint8", {f.height, f.width, 3}, "rgb", &info);
                      std::memcpy(f.rgb.data(), info.ptr, f.rgb.size());
                    })
      .def("count_valid", &Frame::CountValid, "Pixels with a finite point and z > 0.")
      .def("__repr__", [](const Frame& f) {
        return "Frame(" + std::to_string(f.width) + "x" + std::to_string(f.height) + ", " +
               std::to_string(f.CountValid()) + " valid, " + IntrinsicsRepr(f.intrinsics) + ")";
      });

  m.def(
      "load_pcd", [](const std::string& path, const Intrinsics& intrinsics) { return LoadPcd(path, intrinsics); },
      arg("path"), arg("intrinsics") = Intrinsics{},
      "Reads an organized PCD (ascii, binary or binary_compressed; x y z and rgb/rgba). A PCD holds "
      "no intrinsics: the frame gets `intrinsics`. Raises mdreg.Error naming the file.");
  m.def(
      "save_pcd",
      [](const std::string& path, const Frame& frame, const std::string& format) {
        SavePcd(frame, path, ParsePcdFormat(format));
      },
      arg("path"), arg("frame"), arg("format") = "binary_compressed",
      "Writes XYZRGBA atomically; format: binary_compressed | binary | ascii.");
  m.def(
      "save_pcd",
      [](const std::string& path, pyb::object xyz, pyb::object rgb, const std::string& format) {
        Frame frame = FrameFromNumpy(xyz, rgb, Intrinsics{});
        SavePcd(frame, path, ParsePcdFormat(format));
      },
      arg("path"), arg("xyz"), arg("rgb") = pyb::none(), arg("format") = "binary_compressed",
      "Writes (H, W, 3) float32 xyz (NaN invalid) and uint8 rgb as an organized PCD.");

  pyb::class_<SampleInfo>(m, "NativeSampleInfo", "A sample's identity and ground truth, without pixels.")
      .def_readonly("scene", &SampleInfo::scene)
      .def_readonly("name", &SampleInfo::name)
      .def_readonly("rotation_deg", &SampleInfo::rotation_deg)
      .def_readonly("reference_angle_deg", &SampleInfo::reference_angle_deg)
      .def_property_readonly("gt", [](const SampleInfo& s) { return std::string(ToString(s.gt)); })
      .def_property_readonly("kind", [](const SampleInfo& s) { return std::string(ToString(s.kind)); })
      .def_readonly("overlap", &SampleInfo::overlap)
      .def_property_readonly("id", &SampleInfo::Id)
      .def("__repr__", [](const SampleInfo& s) {
        return "SampleInfo('" + s.Id() +
               "', rotation_deg=" + pyb::str(pyb::float_(s.rotation_deg)).cast<std::string>() + ", gt='" +
               ToString(s.gt) + "')";
      });

  pyb::class_<SceneRecord>(m, "SceneRecord", "A scene: A/B frames, provenance and residual motion.")
      .def(pyb::init<>())
      .def_readwrite("name", &SceneRecord::name)
      .def_readwrite("a", &SceneRecord::a)
      .def_readwrite("b", &SceneRecord::b)
      .def_readwrite("b_origin", &SceneRecord::b_origin)
      .def_property(
          "gt", [](const SceneRecord& s) { return std::string(ToString(s.gt)); },
          [](SceneRecord& s, const std::string& gt) { s.gt = ParseGroundTruth(gt); })
      .def_readwrite("is_static", &SceneRecord::is_static)
      .def_property(
          "T_b_from_a", [](const SceneRecord& s) { return MatrixToNumpy(s.T_b_from_a); },
          [](SceneRecord& s, pyb::object T) { s.T_b_from_a = MatrixFromNumpy(T, 4, 4, "T_b_from_a"); })
      .def_property(
          "meta", [](const SceneRecord& s) { return JsonToPython(s.meta); },
          [](SceneRecord& s, pyb::object meta) { s.meta = JsonFromPython(meta); })
      .def("__repr__", [](const SceneRecord& s) {
        return "SceneRecord('" + s.name + "', " + std::to_string(s.a.width) + "x" + std::to_string(s.a.height) +
               ", b_origin='" + s.b_origin + "', gt='" + ToString(s.gt) + "')";
      });

  pyb::class_<SampleRecord>(m, "SampleRecord", "A sample: the moved B frame and its ground truth.")
      .def(pyb::init<>())
      .def_readwrite("scene", &SampleRecord::scene)
      .def_readwrite("name", &SampleRecord::name)
      .def_readwrite("rotation_deg", &SampleRecord::rotation_deg)
      .def_readwrite("reference_angle_deg", &SampleRecord::reference_angle_deg)
      .def_property(
          "gt", [](const SampleRecord& s) { return std::string(ToString(s.gt)); },
          [](SampleRecord& s, const std::string& gt) { s.gt = ParseGroundTruth(gt); })
      .def_property_readonly("kind", [](const SampleRecord& s) { return std::string(ToString(s.kind)); })
      .def_readonly("overlap", &SampleRecord::overlap)
      .def_readwrite("frame", &SampleRecord::frame)
      .def_property(
          "image_mask", [](const SampleRecord& s) { return MaskToNumpy(s.image_mask, s.frame.width, s.frame.height); },
          [](SampleRecord& s, pyb::object mask) {
            pyb::buffer_info info;
            pyb::object keep = ContiguousArray(mask, "uint8", {s.frame.height, s.frame.width}, "image_mask", &info);
            const auto* p = static_cast<const std::uint8_t*>(info.ptr);
            s.image_mask.assign(p, p + s.frame.Pixels());
          })
      .def_property(
          "H_sample_from_a", [](const SampleRecord& s) { return MatrixToNumpy(s.H_sample_from_a); },
          [](SampleRecord& s, pyb::object H) { s.H_sample_from_a = MatrixFromNumpy(H, 3, 3, "H_sample_from_a"); })
      .def_property(
          "T_sample_from_a", [](const SampleRecord& s) { return MatrixToNumpy(s.T_sample_from_a); },
          [](SampleRecord& s, pyb::object T) { s.T_sample_from_a = MatrixFromNumpy(T, 4, 4, "T_sample_from_a"); })
      .def_property_readonly("id", &SampleRecord::Id)
      .def("__repr__", [](const SampleRecord& s) {
        return "SampleRecord('" + s.Id() +
               "', rotation_deg=" + pyb::str(pyb::float_(s.rotation_deg)).cast<std::string>() + ", gt='" +
               ToString(s.gt) + "')";
      });

  // The C++ reader (the one mdreg-eval uses); mdreg.Catalogue is the pure-h5py twin.
  pyb::class_<Catalogue>(m, "NativeCatalogue",
                         "Native twin of mdreg.Catalogue (the public name): the read-only C++ reader mdreg-eval uses.")
      .def(pyb::init([](const std::string& path) { return Catalogue::Open(path); }), arg("path"),
           "Raises mdreg.Error naming the file: missing, not HDF5, wrong schema or version.")
      .def_property_readonly("path", &Catalogue::path)
      .def(
          "attributes", [](const Catalogue& c) { return JsonToPython(c.attributes()); },
          "Root attributes as a dict (schema, schema_version, catalogue_id, ...).")
      .def("scenes", &Catalogue::Scenes)
      .def("has_scene", &Catalogue::HasScene, arg("name"))
      .def("load_scene", pyb::overload_cast<const std::string&, bool>(&Catalogue::LoadScene, pyb::const_), arg("name"),
           arg("with_frames") = true)
      .def("samples", &Catalogue::Samples, arg("scene") = "",
           "Samples of one scene, or of all scenes when scene is empty.")
      .def("load_sample", pyb::overload_cast<const std::string&>(&Catalogue::LoadSample, pyb::const_), arg("id"),
           "Loads 'scene/sample'.")
      .def("load_sample",
           pyb::overload_cast<const std::string&, const std::string&>(&Catalogue::LoadSample, pyb::const_),
           arg("scene"), arg("name"))
      .def("__repr__", [](const Catalogue& c) { return "Catalogue('" + c.path() + "')"; });

  // The library functions behind mdreg-dataset (mdreg/commands.hpp, mdreg/tum.hpp); mdreg.ingest,
  // rotate, view, import_tum and verify (python/mdreg/__init__.py) are the public face.
  m.def(
      "capture_sources",
      [](const std::string& dir) {
        pyb::list out;
        for (const IngestSource& s : CaptureSources(dir)) out.append(pyb::make_tuple(s.scene, s.a, s.b, s.meta));
        return out;
      },
      arg("dir"), "The scene directories mdreg-capture wrote under dir: (scene, A, B, meta) tuples.");
  m.def(
      "default_config",
      [](const std::string& command) {
        if (command == "ingest") return ToToml(IngestOptions{}, "ingest");
        if (command == "rotate") return ToToml(RotateOptions{}, "rotate");
        if (command == "view") return ToToml(ViewConfig{}, "view");
        if (command == "import-tum") return ToToml(TumImportOptions{}, "import-tum");
        throw Error("default_config: no configuration for '" + command + "' (ingest, rotate, view, import-tum)");
      },
      arg("command"), "The defaults as mdreg-dataset COMMAND --dump-config prints them.");
  m.def(
      "ingest",
      [](const std::string& catalogue,
         const std::vector<std::tuple<std::string, std::string, std::string, std::string>>& rows, pyb::dict config,
         bool replace, double lock_timeout_s, const std::string& command_line, pyb::object progress) {
        IngestOptions options = OptionsFromDict(config, "ingest", IngestOptions{});
        options.replace = replace, options.lock_timeout_s = lock_timeout_s, options.command_line = command_line;
        options.Check();
        std::vector<IngestSource> sources;
        for (const auto& [scene, a, b, meta] : rows) sources.push_back({scene, a, b, meta});
        const IngestResult r =
            PyProgress(progress).Run([&](const Progress& p) { return Ingest(catalogue, sources, options, p); });
        pyb::dict d;
        pyb::list scenes;
        for (const IngestedScene& s : r.scenes) scenes.append(IngestedSceneDict(s));
        d["scenes"] = scenes, d["completed"] = r.completed, d["seconds"] = r.seconds;
        d["config"] = JsonToPython(FieldsToJson(options));
        return d;
      },
      arg("catalogue"), arg("sources"), arg("config"), arg("replace"), arg("lock_timeout_s"), arg("command_line"),
      arg("progress"));
  m.def(
      "rotate",
      [](const std::string& catalogue, const std::vector<std::string>& scenes, pyb::dict config, int threads,
         bool replace, double lock_timeout_s, pyb::object progress) {
        RotateOptions options = OptionsFromDict(config, "rotate", RotateOptions{});
        options.threads = threads, options.replace = replace, options.lock_timeout_s = lock_timeout_s;
        options.Check();
        const RotateResult r =
            PyProgress(progress).Run([&](const Progress& p) { return Rotate(catalogue, scenes, options, p); });
        pyb::dict d;
        d["samples"] = r.samples, d["planned"] = r.planned, d["completed"] = r.completed, d["seconds"] = r.seconds;
        d["config"] = JsonToPython(FieldsToJson(options));
        return d;
      },
      arg("catalogue"), arg("scenes"), arg("config"), arg("threads"), arg("replace"), arg("lock_timeout_s"),
      arg("progress"));
  m.def(
      "view",
      [](const std::string& catalogue, const std::vector<std::string>& scenes, pyb::dict config, int threads,
         bool replace, double lock_timeout_s, pyb::object progress) {
        const ViewConfig c = OptionsFromDict(config, "view", ViewConfig{});
        ViewOptions options;
        c.Apply(&options);
        options.threads = threads, options.replace = replace, options.lock_timeout_s = lock_timeout_s;
        options.Check();
        const ViewResult r =
            PyProgress(progress).Run([&](const Progress& p) { return View(catalogue, scenes, options, p); });
        pyb::list viewed;
        for (const ViewedScene& v : r.scenes) {
          pyb::dict d;
          d["name"] = v.name, d["b_origin"] = v.b_origin, d["noise_added"] = v.noise_added;
          d["pivot_z_m"] = v.pivot_z_m, d["samples"] = v.samples;
          viewed.append(d);
        }
        pyb::dict d;
        d["scenes"] = viewed, d["samples"] = r.samples, d["overlaps"] = r.overlaps, d["planned"] = r.planned;
        d["completed"] = r.completed, d["seconds"] = r.seconds, d["render_seconds"] = r.render_seconds;
        d["config"] = JsonToPython(FieldsToJson(c));
        return d;
      },
      arg("catalogue"), arg("scenes"), arg("config"), arg("threads"), arg("replace"), arg("lock_timeout_s"),
      arg("progress"));
  m.def(
      "import_tum",
      [](const std::string& catalogue, const std::string& root, const std::string& scene_prefix, pyb::dict config,
         bool replace, bool allow_outside_root, double lock_timeout_s, const std::string& command_line,
         pyb::object progress) {
        TumImportOptions o;
        o.catalogue = catalogue, o.root = root, o.scene_prefix = scene_prefix, o.replace = replace;
        o.allow_outside_root = allow_outside_root, o.lock_timeout_s = lock_timeout_s, o.command_line = command_line;
        o = OptionsFromDict(config, "import-tum", o);
        const TumImportResult r = PyProgress(progress).Run([&](const Progress& p) { return ImportTum(o, p); });
        pyb::dict d;
        d["scenes"] = r.scenes, d["completed"] = r.completed, d["seconds"] = r.seconds;
        d["rgb_frames"] = r.rgb_frames, d["depth_frames"] = r.depth_frames, d["gt_poses"] = r.gt_poses;
        d["associated"] = r.associated, d["unmatched_rgb"] = r.unmatched_rgb, d["unmatched_depth"] = r.unmatched_depth;
        d["skipped_outside_gt"] = r.skipped_outside_gt, d["skipped_gt_gap"] = r.skipped_gt_gap;
        d["usable_frames"] = r.usable_frames, d["frames_stored"] = r.frames_stored;
        d["intrinsics"] = r.intrinsics, d["intrinsics_source"] = r.intrinsics_source;
        d["width"] = r.width, d["height"] = r.height;
        d["config"] = JsonToPython(FieldsToJson(o));
        return d;
      },
      arg("catalogue"), arg("root"), arg("scene_prefix"), arg("config"), arg("replace"), arg("allow_outside_root"),
      arg("lock_timeout_s"), arg("command_line"), arg("progress"));
  m.def(
      "verify",
      [](const std::string& catalogue, pyb::object progress) {
        const VerifyResult r = PyProgress(progress).Run([&](const Progress& p) { return Verify(catalogue, p); });
        pyb::dict d;
        d["scenes"] = r.scenes, d["samples"] = r.samples, d["problems"] = r.problems, d["completed"] = r.completed;
        d["ok"] = r.ok();
        return d;
      },
      arg("catalogue"), arg("progress"));
  m.attr("DEFAULT_LOCK_TIMEOUT_S") = kDefaultLockTimeoutS;
  m.attr("DEFAULT_THREADS") = RotateOptions{}.threads;
}

}  // namespace mdreg::py
