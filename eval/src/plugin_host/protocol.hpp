// The conversation between mdreg and a plugin worker (a child process that runs one plugin's
// descriptors, eval/PLUGINS.md "What a failing plugin costs"). One stream socket, fd 3 in the
// worker. Every message is a frame: an 8-byte little-endian length, then the message as CBOR
// (nlohmann::json's encoder; arrays travel as CBOR byte strings, bit for bit).
//   worker -> mdreg, once at start: {"ok": true, "descriptors": [{"name", "modality": "2D"|"3D"}]}
//                                    or {"ok": false, "error": "..."}
//   mdreg -> worker, per call: {"op": "2d"|"3d", "index": i, the Image2D or Cloud3D's fields}
//   worker -> mdreg, per call: {"ok": true, the Features2DOut or Descriptors3DOut's fields}
//                              or {"ok": false, "error": the exception's message}
// Depends on the descriptor interface and nlohmann::json only: the worker links nothing else.
#pragma once
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "mdreg/descriptor.hpp"

namespace mdreg::plugin {

using Message = nlohmann::json;

inline constexpr int kWorkerFd = 3;  // the worker's end of the socket
// A frame larger than this is refused (a plugin cannot make mdreg allocate without bound).
inline constexpr std::uint64_t kMaxFrameBytes = std::uint64_t{1} << 31;

std::vector<std::uint8_t> EncodeFrame(const Message& m);
// The body's length from a frame's 8-byte header; throws for a frame above kMaxFrameBytes.
std::uint64_t FrameLength(const std::uint8_t header[8]);
Message DecodeBody(const std::vector<std::uint8_t>& body);

// Requests and results as messages, and back. Decoding checks sizes and throws std::runtime_error.
Message EncodeRequest(int index, const Image2D& image);
Message EncodeRequest(int index, const Cloud3D& cloud);
Message EncodeResult(const Features2DOut& out);
Message EncodeResult(const Descriptors3DOut& out);
Features2DOut DecodeFeatures2D(const Message& m);
Descriptors3DOut DecodeDescriptors3D(const Message& m);

// A request's arrays, owned, and the Image2D / Cloud3D view of them.
struct Request2D {
  std::vector<std::uint8_t> rgb, mask;
  Image2D view;
};
struct Request3D {
  std::vector<std::uint8_t> frame_rgb, rgb;
  std::vector<float> frame_xyz, xyz, normals;
  std::vector<int> keypoint_indices;
  Cloud3D view;
};
Request2D DecodeRequest2D(const Message& m);
Request3D DecodeRequest3D(const Message& m);

// The worker's side: descriptors by index, as announced in the hello.
struct Served {
  std::string name;
  std::shared_ptr<const Descriptor2D> d2;  // one of the two
  std::shared_ptr<const Descriptor3D> d3;
};
// Announces `served` on fd, then answers requests until mdreg closes its end; returns the exit code.
// A thread watches the socket meanwhile: should mdreg go away while a call runs (killed, or
// ended), the worker exits at once instead of outliving it.
int Serve(int fd, const std::vector<Served>& served);
// Announces that the worker cannot serve (the plugin did not load), then returns 1.
int ServeError(int fd, const std::string& error);

}  // namespace mdreg::plugin
