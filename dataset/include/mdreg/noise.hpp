// Kinect v1 noise synthesis: makes a B snapshot from A for single-frame sources.
#pragma once
#include <cstdint>

#include "mdreg/frame.hpp"
#include "mdreg/metadata.hpp"

namespace mdreg {

struct KinectNoiseOptions {
  // Axial noise, Nguyen et al. 2012: sigma(z) = a + b (z - c)^2 metres.
  double axial_a_m = 0.0012;
  double axial_b_per_m = 0.0019;
  double axial_c_m = 0.4;
  double quantisation_m = 0.001;       // depth unit of the registered depth stream
  double dropout_random = 0.02;        // fraction of valid pixels lost at random
  double discontinuity_jump_m = 0.03;  // a neighbour this much nearer/farther (x z/1 m) is an edge
  double dropout_at_edge = 0.5;        // probability of losing an edge pixel
  double rgb_read_sigma = 2.0;         // 8-bit levels
  double rgb_shot_gain = 0.25;         // shot variance = gain * level
  std::uint64_t random_seed = 1;

  void Check() const;
  Json ToJson() const;
  double SigmaZ(double z_m) const { return axial_a_m + axial_b_per_m * (z_m - axial_c_m) * (z_m - axial_c_m); }
};

// sigma_z of the default model, metres: what the depth-adaptive ICP and 3D features scale by.
inline double KinectSigmaZ(double z_m) { return KinectNoiseOptions{}.SigmaZ(z_m); }

struct NoiseReport {
  std::size_t valid_a = 0, valid_b = 0, dropped_random = 0, dropped_edge = 0;
  double depth_error_rms_m = 0, rgb_error_rms = 0;
  Json ToJson() const;
};

// B keeps A's pixel rays: z is perturbed and quantised, x and y follow z along the ray.
Frame SynthesizeKinectB(const Frame& a, const KinectNoiseOptions& options, NoiseReport* report = nullptr);

}  // namespace mdreg
