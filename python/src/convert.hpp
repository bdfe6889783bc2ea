// numpy <-> C++ conversions through the buffer protocol and numpy's Python API only.
// pybind11/numpy.h is not used on purpose: Debian's pybind11 2.10 reads numpy's C structs with the
// numpy 1.x layout, which numpy 2 changed (PyArray_Descr.elsize), so its arrays would be wrong.
#pragma once
#include <pybind11/pybind11.h>

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "mdreg/frame.hpp"
#include "mdreg/metadata.hpp"

namespace mdreg::py {

namespace pyb = pybind11;

// A new C-contiguous numpy array (numpy.empty) and a writable pointer to its data.
pyb::object NewArray(const std::vector<pyb::ssize_t>& shape, const char* dtype, void** data);

// numpy.ascontiguousarray(obj, dtype) with its shape checked; `what` names the argument in errors
// (-1 in `shape` accepts any size). Keeps the returned array alive while `data` is used.
pyb::object ContiguousArray(pyb::handle obj, const char* dtype, const std::vector<pyb::ssize_t>& shape,
                            const std::string& what, pyb::buffer_info* info);

pyb::object MatrixToNumpy(const Eigen::MatrixXd& m);
Eigen::MatrixXd MatrixFromNumpy(pyb::handle obj, int rows, int cols, const std::string& what);

pyb::object XyzToNumpy(const Frame& frame);  // (H, W, 3) float32
pyb::object RgbToNumpy(const Frame& frame);  // (H, W, 3) uint8
pyb::object MaskToNumpy(const std::vector<std::uint8_t>& mask, int width, int height);
// Builds a frame from (H, W, 3) arrays; rgb may be None (grey 0).
Frame FrameFromNumpy(pyb::handle xyz, pyb::handle rgb, const Intrinsics& intrinsics);

pyb::object JsonToPython(const Json& j);  // through the json module: dicts, lists, numbers
Json JsonFromPython(pyb::handle obj);

}  // namespace mdreg::py
