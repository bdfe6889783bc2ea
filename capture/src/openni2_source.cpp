// openni2 backend: any OpenNI2 device (or an .oni file through OpenNI2's own file driver), depth
// registered to colour by the device, depth/colour frame sync on, 640x480 at 30 Hz.
#include <OpenNI.h>

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <mutex>

#include "kinect_model.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "source.hpp"

namespace mdreg {
namespace {

std::string OniError(const std::string& what) {
  return "openni2: " + what + ": " + openni::OpenNI::getExtendedError();
}

Intrinsics FromFov(const openni::VideoStream& s, int width, int height) {
  const double hfov = s.getHorizontalFieldOfView(), vfov = s.getVerticalFieldOfView();
  Intrinsics in;
  if (hfov > 0 && vfov > 0) {
    in.fx = width / (2.0 * std::tan(hfov / 2.0));
    in.fy = height / (2.0 * std::tan(vfov / 2.0));
  }
  in.cx = (width - 1) / 2.0;
  in.cy = (height - 1) / 2.0;
  return in;
}

std::string DeviceProperty(openni::Device& device, int id) {
  char buf[256] = {0};
  int size = sizeof(buf) - 1;
  if (device.getProperty(id, buf, &size) != openni::STATUS_OK) return "";
  return std::string(buf, strnlen(buf, sizeof(buf)));
}

class Openni2Source : public FrameSource {
 public:
  explicit Openni2Source(const SourceOptions& options) : options_(options) {
    if (openni::OpenNI::initialize() != openni::STATUS_OK) throw Error(OniError("initialize failed"));
    initialized_ = true;
    if (options.uri.empty()) {
      openni::Array<openni::DeviceInfo> list;
      openni::OpenNI::enumerateDevices(&list);
      if (list.getSize() == 0) {
        Shutdown();
        throw Error("openni2: no device found (OpenNI2 enumerated 0 devices; give an .oni file with --device)");
      }
    }
    const char* uri = options.uri.empty() ? openni::ANY_DEVICE : options.uri.c_str();
    if (device_.open(uri) != openni::STATUS_OK) {
      std::string e = OniError("no device found (cannot open '" + (options.uri.empty() ? std::string("any") : options.uri) + "')");
      Shutdown();
      throw Error(e);
    }
    const openni::DeviceInfo& info = device_.getDeviceInfo();
    name_ = info.getName();
    vendor_ = info.getVendor();
    device_uri_ = info.getUri();
    serial_ = DeviceProperty(device_, ONI_DEVICE_PROPERTY_SERIAL_NUMBER);
    firmware_ = DeviceProperty(device_, ONI_DEVICE_PROPERTY_FIRMWARE_VERSION);
    is_file_ = device_.isFile();
    if (depth_.create(device_, openni::SENSOR_DEPTH) != openni::STATUS_OK ||
        color_.create(device_, openni::SENSOR_COLOR) != openni::STATUS_OK) {
      std::string e = OniError("device has no depth or colour stream");
      Close();
      throw Error(e);
    }
    if (!is_file_) {
      openni::VideoMode dm = depth_.getVideoMode();
      dm.setResolution(640, 480);
      dm.setFps(30);
      dm.setPixelFormat(openni::PIXEL_FORMAT_DEPTH_1_MM);
      depth_.setVideoMode(dm);
      openni::VideoMode cm = color_.getVideoMode();
      cm.setResolution(640, 480);
      cm.setFps(30);
      cm.setPixelFormat(openni::PIXEL_FORMAT_RGB888);
      color_.setVideoMode(cm);
      if (device_.isImageRegistrationModeSupported(openni::IMAGE_REGISTRATION_DEPTH_TO_COLOR) &&
          device_.setImageRegistrationMode(openni::IMAGE_REGISTRATION_DEPTH_TO_COLOR) == openni::STATUS_OK)
        registration_ = "IMAGE_REGISTRATION_DEPTH_TO_COLOR";
      sync_ = device_.setDepthColorSyncEnabled(true) == openni::STATUS_OK;
    } else {
      // Real time, or as fast as possible (speed 0) with --fps 0. Repeat stays on: see Next().
      if (openni::PlaybackControl* pc = device_.getPlaybackControl()) {
        pc->setRepeatEnabled(true);
        pc->setSpeed(options.replay_fps == 0 ? 0.0f : 1.0f);
      }
      if (device_.getImageRegistrationMode() == openni::IMAGE_REGISTRATION_DEPTH_TO_COLOR)
        registration_ = "IMAGE_REGISTRATION_DEPTH_TO_COLOR";
    }
    if (depth_.start() != openni::STATUS_OK || color_.start() != openni::STATUS_OK) {
      std::string e = OniError("cannot start streams");
      Close();
      throw Error(e);
    }
    const auto dm = depth_.getVideoMode();
    const auto cm = color_.getVideoMode();
    if (dm.getPixelFormat() != openni::PIXEL_FORMAT_DEPTH_1_MM && dm.getPixelFormat() != openni::PIXEL_FORMAT_DEPTH_100_UM) {
      Close();
      throw Error("openni2: depth pixel format " + std::to_string(dm.getPixelFormat()) + " is not millimetres");
    }
    depth_unit_m_ = dm.getPixelFormat() == openni::PIXEL_FORMAT_DEPTH_100_UM ? 1e-4 : 1e-3;
    color_intrinsics_ = FromFov(color_, cm.getResolutionX(), cm.getResolutionY());
    depth_intrinsics_ = FromFov(depth_, dm.getResolutionX(), dm.getResolutionY());
  }

