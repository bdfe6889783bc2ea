// Compiled with -ffp-contract=off (CMakeLists.txt): every product and sum rounds on its own, as in
// PCL's build of computePairFeatures (SSE2, no FMA).
#include "features3d/pair_features.hpp"

#include <cmath>

namespace mdreg::eval {
namespace {

using V4 = Eigen::Vector4f;

// Eigen's 4-float dot product on SSE, as PCL's build reduces it: the lanes 0 + 2 and 1 + 3, then
// the two sums.
float Dot(const V4& a, const V4& b) {
  const float s0 = a[0] * b[0] + a[2] * b[2];
  const float s1 = a[1] * b[1] + a[3] * b[3];
  return s0 + s1;
}

// Eigen's cross3: the cross product of the first three coefficients, the fourth 0.
V4 Cross3(const V4& a, const V4& b) {
  return V4(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0], 0.0f);
}

// Cosines this far apart have acos values at least this far apart (the slope of acos is at least
// 1 in magnitude), over 80 ulp of pi / 2: libm's acosf, within a few ulp, orders them the same way.
constexpr float kAcosApart = 1e-5f;

}  // namespace

PairFeatures ComputePairFeatures(const V4& p1, const V4& n1, const V4& p2, const V4& n2) {
  PairFeatures out;
  V4 d = p2 - p1;
  d[3] = 0.0f;
  out.f4 = std::sqrt(Dot(d, d));
  if (out.f4 == 0.0f) {
    out.f4 = 0.0f;
    out.ordered = true;  // the reverse pair is 0 too
    return out;
  }
  V4 u = n1, n = n2;
  u[3] = n[3] = 0.0f;
  const float angle1 = Dot(u, d) / out.f4;
  const float angle2 = Dot(n, d) / out.f4;
  // PCL swaps the points when acos|angle1| > acos|angle2|: read from the cosines when they are far
  // apart in [0, 1], where acos reverses their order strictly; otherwise computed as PCL does.
  const float b1 = std::fabs(angle1), b2 = std::fabs(angle2);
  bool swap;
  if (b1 <= 1.0f && b2 <= 1.0f && std::fabs(b1 - b2) > kAcosApart) {
    out.ordered = true;
    swap = b1 < b2;
  } else {
    const float c1 = std::acos(b1), c2 = std::acos(b2);
    out.ordered = std::islessgreater(c1, c2);
    swap = c1 > c2;
  }
  if (swap) {
    u = n2;
    n = n1;
    u[3] = n[3] = 0.0f;
    d *= -1.0f;
    out.f3 = -angle2;
  } else {
    out.f3 = angle1;
  }
  // The Darboux frame u, v = d x u / |d x u|, w = u x v.
  V4 v = Cross3(d, u);
  const float v_norm = std::sqrt(Dot(v, v));
  if (v_norm == 0.0f) {
    out.f1 = out.f2 = out.f3 = out.f4 = 0.0f;
    return out;  // `ordered` stands: the reverse call meets the same zero
  }
  v /= v_norm;
  V4 w = Cross3(u, v);
  v[3] = 0.0f;
  out.f2 = Dot(v, n);
  w[3] = 0.0f;
  out.f1 = std::atan2(Dot(w, n), Dot(u, n));
  out.full = true;
  return out;
}

}  // namespace mdreg::eval
