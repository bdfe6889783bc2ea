// openni2 backend: any OpenNI2 device (or an .oni file through OpenNI2's own file driver), depth
// registered to colour by the device, depth/colour frame sync on, 640x480 at 30 Hz.
#include <OpenNI.h>

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <filesystem>
#include <mutex>
#include <thread>
#include <utility>

#include "kinect_model.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "source.hpp"

namespace mdreg {
namespace {

std::string OniError(const std::string& what) { return "openni2: " + what + ": " + openni::OpenNI::getExtendedError(); }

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
      std::string e =
          OniError("no device found (cannot open '" + (options.uri.empty() ? std::string("any") : options.uri) + "')");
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
      // Real time, or with --fps 0 manual stepping (speed -1: the player hands over the next frame
      // each time we wait, so none is lost; at speed 0 it overwrites frames we have not read yet).
      // Repeat stays on: see Next().
      if (openni::PlaybackControl* pc = device_.getPlaybackControl()) {
        pc->setRepeatEnabled(true);
        pc->setSpeed(options.replay_fps == 0 ? -1.0f : 1.0f);
        frames_in_file_ = pc->getNumberOfFrames(depth_);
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
    if (dm.getPixelFormat() != openni::PIXEL_FORMAT_DEPTH_1_MM &&
        dm.getPixelFormat() != openni::PIXEL_FORMAT_DEPTH_100_UM) {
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
    int got = 0, in_file = 0;
    try {
      {
        openni::Recorder recorder;
        if (recorder.create(tmp.c_str()) != openni::STATUS_OK) throw Error(OniError("cannot create recording " + tmp));
        if (recorder.attach(depth_, false) != openni::STATUS_OK || recorder.attach(color_, false) != openni::STATUS_OK)
          throw Error(OniError("cannot attach streams to the recorder"));
        // Streams stopped while the recorder starts, so that both are recorded from the same first
        // frame (the file numbers each stream from 1; a reader pairs them by that number).
        // openni::Recorder starts on its own thread and drops frames until it has; it gives no way
        // to wait for that, hence the pause.
        depth_.stop();
        color_.stop();
        if (recorder.start() != openni::STATUS_OK) throw Error(OniError("cannot start the recorder"));
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        if (depth_.start() != openni::STATUS_OK || color_.start() != openni::STATUS_OK)
          throw Error(OniError("cannot restart streams for the recorder"));
        SourceFrame f;
        for (; got < frames; ++got)
          if (!Next(&f)) break;
        recorder.stop();
        recorder.destroy();
      }
      // Open what was written through OpenNI2's file driver: it must play, and its own frame count
      // is what we report (a frame arriving while the recorder stops may be in it too).
      {
        openni::Device file;
        openni::VideoStream depth;
        if (file.open(tmp.c_str()) != openni::STATUS_OK ||
            depth.create(file, openni::SENSOR_DEPTH) != openni::STATUS_OK)
          throw Error(OniError("the recording " + tmp + " does not open"));
        in_file = file.getPlaybackControl()->getNumberOfFrames(depth);
        depth.destroy();
        file.close();
      }
      if (in_file < got)
        throw Error("openni2: the recording " + tmp + " holds " + std::to_string(in_file) + " depth frames, " +
                    std::to_string(got) + " were grabbed");
      FsyncPath(tmp);
      std::filesystem::rename(tmp, path);
      FsyncPath(std::filesystem::absolute(path).parent_path().string());
    } catch (...) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      throw;
    }
    Json j = Describe();
    j["frames"] = in_file;
    j["frames_grabbed"] = got;
    j["path"] = path;
    return j;
  }

