// Motion conventions, in one place.
//  - A sample is scene B rotated by angle_deg about the optical axis (camera z) through the
//    principal point. Positive angles turn +x towards +y (clockwise as the image is shown, since
//    y points down).
//  - T_sample_from_a maps A's camera coordinates to the sample's; H_sample_from_a maps A pixels
//    to sample pixels: H = K Rz K^-1. Both describe the same motion.
//  - Angles read back: atan2(H10, H00) of a normalised H (exact when fx == fy), atan2(R10, R00).
//  - Angular errors are signed differences wrapped to (-180, 180].
#pragma once
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "mdreg/frame.hpp"

namespace mdreg {

Eigen::Matrix4d RotationAboutOpticalAxis(double angle_deg);
Eigen::Matrix3d HomographyFromRotation(const Intrinsics& intrinsics, double angle_deg);
// Homography induced by a rotation-only motion R: K R K^-1 (used for 2D reference of 3D GT).
Eigen::Matrix3d HomographyFromRigid(const Intrinsics& intrinsics, const Eigen::Matrix4d& T);
double AngleFromHomographyDeg(const Eigen::Matrix3d& H);
double AngleFromRigidDeg(const Eigen::Matrix4d& T);
// The angle of the full rotation of T (axis-angle magnitude), degrees.
double RotationMagnitudeDeg(const Eigen::Matrix4d& T);
double WrapDeg(double angle_deg);  // to (-180, 180]

// Rotates B about the optical axis. RGB is resampled bilinearly; each valid output pixel holds
// exactly Rz * p of the source point p nearest to the inverse-mapped position, so 3D ground truth
// is exact and the cloud stays organized (invalid where nothing lands).
// image_mask (optional): 1 where the rotated image has data, 0 where it fell outside the source.
Frame RotateFrame(const Frame& frame, double angle_deg, std::vector<std::uint8_t>* image_mask = nullptr);

}  // namespace mdreg
