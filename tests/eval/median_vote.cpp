// A toy vote, the whole of what adding one takes besides its registration line (RegisterVote in
// driver_test.cpp): the component-wise median of the 2D measures' estimates (rotation vectors and
// translations; on in-plane motions the median angle).
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "measures/vote.hpp"

namespace mdreg::test {

namespace {
double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : (v[n / 2 - 1] + v[n / 2]) / 2;
}
}  // namespace

eval::Estimate Median2D(const eval::VoteInput& in) {
  std::vector<const eval::Estimate*> e2;
  for (const eval::Estimate& v : in.votes)
    if (v.ok && eval::MeasureModality(v.measure_id) == Modality::k2D &&
        (in.six_dof ? v.has_pose : std::isfinite(v.rotation_deg)))
      e2.push_back(&v);
  eval::Estimate out;
  out.correspondences = in.votes.size();
  out.inliers = e2.size();
  out.iterations = 1;
  if (e2.empty()) {
    out.reason = "no 2D estimate to take the median of";
    return out;
  }
  std::vector<double> c[6];
  for (const eval::Estimate* e : e2) {
    const Eigen::AngleAxisd aa(Eigen::Matrix3d(e->T_sample_from_a.topLeftCorner<3, 3>()));
    const Eigen::Vector3d r = aa.angle() * aa.axis();
    for (int k = 0; k < 3; ++k) {
      c[k].push_back(in.six_dof ? r[k] : 0.0);
      c[3 + k].push_back(in.six_dof ? e->T_sample_from_a(k, 3) : 0.0);
    }
    if (!in.six_dof) c[2].back() = e->rotation_deg * M_PI / 180;  // the angle about the optical axis
  }
  const Eigen::Vector3d r(Median(c[0]), Median(c[1]), Median(c[2]));
  out.T_sample_from_a.setIdentity();
  if (r.norm() > 0) out.T_sample_from_a.topLeftCorner<3, 3>() = Eigen::AngleAxisd(r.norm(), r.normalized()).matrix();
  out.T_sample_from_a.topRightCorner<3, 1>() << Median(c[3]), Median(c[4]), Median(c[5]);
  out.rotation_deg = in.six_dof ? std::atan2(out.T_sample_from_a(1, 0), out.T_sample_from_a(0, 0)) * 180 / M_PI
                                : Median(c[2]) * 180 / M_PI;
  out.has_pose = true;
  out.ok = true;
  return out;
}

}  // namespace mdreg::test
