// Kinect v1 raw-depth model shared by the freenect backend and tools/make-fakenect-dump.
#pragma once
#include <cstdint>
#include <vector>

#include "mdreg/frame.hpp"

namespace mdreg {

// 11-bit raw disparity <-> metric depth, z = 1 / (a raw + b) (the widely used Kinect v1 fit,
// valid for raw in [0, 1084); 2047 is the sensor's "no reading").
struct KinectDisparityModel {
  double a_per_raw = -0.0030711016;  // 1/m per raw unit
  double b_per_m = 3.3309495161;     // 1/m
  std::uint16_t invalid_raw = 2047;
  double max_depth_m = 10.0;  // beyond this the fit is meaningless (raw ~1052): treated as invalid

  double DepthM(std::uint16_t raw) const;  // NaN for invalid or out-of-model values
  std::uint16_t Raw(double z_m) const;     // nearest raw value; invalid_raw when not representable
  double StepM(double z_m) const;          // depth change of one raw unit at z (quantisation)
};

// Default Kinect v1 calibration used when no device calibration is available: IR (depth) camera
// intrinsics and the depth-to-colour rigid offset (rotation taken as identity).
struct KinectDefaultRegistration {
  Intrinsics depth{580.0, 580.0, 314.5, 252.5};  // px, 640x480 depth image (offset by the 4 px shift)
  Intrinsics color;                              // px: the Kinect v1 colour default of mdreg::Intrinsics (frame.hpp)
  double t_color_from_depth_m[3] = {-0.025, 0.0, 0.0};  // colour camera 2.5 cm from the IR camera
};

// Organized frame from a depth image in metres (NaN invalid) already registered to colour:
// back-projection with `intrinsics`. rgb (640x480x3) is copied.
Frame FrameFromRegisteredDepth(int width, int height, const std::vector<float>& z_m, const std::uint8_t* rgb,
                               const Intrinsics& intrinsics);

// Organized colour-registered frame from an unregistered depth image (IR camera, metres):
// back-project with the IR intrinsics, move by the default offset, project into colour with a
// nearest-surface z-buffer.
Frame FrameFromDepthWithDefaultRegistration(int width, int height, const std::vector<float>& z_m,
                                            const std::uint8_t* rgb, const KinectDefaultRegistration& registration);

}  // namespace mdreg
