// An OpenNI2 driver plugin that presents recorded organized PCD frames as a device with a depth
// stream (640x480 DEPTH_1_MM) and a colour stream (640x480 RGB888), already registered to colour.
// Used to test the openni2 backend against the real OpenNI2 runtime without hardware.
//
// The device appears when MDREG_OPENNI2_REPLAY_DIR names a directory of .pcd frames (URI
// "mdreg-replay:<dir>"), or when a caller opens "mdreg-replay:<dir>" directly. Frames repeat
// endlessly like a live sensor, at MDREG_OPENNI2_REPLAY_FPS (default 30 Hz; 0 = as fast as asked).
#include <new>
#define XN_NEW(type, arg) new (std::nothrow) type(arg)
#define XN_DELETE(p) delete (p)
#include <Driver/OniDriverAPI.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "mdreg/frame.hpp"
#include "mdreg/pcd_io.hpp"

namespace {

namespace fs = std::filesystem;
constexpr const char* kScheme = "mdreg-replay:";
constexpr int kWidth = 640, kHeight = 480;

// Decoded frames shared by the two streams of one device.
struct Recording {
  std::vector<std::vector<std::uint16_t>> depth_mm;
  std::vector<std::vector<std::uint8_t>> rgb;
  mdreg::Intrinsics intrinsics;
  double fps = 30;
};

std::shared_ptr<Recording> LoadRecording(const std::string& dir) {
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.path().extension() == ".pcd") files.push_back(e.path().string());
  std::sort(files.begin(), files.end());
  if (files.empty()) return nullptr;
  auto rec = std::make_shared<Recording>();
  for (const auto& f : files) {
    mdreg::Frame frame;
    try {
      frame = mdreg::LoadPcd(f);
    } catch (const std::exception&) {
      return nullptr;
    }
    if (frame.width != kWidth || frame.height != kHeight) return nullptr;
    if (rec->depth_mm.empty()) {
      double rms = 0;
      mdreg::Intrinsics fit;
      if (mdreg::FitIntrinsics(frame, &fit, &rms)) rec->intrinsics = fit;
    }
    std::vector<std::uint16_t> d(frame.Pixels(), 0);
    for (std::size_t i = 0; i < frame.Pixels(); ++i)
      if (frame.IsValid(i))
        d[i] = static_cast<std::uint16_t>(std::min(65535.0, std::round(frame.xyz[3 * i + 2] * 1000.0)));
    rec->depth_mm.push_back(std::move(d));
    rec->rgb.push_back(frame.rgb);
  }
  if (const char* fps = std::getenv("MDREG_OPENNI2_REPLAY_FPS")) rec->fps = std::atof(fps);
  return rec;
}

class ReplayStream : public oni::driver::StreamBase {
 public:
  ReplayStream(OniSensorType type, std::shared_ptr<Recording> rec) : type_(type), rec_(std::move(rec)) {
    mode_.pixelFormat = type == ONI_SENSOR_DEPTH ? ONI_PIXEL_FORMAT_DEPTH_1_MM : ONI_PIXEL_FORMAT_RGB888;
    mode_.resolutionX = kWidth;
    mode_.resolutionY = kHeight;
    mode_.fps = 30;
  }
  ~ReplayStream() override { stop(); }

  OniStatus start() override {
    if (running_) return ONI_STATUS_OK;
    running_ = true;
    thread_ = std::thread([this] { Run(); });
    return ONI_STATUS_OK;
  }
  void stop() override {
    running_ = false;
    if (thread_.joinable()) thread_.join();
  }

  int getRequiredFrameSize() override { return kWidth * kHeight * BytesPerPixel(); }

  OniBool isPropertySupported(int id) override {
    return id == ONI_STREAM_PROPERTY_VIDEO_MODE || id == ONI_STREAM_PROPERTY_HORIZONTAL_FOV ||
           id == ONI_STREAM_PROPERTY_VERTICAL_FOV || id == ONI_STREAM_PROPERTY_MIRRORING ||
           id == ONI_STREAM_PROPERTY_CROPPING || id == ONI_STREAM_PROPERTY_STRIDE ||
           (type_ == ONI_SENSOR_DEPTH && (id == ONI_STREAM_PROPERTY_MAX_VALUE || id == ONI_STREAM_PROPERTY_MIN_VALUE));
  }

