# mdreg._core: the pybind11 module over mdreg_core (and the evaluator when it is built).
# `pip install ./python` builds it through scikit-build-core (python/pyproject.toml), which runs
# this project and installs _core into the wheel's mdreg/. With MDREG_PYTHON_INPLACE it is also
# written into python/mdreg/, so that the source tree imports it (the tests); that copy is
# gitignored (python/.gitignore).
#
# The interpreter must be the one that will import the module (the project's .venv): pass
# -DPython_EXECUTABLE=/path/to/.venv/bin/python, or configure with the venv activated. Without
# either, <repo>/.venv/bin/python is used when it exists.
if(NOT DEFINED Python_EXECUTABLE AND NOT DEFINED ENV{VIRTUAL_ENV}
   AND EXISTS ${CMAKE_SOURCE_DIR}/.venv/bin/python)
  set(Python_EXECUTABLE ${CMAKE_SOURCE_DIR}/.venv/bin/python CACHE FILEPATH "Python for mdreg._core")
endif()
set(Python_FIND_VIRTUALENV FIRST)
# Development.Module only: an extension module must not link libpython.
find_package(Python 3.8 REQUIRED COMPONENTS Interpreter Development.Module)
# Python found first puts pybind11 into its FindPython mode (same interpreter, no FindPythonLibsNew).
find_package(pybind11 2.6 CONFIG REQUIRED)
message(STATUS "mdreg._core for ${Python_EXECUTABLE} (Python ${Python_VERSION})")

option(MDREG_PYTHON_INPLACE "Write mdreg._core into python/mdreg/ for imports from the source tree" ON)
set(MDREG_PYTHON_EVAL_TARGET mdreg_eval CACHE STRING "The evaluator library bind_eval.cpp links")

set(_core_sources src/module.cpp src/convert.cpp src/bind_dataset.cpp)
if(TARGET ${MDREG_PYTHON_EVAL_TARGET})
  list(APPEND _core_sources src/bind_eval.cpp src/bind_plugins.cpp src/bind_metrics.cpp src/bind_register.cpp
       src/bind_score.cpp)
endif()
pybind11_add_module(_core MODULE ${_core_sources})
target_link_libraries(_core PRIVATE mdreg_core mdreg_tum)
if(TARGET ${MDREG_PYTHON_EVAL_TARGET})
  target_link_libraries(_core PRIVATE ${MDREG_PYTHON_EVAL_TARGET} mdreg_metrics)
  # batch's workers evaluate through _core: one-thread OpenMP regions inline, as in mdreg-eval.
  if(TARGET mdreg_omp_inline)
    target_link_libraries(_core PRIVATE mdreg_omp_inline)
  endif()
  target_compile_definitions(_core PRIVATE MDREG_WITH_EVAL=1)
  message(STATUS "mdreg._core binds the evaluator (${MDREG_PYTHON_EVAL_TARGET})")
else()
  message(STATUS "mdreg._core without the evaluator (no target ${MDREG_PYTHON_EVAL_TARGET})")
endif()
if(MDREG_PYTHON_INPLACE)
  set_target_properties(_core PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/mdreg)
endif()
if(SKBUILD)
  # Built by scikit-build-core: the wheel's mdreg/_core (install.components in pyproject.toml).
  install(TARGETS _core LIBRARY DESTINATION mdreg COMPONENT python)
endif()
# The worker that runs C++ plugins apart (eval/PLUGINS.md): found beside _core, as beside mdreg-eval.
if(TARGET mdreg-plugin-worker AND TARGET ${MDREG_PYTHON_EVAL_TARGET})
  add_dependencies(_core mdreg-plugin-worker)
  if(MDREG_PYTHON_INPLACE)  # gitignored, as _core
    add_custom_target(mdreg_plugin_worker_inplace ALL
      COMMAND ${CMAKE_COMMAND} -E copy_if_different $<TARGET_FILE:mdreg-plugin-worker> ${CMAKE_CURRENT_SOURCE_DIR}/mdreg/
      DEPENDS mdreg-plugin-worker VERBATIM)
  endif()
  if(SKBUILD)
    install(TARGETS mdreg-plugin-worker RUNTIME DESTINATION mdreg COMPONENT python)
  endif()
endif()
