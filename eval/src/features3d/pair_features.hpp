// FPFH's pair features (pcl::computePairFeatures), with PCL's arithmetic and the order of the two
// points decided without its two acos where it can be (the FPFH measure, eval/src/measures/fpfh.cpp).
#pragma once
#include <Eigen/Core>

namespace mdreg::eval {

// One pair's features as pcl::computePairFeatures(p1, n1, p2, n2, f1, f2, f3, f4) computes them,
// bit for bit (tests/eval/features3d_test.cpp holds it to PCL's on real and crafted pairs).
// Written here because PCL computes acos|n1 . d| and acos|n2 . d| only to compare them, and the
// FPFH measure needs the outcome of that comparison too: PCL's function does not return it.
struct PairFeatures {
  float f1 = 0, f2 = 0, f3 = 0, f4 = 0;  // PCL's f1..f4
  bool full = false;                     // PCL's return value (false: f1..f4 are 0)
  // The two angles are strictly ordered (neither NaN nor equal): the pair (p2, n2, p1, n1) then
  // has the same f1..f3 when no coordinate of p2 - p1 is zero (the negated zero's sign).
  bool ordered = false;
};

PairFeatures ComputePairFeatures(const Eigen::Vector4f& p1, const Eigen::Vector4f& n1, const Eigen::Vector4f& p2,
                                 const Eigen::Vector4f& n2);

}  // namespace mdreg::eval