  OniStatus getProperty(int id, void* data, int* size) override {
    switch (id) {
      case ONI_STREAM_PROPERTY_VIDEO_MODE:
        if (*size != sizeof(OniVideoMode)) return ONI_STATUS_BAD_PARAMETER;
        *static_cast<OniVideoMode*>(data) = mode_;
        return ONI_STATUS_OK;
      case ONI_STREAM_PROPERTY_HORIZONTAL_FOV:
        return PutFloat(data, size, 2.0 * std::atan(kWidth / (2.0 * rec_->intrinsics.fx)));
      case ONI_STREAM_PROPERTY_VERTICAL_FOV:
        return PutFloat(data, size, 2.0 * std::atan(kHeight / (2.0 * rec_->intrinsics.fy)));
      case ONI_STREAM_PROPERTY_MIRRORING:
        if (*size != sizeof(OniBool)) return ONI_STATUS_BAD_PARAMETER;
        *static_cast<OniBool*>(data) = FALSE;
        return ONI_STATUS_OK;
      // Cropping and stride as a real device reports them: openni::Recorder stores them in an
      // .oni, and OpenNI2's file player silently drops every frame of a stream without them.
      case ONI_STREAM_PROPERTY_CROPPING: {
        if (*size != sizeof(OniCropping)) return ONI_STATUS_BAD_PARAMETER;
        OniCropping c{};
        c.enabled = FALSE;
        c.width = kWidth;
        c.height = kHeight;
        *static_cast<OniCropping*>(data) = c;
        return ONI_STATUS_OK;
      }
      case ONI_STREAM_PROPERTY_STRIDE:
        return PutInt(data, size, kWidth * BytesPerPixel());
      case ONI_STREAM_PROPERTY_MAX_VALUE:
        return PutInt(data, size, 10000);
      case ONI_STREAM_PROPERTY_MIN_VALUE:
        return PutInt(data, size, 0);
      default:
        return ONI_STATUS_NOT_SUPPORTED;
    }
  }

  OniStatus setProperty(int id, const void* data, int size) override {
    if (id == ONI_STREAM_PROPERTY_VIDEO_MODE) {
      if (size != sizeof(OniVideoMode)) return ONI_STATUS_BAD_PARAMETER;
      const auto* m = static_cast<const OniVideoMode*>(data);
      // One mode only: the recorded one.
      if (m->pixelFormat != mode_.pixelFormat || m->resolutionX != kWidth || m->resolutionY != kHeight)
        return ONI_STATUS_NOT_SUPPORTED;
      return ONI_STATUS_OK;
    }
    if (id == ONI_STREAM_PROPERTY_MIRRORING) return ONI_STATUS_OK;
    return ONI_STATUS_NOT_SUPPORTED;
  }

 private:
  int BytesPerPixel() const { return type_ == ONI_SENSOR_DEPTH ? 2 : 3; }
  static OniStatus PutFloat(void* data, int* size, double v) {
    if (*size != sizeof(float)) return ONI_STATUS_BAD_PARAMETER;
    *static_cast<float*>(data) = static_cast<float>(v);
    return ONI_STATUS_OK;
  }
  static OniStatus PutInt(void* data, int* size, int v) {
    if (*size != sizeof(int)) return ONI_STATUS_BAD_PARAMETER;
    *static_cast<int*>(data) = v;
    return ONI_STATUS_OK;
  }

  void Run() {
    const auto start = std::chrono::steady_clock::now();
    const double fps = rec_->fps;
    for (int k = 0; running_; ++k) {
      if (fps > 0)
        std::this_thread::sleep_until(start + std::chrono::microseconds(static_cast<long long>(1e6 * k / fps)));
      else
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
      OniFrame* f = getServices().acquireFrame();
      if (!f) continue;
      const std::size_t i = static_cast<std::size_t>(k) % rec_->depth_mm.size();
      if (type_ == ONI_SENSOR_DEPTH)
        std::memcpy(f->data, rec_->depth_mm[i].data(), kWidth * kHeight * 2);
      else
        std::memcpy(f->data, rec_->rgb[i].data(), kWidth * kHeight * 3);
      f->dataSize = kWidth * kHeight * BytesPerPixel();
      f->sensorType = type_;
      f->frameIndex = k + 1;
      // Both streams stamp frame k alike: a perfectly synchronised pair.
      f->timestamp = static_cast<uint64_t>((k + 1) * (fps > 0 ? 1e6 / fps : 33333.0));  // 0 is "no time"
      f->width = kWidth;
      f->height = kHeight;
      f->videoMode = mode_;
      f->croppingEnabled = FALSE;
      f->cropOriginX = f->cropOriginY = 0;
      f->stride = kWidth * BytesPerPixel();
      raiseNewFrame(f);
      getServices().releaseFrame(f);
    }
  }

  OniSensorType type_;
  std::shared_ptr<Recording> rec_;
  OniVideoMode mode_{};
  std::atomic<bool> running_{false};
  std::thread thread_;
};

class ReplayDevice : public oni::driver::DeviceBase {
 public:
  explicit ReplayDevice(std::shared_ptr<Recording> rec) : rec_(std::move(rec)) {
    modes_[0] = {ONI_PIXEL_FORMAT_DEPTH_1_MM, kWidth, kHeight, 30};
    modes_[1] = {ONI_PIXEL_FORMAT_RGB888, kWidth, kHeight, 30};
    sensors_[0] = {ONI_SENSOR_DEPTH, 1, &modes_[0]};
    sensors_[1] = {ONI_SENSOR_COLOR, 1, &modes_[1]};
  }
  OniStatus getSensorInfoList(OniSensorInfo** infos, int* count) override {
    *infos = sensors_;
    *count = 2;
    return ONI_STATUS_OK;
  }
  oni::driver::StreamBase* createStream(OniSensorType type) override {
    if (type != ONI_SENSOR_DEPTH && type != ONI_SENSOR_COLOR) return nullptr;
    return new (std::nothrow) ReplayStream(type, rec_);
  }
  void destroyStream(oni::driver::StreamBase* s) override { delete s; }

