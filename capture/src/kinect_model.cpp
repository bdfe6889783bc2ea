#include "kinect_model.hpp"

#include <cmath>
#include <cstring>
#include <limits>

namespace mdreg {

double KinectDisparityModel::DepthM(std::uint16_t raw) const {
  if (raw >= invalid_raw) return std::numeric_limits<double>::quiet_NaN();
  const double inv = a_per_raw * raw + b_per_m;
  if (inv <= 0 || 1.0 / inv > max_depth_m) return std::numeric_limits<double>::quiet_NaN();
  return 1.0 / inv;
}

std::uint16_t KinectDisparityModel::Raw(double z_m) const {
  if (!std::isfinite(z_m) || z_m <= 0 || z_m > max_depth_m) return invalid_raw;
  const double raw = std::round((1.0 / z_m - b_per_m) / a_per_raw);
  if (raw < 0 || raw >= invalid_raw) return invalid_raw;
  const auto r = static_cast<std::uint16_t>(raw);
  if (!std::isfinite(DepthM(r))) return invalid_raw;  // rounded past the far limit
  return r;
}

double KinectDisparityModel::StepM(double z_m) const { return std::fabs(a_per_raw) * z_m * z_m; }

Frame FrameFromRegisteredDepth(int width, int height, const std::vector<float>& z_m, const std::uint8_t* rgb,
                               const Intrinsics& intrinsics) {
  Frame f = Frame::Allocate(width, height, intrinsics);
  if (rgb) std::memcpy(f.rgb.data(), rgb, f.rgb.size());
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const float z = z_m[f.Index(u, v)];
      float* p = f.Point(u, v);
      if (std::isfinite(z) && z > 0) {
        p[0] = static_cast<float>((u - intrinsics.cx) * z / intrinsics.fx);
        p[1] = static_cast<float>((v - intrinsics.cy) * z / intrinsics.fy);
        p[2] = z;
      } else {
        p[0] = p[1] = p[2] = kInvalidDepth;
      }
    }
  }
  return f;
}

Frame FrameFromDepthWithDefaultRegistration(int width, int height, const std::vector<float>& z_m,
                                            const std::uint8_t* rgb, const KinectDefaultRegistration& reg) {
  Frame f = Frame::Allocate(width, height, reg.color);
  if (rgb) std::memcpy(f.rgb.data(), rgb, f.rgb.size());
  std::vector<float> zbuf(f.Pixels(), std::numeric_limits<float>::infinity());
  std::vector<float> pts(3 * f.Pixels(), kInvalidDepth);
  const auto& d = reg.depth;
  const auto& c = reg.color;
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const float z = z_m[static_cast<std::size_t>(v) * width + u];
      if (!(std::isfinite(z) && z > 0)) continue;
      const double x = (u - d.cx) * z / d.fx + reg.t_color_from_depth_m[0];
      const double y = (v - d.cy) * z / d.fy + reg.t_color_from_depth_m[1];
      const double zc = z + reg.t_color_from_depth_m[2];
      if (zc <= 0) continue;
      const int uc = static_cast<int>(std::lround(c.fx * x / zc + c.cx));
      const int vc = static_cast<int>(std::lround(c.fy * y / zc + c.cy));
      if (uc < 0 || vc < 0 || uc >= width || vc >= height) continue;
      const std::size_t i = f.Index(uc, vc);
      if (zc < zbuf[i]) {  // nearest surface wins where several depth pixels land
        zbuf[i] = static_cast<float>(zc);
        pts[3 * i] = static_cast<float>(x);
        pts[3 * i + 1] = static_cast<float>(y);
        pts[3 * i + 2] = static_cast<float>(zc);
      }
    }
  }
  f.xyz = std::move(pts);
  return f;
}

}  // namespace mdreg
