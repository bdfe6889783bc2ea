// MD3dR (the 2014 report): the three 3D descriptors' matches interleaved, one fit over them all.
#include "measures/combination.hpp"
#include "features3d/features3d.hpp"

namespace mdreg::eval {

std::vector<Correspondence> Md3dR(const Combination3DInput& in) {
  return Interleave3D({in.matches.at(kFpfh), in.matches.at(kShot352), in.matches.at(kShot1344)});
}

}  // namespace mdreg::eval
