// mdreg._core: one binding file per C++ module (bind_dataset.cpp, bind_eval.cpp, bind_plugins.cpp,
// bind_metrics.cpp, bind_register.cpp, bind_score.cpp).
#include <pybind11/pybind11.h>

#include <exception>

#include "mdreg/error.hpp"
#include "mdreg/version.hpp"

namespace pyb = pybind11;

namespace mdreg::py {
void DefineDataset(pyb::module_& m);
#ifdef MDREG_WITH_EVAL
void DefineEval(pyb::module_& m);
void DefinePlugins(pyb::module_& m);
void DefineMetrics(pyb::module_& m);
void DefineRegister(pyb::module_& m);
void DefineScore(pyb::module_& m);  // after DefineMetrics: into mdreg._core.metrics
#endif
}  // namespace mdreg::py

PYBIND11_MODULE(_core, m) {
  m.doc() = "Native core of mdreg: PCD I/O, the C++ catalogue reader and the evaluator.";
  // mdreg.Error lives in pure Python so that mdreg works without this module; mdreg::Error
  // becomes it, with the same message. Leaked on purpose: it must outlive module teardown.
  static pyb::object* error_type = nullptr;
  error_type = new pyb::object(pyb::module_::import("mdreg.errors").attr("Error"));
  pyb::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const mdreg::Error& e) {
      PyErr_SetString(error_type->ptr(), e.what());
    }
  });
  m.attr("Error") = *error_type;
  m.attr("__version__") = mdreg::kVersion;
#ifdef MDREG_WITH_EVAL
  m.attr("has_eval") = true;
#else
  m.attr("has_eval") = false;
#endif
  mdreg::py::DefineDataset(m);
#ifdef MDREG_WITH_EVAL
  mdreg::py::DefineEval(m);
  mdreg::py::DefinePlugins(m);
  mdreg::py::DefineMetrics(m);
  mdreg::py::DefineRegister(m);
  mdreg::py::DefineScore(m);
#endif
}
