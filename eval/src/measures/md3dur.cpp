// MD3dUR (the 2014 report): the correspondences FPFH and SHOT352 agree on (and SHOT1344 with
// run.md3dur_with_shot1344), one fit over them.
#include "eval_config.hpp"
#include "features3d/features3d.hpp"
#include "measures/combination.hpp"

namespace mdreg::eval {

std::vector<Correspondence> Md3dUR(const Combination3DInput& in) {
  std::vector<Correspondence> input = Intersect3D(in.matches.at(kFpfh), in.matches.at(kShot352));
  if (in.config.impl().run.md3dur_with_shot1344) input = Intersect3D(input, in.matches.at(kShot1344));
  return input;
}

}  // namespace mdreg::eval
