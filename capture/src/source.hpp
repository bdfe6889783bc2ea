// Frame sources of mdreg-capture: one small pull interface over the replay, freenect and openni2
// backends. Every source yields co-registered 640x480 frames (depth registered to colour) with
// the timestamps of both images.
#pragma once
#include <cstdint>
#include <memory>
#include <string>

#include "mdreg/frame.hpp"
#include "mdreg/metadata.hpp"
#include "mdreg/pcd_io.hpp"

namespace mdreg {

// The PCD encoding of every capture command (pair, record, daemon) unless --format says otherwise.
inline constexpr PcdFormat kCaptureFormat = PcdFormat::kBinaryCompressed;
const char* PcdFormatName(PcdFormat format);  // the inverse of mdreg::ParsePcdFormat

struct SourceFrame {
  Frame frame;                          // xyz in metres (NaN invalid), rgb; colour intrinsics
  std::uint64_t index = 0;              // frame index within the source (0-based)
  std::int64_t depth_timestamp_us = 0;  // device clock of the depth image
  std::int64_t color_timestamp_us = 0;  // device clock of the colour image
  std::int64_t host_time_us = 0;        // host wall clock when the frame was complete
};

struct SourceOptions {
  std::string backend = "replay";  // replay | freenect | openni2
  std::string uri;                 // replay: directory; openni2: device URI or .oni file; freenect: index
  double replay_fps = 30.0;        // replay: Hz, 0 = as fast as possible; .oni: 0 = frame by frame
  bool loop = false;               // replay and .oni: start over at the end of the input

  void Check() const;  // throws mdreg::Error naming the bad field
  Json ToJson() const;
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // Blocks until the next frame. Returns false at the end of the input (replay, fakenect, .oni).
  // Throws mdreg::Error when the device fails.
  virtual bool Next(SourceFrame* out) = 0;
  // Backend, uri, device identity, intrinsics, depth unit, registration mode (for meta.json).
  virtual Json Describe() const = 0;
  // Whether the source may be kept waiting between frames without losing any (a replay directory,
  // an .oni); a live sensor cannot.
  virtual bool CanWait() const { return false; }
};

// Throws mdreg::Error("<backend>: no device found ...") when there is nothing to open.
std::unique_ptr<FrameSource> OpenSource(const SourceOptions& options);

std::unique_ptr<FrameSource> OpenReplaySource(const SourceOptions& options);
std::unique_ptr<FrameSource> OpenFreenectSource(const SourceOptions& options);
std::unique_ptr<FrameSource> OpenOpenni2Source(const SourceOptions& options);

std::int64_t HostTimeUs();  // wall clock, microseconds since the epoch

// openni2 only: records `frames` frames of both streams of the device with openni::Recorder into
// an .oni file (atomically). Returns the device description plus frames (in the file),
// frames_grabbed and path.
Json RecordOni(const SourceOptions& options, const std::string& path, int frames);

}  // namespace mdreg
