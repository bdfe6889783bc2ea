#include "mdreg/geometry.hpp"

#include <Eigen/Dense>
#include <cmath>

#include "mdreg/error.hpp"

namespace mdreg {

namespace {
constexpr double kPi = 3.14159265358979323846;
double Rad(double deg) { return deg * kPi / 180.0; }
double Deg(double rad) { return rad * 180.0 / kPi; }
}  // namespace

Eigen::Matrix4d RotationAboutOpticalAxis(double angle_deg) {
  const double c = std::cos(Rad(angle_deg)), s = std::sin(Rad(angle_deg));
  Eigen::Matrix4d t = Eigen::Matrix4d::Identity();
  t(0, 0) = c;
  t(0, 1) = -s;
  t(1, 0) = s;
  t(1, 1) = c;
  return t;
}

Eigen::Matrix3d HomographyFromRigid(const Intrinsics& intrinsics, const Eigen::Matrix4d& T) {
  const Eigen::Matrix3d k = intrinsics.K();
  return k * T.topLeftCorner<3, 3>() * k.inverse();
}

Eigen::Matrix3d HomographyFromRotation(const Intrinsics& intrinsics, double angle_deg) {
  return HomographyFromRigid(intrinsics, RotationAboutOpticalAxis(angle_deg));
}

double AngleFromHomographyDeg(const Eigen::Matrix3d& H) {
  const Eigen::Matrix3d h = H / H(2, 2);
  return Deg(std::atan2(h(1, 0), h(0, 0)));
}

double AngleFromRigidDeg(const Eigen::Matrix4d& T) { return Deg(std::atan2(T(1, 0), T(0, 0))); }

double RotationMagnitudeDeg(const Eigen::Matrix4d& T) {
  Eigen::AngleAxisd aa(Eigen::Matrix3d(T.topLeftCorner<3, 3>()));
  return Deg(std::abs(aa.angle()));
}

double WrapDeg(double angle_deg) {
  double a = std::fmod(angle_deg, 360.0);
  if (a <= -180.0) a += 360.0;
  if (a > 180.0) a -= 360.0;
  return a;
}

Frame RotateFrame(const Frame& src, double angle_deg, std::vector<std::uint8_t>* image_mask) {
  src.Check("RotateFrame input");
  Frame out = Frame::Allocate(src.width, src.height, src.intrinsics);
  if (image_mask) image_mask->assign(out.Pixels(), 0);
  // Inverse mapping: the source position of each output pixel.
  const Eigen::Matrix3d h_inv = HomographyFromRotation(src.intrinsics, -angle_deg);
  const Eigen::Matrix3d r = RotationAboutOpticalAxis(angle_deg).topLeftCorner<3, 3>();
  const int w = src.width, ht = src.height;
  for (int v = 0; v < ht; ++v) {
    for (int u = 0; u < w; ++u) {
      const Eigen::Vector3d s = h_inv * Eigen::Vector3d(u, v, 1.0);
      const double su = s[0] / s[2], sv = s[1] / s[2];
      const std::size_t o = out.Index(u, v);
      if (su >= 0.0 && sv >= 0.0 && su <= w - 1 && sv <= ht - 1) {
        const int u0 = std::min(static_cast<int>(su), w - 2), v0 = std::min(static_cast<int>(sv), ht - 2);
        const double fu = su - u0, fv = sv - v0;
        for (int c = 0; c < 3; ++c) {
          const double top = (1 - fu) * src.Color(u0, v0)[c] + fu * src.Color(u0 + 1, v0)[c];
          const double bottom = (1 - fu) * src.Color(u0, v0 + 1)[c] + fu * src.Color(u0 + 1, v0 + 1)[c];
          out.rgb[3 * o + c] = static_cast<std::uint8_t>(std::lround((1 - fv) * top + fv * bottom));
        }
        if (image_mask) (*image_mask)[o] = 1;
      }
      const long nu = std::lround(su), nv = std::lround(sv);
      if (nu < 0 || nv < 0 || nu >= w || nv >= ht) continue;
      const std::size_t i = src.Index(static_cast<int>(nu), static_cast<int>(nv));
      if (!src.IsValid(i)) continue;
      const Eigen::Vector3d p(src.xyz[3 * i], src.xyz[3 * i + 1], src.xyz[3 * i + 2]);
      const Eigen::Vector3d q = r * p;
      out.xyz[3 * o] = static_cast<float>(q[0]);
      out.xyz[3 * o + 1] = static_cast<float>(q[1]);
      out.xyz[3 * o + 2] = static_cast<float>(q[2]);
    }
  }
  return out;
}

}  // namespace mdreg
