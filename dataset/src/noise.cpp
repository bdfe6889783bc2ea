#include "mdreg/noise.hpp"

#include <algorithm>
#include <cmath>
#include <random>

#include "mdreg/error.hpp"

namespace mdreg {

void KinectNoiseOptions::Check() const {
  auto nonneg = [](double v, const char* name) {
    if (!(std::isfinite(v) && v >= 0)) throw Error(std::string("noise option ") + name + " must be >= 0");
  };
  nonneg(axial_a_m, "axial_a_m");
  nonneg(axial_b_per_m, "axial_b_per_m");
  nonneg(quantisation_m, "quantisation_m");
  nonneg(discontinuity_jump_m, "discontinuity_jump_m");
  nonneg(rgb_read_sigma, "rgb_read_sigma");
  nonneg(rgb_shot_gain, "rgb_shot_gain");
  if (!(dropout_random >= 0 && dropout_random <= 1)) throw Error("noise option dropout_random must be in [0, 1]");
  if (!(dropout_at_edge >= 0 && dropout_at_edge <= 1)) throw Error("noise option dropout_at_edge must be in [0, 1]");
}

Json KinectNoiseOptions::ToJson() const {
  return Json{{"model", "kinect_v1_axial"},
              {"formula", "sigma_z(z) = a + b (z - c)^2 metres (Nguyen et al. 2012)"},
              {"axial_a_m", axial_a_m},
              {"axial_b_per_m", axial_b_per_m},
              {"axial_c_m", axial_c_m},
              {"quantisation_m", quantisation_m},
              {"dropout_random", dropout_random},
              {"discontinuity_jump_m", discontinuity_jump_m},
              {"dropout_at_edge", dropout_at_edge},
              {"rgb_read_sigma", rgb_read_sigma},
              {"rgb_shot_gain", rgb_shot_gain},
              {"random_seed", random_seed}};
}

Json NoiseReport::ToJson() const {
  return Json{{"valid_a", valid_a},
              {"valid_b", valid_b},
              {"dropped_random", dropped_random},
              {"dropped_edge", dropped_edge},
              {"depth_error_rms_m", depth_error_rms_m},
              {"rgb_error_rms", rgb_error_rms}};
}

Frame SynthesizeKinectB(const Frame& a, const KinectNoiseOptions& o, NoiseReport* report) {
  o.Check();
  a.Check("SynthesizeKinectB input");
  Frame b = a;
  std::mt19937_64 rng(o.random_seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  NoiseReport r;
  double depth_sq = 0, rgb_sq = 0;
  std::size_t depth_n = 0;
  const int w = a.width, h = a.height;
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const std::size_t i = a.Index(u, v);
      // Image noise everywhere: read noise plus signal-dependent shot noise.
      for (int c = 0; c < 3; ++c) {
        const double level = a.rgb[3 * i + c];
        const double sigma = std::sqrt(o.rgb_read_sigma * o.rgb_read_sigma + o.rgb_shot_gain * level);
        const double value = std::clamp(std::round(level + sigma * gauss(rng)), 0.0, 255.0);
        b.rgb[3 * i + c] = static_cast<std::uint8_t>(value);
        rgb_sq += (value - level) * (value - level);
      }
      // Draw the depth randoms for every pixel so that the stream does not depend on validity.
      const double n_z = gauss(rng), p_random = uniform(rng), p_edge = uniform(rng);
      if (!a.IsValid(i)) continue;
      ++r.valid_a;
      const float* p = a.Point(u, v);
      const double z = p[2];
      bool edge = false;
      const int du[] = {1, -1, 0, 0}, dv[] = {0, 0, 1, -1};
      for (int k = 0; k < 4 && !edge; ++k) {
        const int nu = u + du[k], nv = v + dv[k];
        if (nu < 0 || nv < 0 || nu >= w || nv >= h) continue;
        const std::size_t j = a.Index(nu, nv);
        edge = !a.IsValid(j) || std::abs(a.xyz[3 * j + 2] - z) > o.discontinuity_jump_m * z;
      }
      float* q = b.Point(u, v);
      if (p_random < o.dropout_random || (edge && p_edge < o.dropout_at_edge)) {
        (p_random < o.dropout_random ? r.dropped_random : r.dropped_edge)++;
        q[0] = q[1] = q[2] = kInvalidDepth;
        continue;
      }
      double z_b = z + o.SigmaZ(z) * n_z;
      if (o.quantisation_m > 0) z_b = std::round(z_b / o.quantisation_m) * o.quantisation_m;
      if (z_b <= 0) {
        q[0] = q[1] = q[2] = kInvalidDepth;
        continue;
      }
      const double scale = z_b / z;  // stay on the pixel's ray
      q[0] = static_cast<float>(p[0] * scale);
      q[1] = static_cast<float>(p[1] * scale);
      q[2] = static_cast<float>(z_b);
      depth_sq += (z_b - z) * (z_b - z);
      ++depth_n;
    }
  }
  r.valid_b = depth_n;
  r.depth_error_rms_m = depth_n ? std::sqrt(depth_sq / depth_n) : 0;
  r.rgb_error_rms = std::sqrt(rgb_sq / (3.0 * a.Pixels()));
  if (report) *report = r;
  return b;
}

}  // namespace mdreg
