// MDv, the 2014 report's multi-descriptor vote (eval/src/fusion/mdv.cpp, mdv6d.cpp): the largest
// cluster of agreeing estimates, on the in-plane angle or on SE(3).
#include "eval_config.hpp"
#include "fusion/fusion.hpp"
#include "measures/vote.hpp"

namespace mdreg::eval {

Estimate MdvVote(const VoteInput& in) {
  const VoteOptions& o = in.config.impl().vote;
  return in.six_dof ? MultiDescriptorVote6D(in.votes, o).estimate : MultiDescriptorVote(in.votes, o).estimate;
}

}  // namespace mdreg::eval
