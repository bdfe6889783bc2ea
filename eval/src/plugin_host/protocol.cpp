#include "plugin_host/protocol.hpp"

#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <thread>
#include <type_traits>

namespace mdreg::plugin {

namespace {

using Bytes = std::vector<std::uint8_t>;

template <class T>
Message Blob(const T* data, std::size_t count) {
  static_assert(std::is_trivially_copyable_v<T>);
  Bytes b(count * sizeof(T));
  if (count) std::memcpy(b.data(), data, b.size());
  return Message::binary(std::move(b));
}

template <class T>
std::vector<T> Unblob(const Message& m, const char* key) {
  static_assert(std::is_trivially_copyable_v<T>);
  if (!m.contains(key) || !m.at(key).is_binary()) throw std::runtime_error(std::string("message has no array ") + key);
  const Bytes& b = m.at(key).get_binary();
  if (b.size() % sizeof(T) != 0)
    throw std::runtime_error(std::string("array ") + key + " holds " + std::to_string(b.size()) +
                             " bytes, not a multiple of " + std::to_string(sizeof(T)));
  std::vector<T> out(b.size() / sizeof(T));
  if (!out.empty()) std::memcpy(out.data(), b.data(), b.size());
  return out;
}

void Need(std::size_t have, std::size_t want, const char* what) {
  if (have != want)
    throw std::runtime_error(std::string(what) + ": " + std::to_string(have) + " values, expected " +
                             std::to_string(want));
}

// Blocking I/O on the worker's socket (mdreg's side waits with deadlines, supervisor.cpp).
void WriteAll(int fd, const Bytes& bytes) {
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::send(fd, bytes.data() + done, bytes.size() - done, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw std::runtime_error(std::string("write: ") + std::strerror(errno));
    done += static_cast<std::size_t>(n);
  }
}
// false at end of stream before the first byte.
bool ReadAll(int fd, std::uint8_t* data, std::size_t size) {
  std::size_t done = 0;
  while (done < size) {
    const ssize_t n = ::read(fd, data + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n == 0 && done == 0) return false;
    if (n <= 0) throw std::runtime_error("read: connection closed mid-frame");
    done += static_cast<std::size_t>(n);
  }
  return true;
}
void Send(int fd, const Message& m) { WriteAll(fd, EncodeFrame(m)); }
bool Receive(int fd, Message* m) {
  std::uint8_t header[8];
  if (!ReadAll(fd, header, 8)) return false;
  Bytes body(FrameLength(header));
  if (!body.empty() && !ReadAll(fd, body.data(), body.size())) throw std::runtime_error("read: empty frame body");
  *m = DecodeBody(body);
  return true;
}

}  // namespace

std::vector<std::uint8_t> EncodeFrame(const Message& m) {
  const Bytes body = Message::to_cbor(m);
  Bytes frame(8 + body.size());
  std::uint64_t n = body.size();
  for (int i = 0; i < 8; ++i) frame[i] = static_cast<std::uint8_t>(n >> (8 * i));
  std::memcpy(frame.data() + 8, body.data(), body.size());
  return frame;
}

std::uint64_t FrameLength(const std::uint8_t header[8]) {
  std::uint64_t n = 0;
  for (int i = 0; i < 8; ++i) n |= static_cast<std::uint64_t>(header[i]) << (8 * i);
  if (n > kMaxFrameBytes)
    throw std::runtime_error("a message of " + std::to_string(n) + " bytes (at most " + std::to_string(kMaxFrameBytes) +
                             ")");
  return n;
}

Message DecodeBody(const std::vector<std::uint8_t>& body) {
  try {
    return Message::from_cbor(body);
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(std::string("a malformed message: ") + e.what());
  }
}

Message EncodeRequest(int index, const Image2D& image) {
  const std::size_t pixels = static_cast<std::size_t>(image.width) * image.height;
  Message m = {{"op", "2d"}, {"index", index}, {"width", image.width}, {"height", image.height}};
  m["rgb"] = Blob(image.rgb, 3 * pixels);
  m["mask"] = image.mask ? Blob(image.mask, pixels) : Message(nullptr);
  return m;
}

Message EncodeRequest(int index, const Cloud3D& c) {
  const std::size_t pixels = static_cast<std::size_t>(c.width) * c.height;
  Message m = {{"op", "3d"},
               {"index", index},
               {"width", c.width},
               {"height", c.height},
               {"points", c.points},
               {"keypoints", c.keypoints},
               {"leaf_size_m", c.leaf_size_m},
               {"normal_radius_m", c.normal_radius_m},
               {"descriptor_radius_m", c.descriptor_radius_m}};
  m["frame_xyz"] = Blob(c.frame_xyz, 3 * pixels);
  m["frame_rgb"] = Blob(c.frame_rgb, 3 * pixels);
  m["xyz"] = Blob(c.xyz, 3 * c.points);
  m["normals"] = Blob(c.normals, 3 * c.points);
  m["rgb"] = Blob(c.rgb, 3 * c.points);
  m["keypoint_indices"] = Blob(c.keypoint_indices, c.keypoints);
  return m;
}

Request2D DecodeRequest2D(const Message& m) {
  Request2D r;
  r.view.width = m.at("width").get<int>();
  r.view.height = m.at("height").get<int>();
  const std::size_t pixels = static_cast<std::size_t>(r.view.width) * r.view.height;
  r.rgb = Unblob<std::uint8_t>(m, "rgb");
  Need(r.rgb.size(), 3 * pixels, "rgb");
  r.view.rgb = r.rgb.data();
  if (!m.at("mask").is_null()) {
    r.mask = Unblob<std::uint8_t>(m, "mask");
    Need(r.mask.size(), pixels, "mask");
    r.view.mask = r.mask.data();
  }
  return r;
}

Request3D DecodeRequest3D(const Message& m) {
  Request3D r;
  Cloud3D& c = r.view;
  c.width = m.at("width").get<int>();
  c.height = m.at("height").get<int>();
  c.points = m.at("points").get<std::size_t>();
  c.keypoints = m.at("keypoints").get<std::size_t>();
  c.leaf_size_m = m.at("leaf_size_m").get<double>();
  c.normal_radius_m = m.at("normal_radius_m").get<double>();
  c.descriptor_radius_m = m.at("descriptor_radius_m").get<double>();
  const std::size_t pixels = static_cast<std::size_t>(c.width) * c.height;
  r.frame_xyz = Unblob<float>(m, "frame_xyz");
  r.frame_rgb = Unblob<std::uint8_t>(m, "frame_rgb");
  r.xyz = Unblob<float>(m, "xyz");
  r.normals = Unblob<float>(m, "normals");
  r.rgb = Unblob<std::uint8_t>(m, "rgb");
  r.keypoint_indices = Unblob<int>(m, "keypoint_indices");
  Need(r.frame_xyz.size(), 3 * pixels, "frame_xyz");
  Need(r.frame_rgb.size(), 3 * pixels, "frame_rgb");
  Need(r.xyz.size(), 3 * c.points, "xyz");
  Need(r.normals.size(), 3 * c.points, "normals");
  Need(r.rgb.size(), 3 * c.points, "rgb");
  Need(r.keypoint_indices.size(), c.keypoints, "keypoint_indices");
  c.frame_xyz = r.frame_xyz.data();
  c.frame_rgb = r.frame_rgb.data();
  c.xyz = r.xyz.data();
  c.normals = r.normals.data();
  c.rgb = r.rgb.data();
  c.keypoint_indices = r.keypoint_indices.data();
  return r;
}

Message EncodeResult(const Features2DOut& out) {
  Message m = {{"ok", true}, {"norm", out.norm == DescriptorNorm::kL2 ? "l2" : "hamming"}, {"dims", out.dims}};
  m["keypoints"] = Blob(out.keypoints.data(), out.keypoints.size());
  m["f32"] = Blob(out.f32.data(), out.f32.size());
  m["u8"] = Blob(out.u8.data(), out.u8.size());
  return m;
}

Message EncodeResult(const Descriptors3DOut& out) {
  Message m = {{"ok", true}, {"dims", out.dims}};
  m["data"] = Blob(out.data.data(), out.data.size());
  return m;
}

Features2DOut DecodeFeatures2D(const Message& m) {
  Features2DOut out;
  out.norm = m.at("norm").get<std::string>() == "l2" ? DescriptorNorm::kL2 : DescriptorNorm::kHamming;
  out.dims = m.at("dims").get<int>();
  out.keypoints = Unblob<Keypoint2D>(m, "keypoints");
  out.f32 = Unblob<float>(m, "f32");
  out.u8 = Unblob<std::uint8_t>(m, "u8");
  return out;  // sizes against dims: checked by mdreg as for any descriptor (features2d.cpp)
}

Descriptors3DOut DecodeDescriptors3D(const Message& m) {
  Descriptors3DOut out;
  out.dims = m.at("dims").get<int>();
  out.data = Unblob<float>(m, "data");
  return out;
}

int Serve(int fd, const std::vector<Served>& served) {
  // The watchdog: poll with no events wakes only when mdreg's end is closed (POLLHUP). The
  // process then ends at once, even inside a plugin's Compute that never returns.
  std::thread([fd] {
    pollfd p{fd, 0, 0};
    while (::poll(&p, 1, -1) < 0 && errno == EINTR) {
    }
    ::_exit(0);
  }).detach();
  Message hello = {{"ok", true}, {"descriptors", Message::array()}};
  for (const Served& s : served) hello["descriptors"].push_back({{"name", s.name}, {"modality", s.d2 ? "2D" : "3D"}});
  try {
    Send(fd, hello);
    Message request;
    while (Receive(fd, &request)) {
      Message reply;
      try {
        const int index = request.at("index").get<int>();
        if (index < 0 || index >= static_cast<int>(served.size()))
          throw std::runtime_error("no descriptor " + std::to_string(index));
        const Served& s = served[index];
        if (request.at("op") == "2d" && s.d2) {
          const Request2D r = DecodeRequest2D(request);
          reply = EncodeResult(s.d2->Compute(r.view));
        } else if (request.at("op") == "3d" && s.d3) {
          const Request3D r = DecodeRequest3D(request);
          reply = EncodeResult(s.d3->Compute(r.view));
        } else {
          throw std::runtime_error("request of the wrong modality for " + s.name);
        }
      } catch (const std::exception& e) {
        reply = {{"ok", false}, {"error", e.what()}};
      }
      Send(fd, reply);
    }
  } catch (const std::exception&) {
    return 1;  // mdreg went away mid-message: nobody is left to tell
  }
  return 0;
}

int ServeError(int fd, const std::string& error) {
  try {
    Send(fd, {{"ok", false}, {"error", error}});
  } catch (const std::exception&) {
  }
  return 1;
}

}  // namespace mdreg::plugin
