// The 3dmatch protocol's ground-truth correspondences of one sample (eval/METRICS.md "3dmatch").
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "mdreg/frame.hpp"
#include "mdreg/metrics.hpp"

namespace mdreg {

// As the 3DMatch toolbox forms them (getGtInfoLog.m; metrics::kInfo*): both clouds averaged on a 1 cm grid, A's
// points moved by T_gt into the sample's frame, those whose nearest sample point is closer than
// 6 mm kept, and at most 5000 of them drawn at random with `seed` (a seeded partial Fisher-Yates:
// MATLAB's own random stream cannot be reproduced). In the sample's frame, metres.
std::vector<Eigen::Vector3d> GroundTruthCorrespondences(const Frame& a, const Frame& sample,
                                                        const Eigen::Matrix4d& T_gt, std::uint64_t seed);

// A frame's valid points averaged on the 1 cm grid (PCL's VoxelGrid: each voxel's centroid), in
// the voxel grid's order.
std::vector<Eigen::Vector3f> InfoGrid(const Frame& f);
// The same correspondences from A's grid, InfoGrid(a), made once for all of A's samples.
std::vector<Eigen::Vector3d> GroundTruthCorrespondences(const std::vector<Eigen::Vector3f>& a_grid, const Frame& sample,
                                                        const Eigen::Matrix4d& T_gt, std::uint64_t seed);

}  // namespace mdreg
