// MD2dR (the 2014 report): the built-in 2D descriptors' best-K matches pooled, duplicates kept
// once, one 2D fit over them (features2d/ransac2d.cpp).
#include "measures/combination.hpp"

namespace mdreg::eval {

std::vector<PointPair2D> Md2dRPairs(const Combination2DInput& in) { return Md2dRInput(in.a, in.b, in.matches); }

Estimate Md2dRFit(const Combination2DInput& in, const Ransac2DOptions& options) {
  return FitMd2dR(in.a, in.b, in.matches, options);
}

}  // namespace mdreg::eval
