// MDv, the 2014 report's multi-descriptor vote (eval/src/fusion/mdv.cpp, mdv6d.cpp): the largest
// cluster of agreeing estimates, on the in-plane angle or on SE(3). Its options section is `vote`
// (VoteOptions, fusion.hpp; the name it had before it was MDv's own).
#include "eval_config.hpp"
#include "fusion/fusion.hpp"
#include "measures/vote.hpp"

namespace mdreg::eval {

std::shared_ptr<const OptionsSection> MdvSection() { return OptionsSection::Of<VoteOptions>("vote"); }

Estimate MdvVote(const VoteInput& in) {
  const VoteOptions& o = in.config.impl().sections.at("vote").As<VoteOptions>();
  return in.six_dof ? MultiDescriptorVote6D(in.votes, o).estimate : MultiDescriptorVote(in.votes, o).estimate;
}

}  // namespace mdreg::eval