  ~Openni2Source() override { Close(); }

  // Records both streams with openni::Recorder into `path` (written to a temporary name, fsynced
  // and renamed) until `frames` depth frames have gone by.
  Json RecordTo(const std::string& path, int frames) {
    const std::string tmp = path + ".tmp-" + std::to_string(::getpid());
    openni::Recorder recorder;
    if (recorder.create(tmp.c_str()) != openni::STATUS_OK) throw Error(OniError("cannot create recording " + tmp));
    if (recorder.attach(depth_, false) != openni::STATUS_OK || recorder.attach(color_, false) != openni::STATUS_OK)
      throw Error(OniError("cannot attach streams to the recorder"));
    if (recorder.start() != openni::STATUS_OK) throw Error(OniError("cannot start the recorder"));
    SourceFrame f;
    int got = 0;
    for (; got < frames; ++got)
      if (!Next(&f)) break;
    recorder.stop();
    recorder.destroy();
    try {
      FsyncPath(tmp);
      std::filesystem::rename(tmp, path);
      FsyncPath(std::filesystem::absolute(path).parent_path().string());
    } catch (...) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      throw;
    }
    Json j = Describe();
    j["frames"] = got;
    j["path"] = path;
    return j;
  }

  bool Next(SourceFrame* out) override {
    openni::VideoStream* streams[] = {&depth_, &color_};
    bool have_depth = false, have_color = false;
    while (!(have_depth && have_color)) {
      int ready = -1;
      const auto rc = openni::OpenNI::waitForAnyStream(streams, 2, &ready, kTimeoutMs);
      if (rc == openni::STATUS_TIME_OUT) {
        if (is_file_) return false;  // a recording without repeat has ended
        throw Error("openni2: device lost (no frame for " + std::to_string(kTimeoutMs) + " ms)");
      }
      if (rc != openni::STATUS_OK) throw Error(OniError("device lost"));
      if (ready == 0) {
        if (depth_.readFrame(&depth_frame_) != openni::STATUS_OK) throw Error(OniError("depth readFrame"));
        have_depth = true;
        // A recording plays with repeat on (frames before our streams started would otherwise be
        // lost for good); the frame index going back is the end of one pass.
        if (is_file_) {
          const int fi = depth_frame_.getFrameIndex();
          if (!options_.loop && fi < last_file_index_) return false;
          last_file_index_ = fi;
        }
      } else if (ready == 1) {
        if (color_.readFrame(&color_frame_) != openni::STATUS_OK) throw Error(OniError("colour readFrame"));
        have_color = true;
      }
    }
    const int w = color_frame_.getWidth(), h = color_frame_.getHeight();
    if (depth_frame_.getWidth() != w || depth_frame_.getHeight() != h)
      throw Error("openni2: depth " + std::to_string(depth_frame_.getWidth()) + "x" +
                  std::to_string(depth_frame_.getHeight()) + " and colour " + std::to_string(w) + "x" +
                  std::to_string(h) + " differ");
    std::vector<float> z(static_cast<std::size_t>(w) * h, kInvalidDepth);
    const auto* d = static_cast<const std::uint16_t*>(depth_frame_.getData());
    const int dstride = depth_frame_.getStrideInBytes() / 2;
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u) {
        const std::uint16_t raw = d[v * dstride + u];
        if (raw > 0) z[static_cast<std::size_t>(v) * w + u] = static_cast<float>(raw * depth_unit_m_);
      }
    std::vector<std::uint8_t> rgb(static_cast<std::size_t>(w) * h * 3);
    const auto* c = static_cast<const std::uint8_t*>(color_frame_.getData());
    for (int v = 0; v < h; ++v)
      std::memcpy(&rgb[static_cast<std::size_t>(v) * w * 3], c + v * color_frame_.getStrideInBytes(), w * 3);
    out->frame = FrameFromRegisteredDepth(w, h, z, rgb.data(), color_intrinsics_);
    out->index = index_++;
    out->depth_timestamp_us = static_cast<std::int64_t>(depth_frame_.getTimestamp());
    out->color_timestamp_us = static_cast<std::int64_t>(color_frame_.getTimestamp());
    out->host_time_us = HostTimeUs();
    return true;
  }

