// The descriptor interface: what a 2D or 3D descriptor is given and what it returns. Every
// built-in descriptor (SIFT, SURF, ORB, BRISK, FPFH, SHOT352, SHOT1344) implements it, and so does
// a plugin (eval/PLUGINS.md). mdreg does the rest the same way for all of them: masking and a
// canonical keypoint order, matching (best-K, cross-check, ratio), the modality's RANSAC, scoring
// and the votes of MDv and MDv+.
//
// This header is self-contained (the C++ standard library only), so that a plugin can be built
// against it alone. Any change to a type here bumps kDescriptorApiVersion.
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace mdreg {

inline constexpr int kDescriptorApiVersion = 2;

// ---- 2D: an RGB image in, keypoints and descriptors out ----

struct Image2D {
  int width = 0, height = 0;
  const std::uint8_t* rgb = nullptr;  // height x width x 3, row-major, R G B
  // height x width, non-zero where the image has data (eroded by features2d.mask_erode_px);
  // nullptr: every pixel has data. Keypoints outside it are dropped by mdreg.
  const std::uint8_t* mask = nullptr;
};

struct Keypoint2D {
  float x = 0, y = 0;  // pixels: x = column, y = row, centre of the top-left pixel at (0, 0)
  // Optional attributes (OpenCV's cv::KeyPoint meaning); only used to order keypoints canonically.
  float size = 0, angle = -1, response = 0;
  int octave = 0, class_id = -1;
};

enum class DescriptorNorm { kL2, kHamming };

struct Features2DOut {
  std::vector<Keypoint2D> keypoints;
  DescriptorNorm norm = DescriptorNorm::kL2;
  int dims = 0;                  // floats per row (L2) or bytes per row (Hamming, packed bits)
  std::vector<float> f32;        // L2: keypoints.size() x dims, row-major
  std::vector<std::uint8_t> u8;  // Hamming: keypoints.size() x dims, row-major
};

// Compute may be called concurrently from several threads on one object, and must be
// deterministic: the same image gives the same bits. Throw std::exception on failure: the
// measure's row is then "failed" with the exception's message as the reason.
class Descriptor2D {
 public:
  virtual ~Descriptor2D() = default;
  virtual Features2DOut Compute(const Image2D& image) const = 0;
};

// ---- 3D: mdreg's prepared cloud and keypoints in, one descriptor per keypoint out ----

struct Cloud3D {
  // The organized input frame: height x width x 3 each; xyz in metres, NaN where invalid.
  int width = 0, height = 0;
  const float* frame_xyz = nullptr;
  const std::uint8_t* frame_rgb = nullptr;
  // mdreg's prepared cloud: the valid points after the voxel grid, each with a normal oriented
  // towards the camera. points x 3 each.
  std::size_t points = 0;
  const float* xyz = nullptr;
  const float* normals = nullptr;
  const std::uint8_t* rgb = nullptr;
  // The keypoints: indices into the prepared cloud (positions: xyz[3 * index]).
  std::size_t keypoints = 0;
  const int* keypoint_indices = nullptr;
  // The scene's parameters in effect (metres): voxel leaf, normal radius, descriptor support
  // radius (SHOT's; FPFH's radius is a factor of it, from its own options section).
  double leaf_size_m = 0, normal_radius_m = 0, descriptor_radius_m = 0;
};

struct Descriptors3DOut {
  int dims = 0;
  // keypoints x dims, row-major, L2-matched; a row holding any NaN means "no descriptor here".
  std::vector<float> data;
};

// As Descriptor2D: thread-safe, deterministic, throws on failure.
class Descriptor3D {
 public:
  virtual ~Descriptor3D() = default;
  virtual Descriptors3DOut Compute(const Cloud3D& cloud) const = 0;
};

// ---- plugins ----

// What a plugin's registration function is handed. Names: letters, digits, '_', '-', '+', '.',
// not all digits, unique among all measures.
class DescriptorRegistrar {
 public:
  virtual ~DescriptorRegistrar() = default;
  virtual void Add2D(const std::string& name, std::shared_ptr<const Descriptor2D> descriptor) = 0;
  virtual void Add3D(const std::string& name, std::shared_ptr<const Descriptor3D> descriptor) = 0;
};

}  // namespace mdreg

// A plugin defines its registration with this macro, once per shared library:
//   MDREG_DESCRIPTOR_PLUGIN(registrar) { registrar.Add2D("AKAZE", std::make_shared<Akaze>()); }
// It exports the interface version the plugin was built against; mdreg refuses another version.
#define MDREG_DESCRIPTOR_PLUGIN(registrar)                                                                             \
  extern "C" __attribute__((visibility("default"))) int mdreg_descriptor_api_version() {                               \
    return ::mdreg::kDescriptorApiVersion;                                                                             \
  }                                                                                                                    \
  static void mdreg_descriptor_plugin_body(::mdreg::DescriptorRegistrar&);                                             \
  extern "C" __attribute__((visibility("default"))) void mdreg_register_descriptors(::mdreg::DescriptorRegistrar* r) { \
    mdreg_descriptor_plugin_body(*r);                                                                                  \
  }                                                                                                                    \
  static void mdreg_descriptor_plugin_body(::mdreg::DescriptorRegistrar& registrar)
