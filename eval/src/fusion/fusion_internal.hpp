// Shared by mdv.cpp and mdv_plus.cpp: who votes, and JSON of what the fusion reports.
#pragma once
#include <Eigen/Core>
#include <vector>

#include "fusion/fusion.hpp"

namespace mdreg::eval::fusion_internal {

struct Vote {
  int id = -1;
  Modality modality = Modality::k2D;
  double angle_deg = 0;
  const Estimate* estimate = nullptr;
};

// The votes of `estimates` in input order: ok, not fused (ids 0..9), >= min_inliers inliers and
// a finite rotation. Throws mdreg::Error for a measure id out of range. `record` (if not null)
// receives one entry per estimate: id, name, rotation, whether it votes and why not.
std::vector<Vote> CollectVotes(const std::vector<Estimate>& estimates, std::size_t min_inliers,
                               Json* record);

Json MatrixToJson(const Eigen::MatrixXd& m);  // row-major nested arrays
const char* ModalityName(Modality modality);

}  // namespace mdreg::eval::fusion_internal