  bool Next(SourceFrame* out) override {
    if (is_file_) {
      if (!NextFromFile()) return false;
    } else {
      NextFromDevice();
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

  // A device: a new frame of each stream; then, while their timestamps are more than half a frame
  // apart (one stream ran ahead, as at start-up), the next frame of the older one, a few times at
  // most. Sync on pairs the streams in the device; the skew left is reported with each frame.
  void NextFromDevice() {
    ReadFromDevice(depth_, &depth_frame_, "depth");
    ReadFromDevice(color_, &color_frame_, "colour");
    const int fps = depth_.getVideoMode().getFps();
    const long long half_period_us = 500000 / (fps > 0 ? fps : 30);
    for (int tries = 0; tries < 4; ++tries) {
      const long long dt =
          static_cast<long long>(depth_frame_.getTimestamp()) - static_cast<long long>(color_frame_.getTimestamp());
      if (std::llabs(dt) <= half_period_us) break;
      if (dt < 0)
        ReadFromDevice(depth_, &depth_frame_, "depth");
      else
        ReadFromDevice(color_, &color_frame_, "colour");
    }
  }

  static void ReadFromDevice(openni::VideoStream& stream, openni::VideoFrameRef* frame, const char* what) {
    openni::VideoStream* one[] = {&stream};
    int ready = -1;
    const auto rc = openni::OpenNI::waitForAnyStream(one, 1, &ready, kTimeoutMs);
    if (rc == openni::STATUS_TIME_OUT)
      throw Error("openni2: device lost (no " + std::string(what) + " frame for " + std::to_string(kTimeoutMs) +
                  " ms)");
    if (rc != openni::STATUS_OK) throw Error(OniError("device lost"));
    if (stream.readFrame(frame) != openni::STATUS_OK) throw Error(OniError(std::string(what) + " readFrame"));
  }

  // A recording: the file holds each stream's frames in the order they arrived (colour may run a
  // frame or two ahead of depth) and numbers each stream from 1, so frames are queued per stream and
  // paired by (pass, index). It plays with repeat on (frames before both streams started would
  // otherwise be lost for good): an index going back starts the next pass, which ends the input
  // unless --loop.
  bool NextFromFile() {
    constexpr std::size_t kMaxQueued = 8;
    openni::VideoStream* streams[] = {&depth_, &color_};
    for (;;) {
      while (!file_queue_[0].empty() && !file_queue_[1].empty()) {
        const Keyed& d = file_queue_[0].front();
        const Keyed& c = file_queue_[1].front();
        if (d.Key() == c.Key()) {
          depth_frame_ = d.frame;
          color_frame_ = c.frame;
          file_queue_[0].pop_front();
          file_queue_[1].pop_front();
          return true;
        }
        file_queue_[d.Key() < c.Key() ? 0 : 1].pop_front();  // the older one: its partner is not in the file
      }
      int ready = -1;
      const auto rc = openni::OpenNI::waitForAnyStream(streams, 2, &ready, kTimeoutMs);
      if (rc == openni::STATUS_TIME_OUT) return false;  // nothing more to play
      if (rc != openni::STATUS_OK) throw Error(OniError("reading the recording"));
      if (ready != 0 && ready != 1) continue;
      Keyed k;
      if (streams[ready]->readFrame(&k.frame) != openni::STATUS_OK)
        throw Error(OniError("readFrame from the recording"));
      int& last = file_last_index_[ready];
      if (k.frame.getFrameIndex() < last) ++file_pass_[ready];
      last = k.frame.getFrameIndex();
      k.pass = file_pass_[ready];
      if (ready == 0 && k.pass > 0 && !options_.loop) return false;
      auto& q = file_queue_[ready];
      q.push_back(std::move(k));
      if (q.size() > kMaxQueued) q.pop_front();
    }
  }

  bool CanWait() const override { return is_file_; }

  Json Describe() const override {
    Json j;
    j["backend"] = "openni2";
    j["uri"] = device_uri_;
    j["device"] = {
        {"name", name_}, {"vendor", vendor_}, {"serial", serial_}, {"firmware", firmware_}, {"is_file", is_file_}};
    if (is_file_) j["device"]["frames_in_file"] = frames_in_file_;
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
  struct Keyed {
    openni::VideoFrameRef frame;
    int pass = 0;
    std::pair<int, int> Key() const { return {pass, frame.getFrameIndex()}; }
  };
  std::deque<Keyed> file_queue_[2];  // .oni: depth, colour frames not yet paired
  int file_last_index_[2] = {0, 0};  // .oni: previous frame index per stream
  int file_pass_[2] = {0, 0};        // .oni: passes through the file per stream
  int frames_in_file_ = 0;           // .oni: depth frames in the recording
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
