#include "source.hpp"

#include <chrono>

#include "mdreg/error.hpp"

namespace mdreg {

const char* PcdFormatName(PcdFormat format) {
  switch (format) {
    case PcdFormat::kBinaryCompressed:
      return "binary_compressed";
    case PcdFormat::kBinary:
      return "binary";
    case PcdFormat::kAscii:
      return "ascii";
  }
  throw Error("PCD format " + std::to_string(static_cast<int>(format)) + " has no name");
}

void SourceOptions::Check() const {
  if (backend != "replay" && backend != "freenect" && backend != "openni2")
    throw Error("capture option backend: '" + backend + "' is not one of replay, freenect, openni2");
  if (!(replay_fps >= 0 && replay_fps <= 10000))
    throw Error("capture option replay_fps: " + std::to_string(replay_fps) + " is outside [0, 10000] Hz");
}

Json SourceOptions::ToJson() const {
  return {{"backend", backend}, {"uri", uri}, {"replay_fps", replay_fps}, {"loop", loop}};
}

std::unique_ptr<FrameSource> OpenSource(const SourceOptions& options) {
  options.Check();
  if (options.backend == "replay") return OpenReplaySource(options);
  if (options.backend == "freenect") return OpenFreenectSource(options);
  return OpenOpenni2Source(options);
}

std::int64_t HostTimeUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace mdreg
