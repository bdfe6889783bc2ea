#include "convert.hpp"

#include <cstring>

#include "mdreg/error.hpp"

namespace mdreg::py {

namespace {
std::string ShapeText(const std::vector<pyb::ssize_t>& shape) {
  std::string s = "(";
  for (std::size_t i = 0; i < shape.size(); ++i) {
    if (i) s += ", ";
    s += shape[i] < 0 ? std::string("N") : std::to_string(shape[i]);
  }
  return s + (shape.size() == 1 ? ",)" : ")");
}
}  // namespace

pyb::object NewArray(const std::vector<pyb::ssize_t>& shape, const char* dtype, void** data) {
  pyb::tuple dims(shape.size());
  for (std::size_t i = 0; i < shape.size(); ++i) dims[i] = pyb::int_(shape[i]);
  pyb::object array = pyb::module_::import("numpy").attr("empty")(dims, dtype);
  pyb::buffer_info info = pyb::reinterpret_borrow<pyb::buffer>(array).request(true);
  *data = info.ptr;
  return array;
}

pyb::object ContiguousArray(pyb::handle obj, const char* dtype, const std::vector<pyb::ssize_t>& shape,
                            const std::string& what, pyb::buffer_info* info) {
  pyb::object array = pyb::module_::import("numpy").attr("ascontiguousarray")(obj, dtype);
  *info = pyb::reinterpret_borrow<pyb::buffer>(array).request();
  bool ok = info->ndim == static_cast<pyb::ssize_t>(shape.size());
  for (std::size_t i = 0; ok && i < shape.size(); ++i) {
    ok = shape[i] < 0 || info->shape[i] == shape[i];
  }
  if (!ok) {
    std::vector<pyb::ssize_t> got(info->shape.begin(), info->shape.end());
    throw Error(what + ": expected an array of shape " + ShapeText(shape) + ", got " + ShapeText(got));
  }
  return array;
}

pyb::object MatrixToNumpy(const Eigen::MatrixXd& m) {
  void* data = nullptr;
  pyb::object array = NewArray({m.rows(), m.cols()}, "float64", &data);
  auto* out = static_cast<double*>(data);
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) out[r * m.cols() + c] = m(r, c);
  return array;
}

Eigen::MatrixXd MatrixFromNumpy(pyb::handle obj, int rows, int cols, const std::string& what) {
  pyb::buffer_info info;
  pyb::object keep = ContiguousArray(obj, "float64", {rows, cols}, what, &info);
  const auto* in = static_cast<const double*>(info.ptr);
  Eigen::MatrixXd m(rows, cols);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) m(r, c) = in[r * cols + c];
  return m;
}

pyb::object XyzToNumpy(const Frame& frame) {
  void* data = nullptr;
  pyb::object array = NewArray({frame.height, frame.width, 3}, "float32", &data);
  if (!frame.xyz.empty()) std::memcpy(data, frame.xyz.data(), frame.xyz.size() * sizeof(float));
  return array;
}

pyb::object RgbToNumpy(const Frame& frame) {
  void* data = nullptr;
  pyb::object array = NewArray({frame.height, frame.width, 3}, "uint8", &data);
  if (!frame.rgb.empty()) std::memcpy(data, frame.rgb.data(), frame.rgb.size());
  return array;
}

pyb::object MaskToNumpy(const std::vector<std::uint8_t>& mask, int width, int height) {
  void* data = nullptr;
  pyb::object array = NewArray({height, width}, "uint8", &data);
  if (mask.size() == static_cast<std::size_t>(width) * height && !mask.empty()) {
    std::memcpy(data, mask.data(), mask.size());
  } else {
    std::memset(data, 0, static_cast<std::size_t>(width) * height);
  }
  return array;
}

Frame FrameFromNumpy(pyb::handle xyz, pyb::handle rgb, const Intrinsics& intrinsics) {
  pyb::buffer_info xyz_info;
  pyb::object xyz_array = ContiguousArray(xyz, "float32", {-1, -1, 3}, "xyz", &xyz_info);
  const auto height = static_cast<int>(xyz_info.shape[0]);
  const auto width = static_cast<int>(xyz_info.shape[1]);
  Frame frame = Frame::Allocate(width, height, intrinsics);
  std::memcpy(frame.xyz.data(), xyz_info.ptr, frame.xyz.size() * sizeof(float));
  if (!rgb.is_none()) {
    pyb::buffer_info rgb_info;
    pyb::object rgb_array = ContiguousArray(rgb, "uint8", {height, width, 3}, "rgb", &rgb_info);
    std::memcpy(frame.rgb.data(), rgb_info.ptr, frame.rgb.size());
  } else {
    std::fill(frame.rgb.begin(), frame.rgb.end(), std::uint8_t{0});
  }
  return frame;
}

pyb::object JsonToPython(const Json& j) { return pyb::module_::import("json").attr("loads")(j.dump()); }

Json JsonFromPython(pyb::handle obj) {
  std::string text = pyb::str(pyb::module_::import("json").attr("dumps")(obj));
  return Json::parse(text);
}

}  // namespace mdreg::py
