// One scene of mdreg-capture: snapshots A and B (each optionally the per-pixel median of N
// frames), the temporal noise between them, and the atomic write of DIR/NAME/{A.pcd,B.pcd,meta.json}.
#pragma once
#include <string>
#include <vector>

#include "mdreg/pcd_io.hpp"
#include "source.hpp"

namespace mdreg {

struct Snapshot {
  Frame frame;
  std::vector<SourceFrame> sources;  // the frames it was made of (their buffers emptied)
  double valid_fraction = 0;
};

struct PairOptions {
  std::string scene;  // plain name (CheckSceneName)
  int gap_ms = 500;   // ms between the last frame of A and the first of B
  int average = 1;    // frames per snapshot (per-pixel median when > 1)
  PcdFormat format = kCaptureFormat;
  double noise_band_m = 0.5;  // depth band width of the temporal-noise table

  void Check() const;
  Json ToJson() const;
};

// Scene names are plain names (mdreg::CheckPlainName): rejects "", ".", "..", "/", absolute
// paths, NUL and control characters, and names over 128 bytes. Throws mdreg::Error.
void CheckSceneName(const std::string& name);

// Per-pixel median of z over the frames valid there (a pixel needs more than half of the frames
// valid), x and y follow z along the pixel ray; per-channel median colour.
Frame MedianFrame(const std::vector<const Frame*>& frames);

Snapshot MakeSnapshot(std::vector<SourceFrame> frames);

// Median and 90th percentile of |z_A - z_B| per depth band (by z_A) over pixels valid in both.
Json TemporalNoise(const Frame& a, const Frame& b, double band_m);

// The meta.json document of a pair (capture/META.md).
// The fields every meta.json starts with (capture/META.md): schema, version, kind ("pair" or
// "record"), scene, intrinsics and the source's identity, and the source description itself.
Json CaptureMetaHeader(const Json& source, const std::string& kind, const std::string& scene);
Json PairMeta(const Json& source_description, const PairOptions& options, const Snapshot& a, const Snapshot& b,
              const Json& config);

// Writes A.pcd, B.pcd and meta.json into a hidden temporary directory beside DIR/NAME, fsyncs
// them and renames the directory into place (never over an existing scene). Returns DIR/NAME.
std::string WriteScene(const std::string& out_dir, const std::string& scene, const Frame& a, const Frame& b, Json meta,
                       PcdFormat format);

// Reads frames from the source and writes one scene. Throws mdreg::Error.
std::string CapturePair(FrameSource& source, const std::string& out_dir, const PairOptions& options,
                        const Json& config);

std::string HostName();
void CheckOutputDir(const std::string& out_dir);  // exists (created if missing) and writable

}  // namespace mdreg
