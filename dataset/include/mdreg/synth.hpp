// A synthetic textured scene (planes and boxes) rendered as an organized Kinect-like pair.
#pragma once
#include <cstdint>

#include "mdreg/frame.hpp"
#include "mdreg/metadata.hpp"
#include "mdreg/noise.hpp"

namespace mdreg {

struct SynthOptions {
  int width = 640;
  int height = 480;
  double min_depth_m = 0.8;
  double max_depth_m = 3.0;
  int boxes = 4;
  double invalid_fraction = 0.03;  // area of invalid-depth blobs (no return)
  std::uint64_t random_seed = 1;
  void Check() const;
  Json ToJson() const;
};

struct SynthPair {
  Frame a, b;
  Json meta;
};

// A is the noisy render of the scene, B an independent noisy render of the same static scene.
SynthPair SynthesizeScene(const SynthOptions& options, const KinectNoiseOptions& noise = {});

}  // namespace mdreg
