// MD3dUR (the 2014 report): the correspondences FPFH and SHOT352 agree on (and SHOT1344 with
// md3dur.with_shot1344), one fit over them. Its options section is md3dur.
#include "eval_config.hpp"
#include "features3d/features3d.hpp"
#include "measures/combination.hpp"

namespace mdreg::eval {

// md3dur: MD3dUR's options.
struct Md3dUROptions {
  bool with_shot1344 = false;  // intersect SHOT1344's matches too (the report: FPFH and SHOT352)
  void Check() const {}
  template <class Self, class Visitor>  // each field once (options.hpp)
  static void VisitFields(Self& s, Visitor&& v) {
    v("with_shot1344", s.with_shot1344);
  }
};

std::shared_ptr<const OptionsSection> Md3dURSection() { return OptionsSection::Of<Md3dUROptions>("md3dur"); }

std::vector<Correspondence> Md3dUR(const Combination3DInput& in) {
  std::vector<Correspondence> input = Intersect3D(in.matches.at(kFpfh), in.matches.at(kShot352));
  if (in.config.impl().sections.at("md3dur").As<Md3dUROptions>().with_shot1344)
    input = Intersect3D(input, in.matches.at(kShot1344));
  return input;
}

}  // namespace mdreg::eval