  OniBool isImageRegistrationModeSupported(OniImageRegistrationMode) override { return TRUE; }
  OniBool isPropertySupported(int id) override {
    return id == ONI_DEVICE_PROPERTY_IMAGE_REGISTRATION || id == ONI_DEVICE_PROPERTY_SERIAL_NUMBER ||
           id == ONI_DEVICE_PROPERTY_FIRMWARE_VERSION;
  }
  OniStatus getProperty(int id, void* data, int* size) override {
    switch (id) {
      case ONI_DEVICE_PROPERTY_IMAGE_REGISTRATION:
        if (*size != sizeof(OniImageRegistrationMode)) return ONI_STATUS_BAD_PARAMETER;
        *static_cast<OniImageRegistrationMode*>(data) = registration_;
        return ONI_STATUS_OK;
      case ONI_DEVICE_PROPERTY_SERIAL_NUMBER:
        return PutString(data, size, "MDREG-REPLAY-0001");
      case ONI_DEVICE_PROPERTY_FIRMWARE_VERSION:
        return PutString(data, size, "mdreg-replay 1");
      default:
        return ONI_STATUS_NOT_SUPPORTED;
    }
  }
  OniStatus setProperty(int id, const void* data, int size) override {
    if (id == ONI_DEVICE_PROPERTY_IMAGE_REGISTRATION && size == sizeof(OniImageRegistrationMode)) {
      // The recorded frames are registered to colour already; both modes serve them unchanged.
      registration_ = *static_cast<const OniImageRegistrationMode*>(data);
      return ONI_STATUS_OK;
    }
    return ONI_STATUS_NOT_SUPPORTED;
  }

 private:
  static OniStatus PutString(void* data, int* size, const char* s) {
    const int n = static_cast<int>(std::strlen(s)) + 1;
    if (*size < n) return ONI_STATUS_BAD_PARAMETER;
    std::memcpy(data, s, n);
    *size = n;
    return ONI_STATUS_OK;
  }
  std::shared_ptr<Recording> rec_;
  OniVideoMode modes_[2];
  OniSensorInfo sensors_[2];
  OniImageRegistrationMode registration_ = ONI_IMAGE_REGISTRATION_OFF;
};

class ReplayDriver : public oni::driver::DriverBase {
 public:
  explicit ReplayDriver(OniDriverServices* services) : DriverBase(services) {}

  OniStatus initialize(oni::driver::DeviceConnectedCallback connected,
                       oni::driver::DeviceDisconnectedCallback disconnected,
                       oni::driver::DeviceStateChangedCallback changed, void* cookie) override {
    DriverBase::initialize(connected, disconnected, changed, cookie);
    if (const char* dir = std::getenv("MDREG_OPENNI2_REPLAY_DIR")) Announce(dir);
    return ONI_STATUS_OK;
  }

  OniStatus tryDevice(const char* uri) override {
    const std::string u(uri);
    if (u.rfind(kScheme, 0) != 0) return ONI_STATUS_ERROR;
    return Announce(u.substr(std::strlen(kScheme))) ? ONI_STATUS_OK : ONI_STATUS_ERROR;
  }

  oni::driver::DeviceBase* deviceOpen(const char* uri, const char* /*mode*/) override {
    const std::string u(uri);
    if (u.rfind(kScheme, 0) != 0) return nullptr;
    auto rec = LoadRecording(u.substr(std::strlen(kScheme)));
    if (!rec) {
      getServices().errorLoggerAppend("mdreg-replay: no 640x480 .pcd frames in %s", uri);
      return nullptr;
    }
    return new (std::nothrow) ReplayDevice(rec);
  }
  void deviceClose(oni::driver::DeviceBase* d) override { delete d; }
  void shutdown() override {}

 private:
  bool Announce(const std::string& dir) {
    std::error_code ec;
    bool any = false;
    for (const auto& e : fs::directory_iterator(dir, ec)) any = any || e.path().extension() == ".pcd";
    if (!any) return false;
    OniDeviceInfo info{};
    std::snprintf(info.uri, sizeof(info.uri), "%s%s", kScheme, dir.c_str());
    std::snprintf(info.vendor, sizeof(info.vendor), "mdreg");
    std::snprintf(info.name, sizeof(info.name), "mdreg replay");
    deviceConnected(&info);
    return true;
  }
};

}  // namespace

ONI_EXPORT_DRIVER(ReplayDriver)