  Json Describe() const override {
    Json j;
    j["backend"] = "openni2";
    j["uri"] = device_uri_;
    j["device"] = {{"name", name_}, {"vendor", vendor_}, {"serial", serial_}, {"firmware", firmware_},
                   {"is_file", is_file_}};
    j["intrinsics"] = IntrinsicsToJson(color_intrinsics_);
    j["color_intrinsics"] = IntrinsicsToJson(color_intrinsics_);
    j["depth_intrinsics"] = IntrinsicsToJson(depth_intrinsics_);
    j["intrinsics_source"] = "stream fields of view, principal point at the image centre";
    j["depth_unit_m"] = depth_unit_m_;
    j["registration"] = registration_;
    j["depth_color_sync"] = sync_;
    j["depth_conversion"] = "none";
    j["timestamps"] = "OpenNI2 frame timestamps, microseconds";
    return j;
  }

 private:
  static constexpr int kTimeoutMs = 2000;

  void Close() {
    depth_frame_.release();
    color_frame_.release();
    depth_.stop();
    color_.stop();
    depth_.destroy();
    color_.destroy();
    if (device_.isValid()) device_.close();
    Shutdown();
  }
  void Shutdown() {
    if (initialized_) openni::OpenNI::shutdown();
    initialized_ = false;
  }

  SourceOptions options_;
  bool initialized_ = false;
  openni::Device device_;
  openni::VideoStream depth_, color_;
  openni::VideoFrameRef depth_frame_, color_frame_;
  std::string name_, vendor_, device_uri_, serial_, firmware_;
  std::string registration_ = "none (device does not support depth-to-colour registration)";
  bool is_file_ = false, sync_ = false;
  int last_file_index_ = -1;  // .oni: depth frame index of the previous frame
  double depth_unit_m_ = 1e-3;
  Intrinsics color_intrinsics_, depth_intrinsics_;
  std::uint64_t index_ = 0;
};

}  // namespace

std::unique_ptr<FrameSource> OpenOpenni2Source(const SourceOptions& options) {
  return std::make_unique<Openni2Source>(options);
}

Json RecordOni(const SourceOptions& options, const std::string& path, int frames) {
  if (frames < 1) throw Error("oni-record option frames: must be >= 1");
  // The source sets up modes, registration and sync exactly as a capture would.
  Openni2Source source(options);
  return source.RecordTo(path, frames);
}

}  // namespace mdreg
