// freenect backend: a Kinect v1 through libfreenect. On hardware: registered depth in mm
// (FREENECT_DEPTH_REGISTERED). Under fakenect (libfreenect's replay library) only 11-bit raw
// disparity exists: it is converted with KinectDisparityModel and registered either by the dump's
// own sidecar (frames already registered to colour) or by the default Kinect registration.
#include <dlfcn.h>
#include <libfreenect.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "kinect_model.hpp"
#include "mdreg/error.hpp"
#include "source.hpp"

namespace mdreg {
namespace {

namespace fs = std::filesystem;

constexpr int kWidth = 640, kHeight = 480;

// fakenect exports its helpers (sleep_highres, get_time); real libfreenect does not.
bool IsFakenect() { return dlsym(RTLD_DEFAULT, "sleep_highres") != nullptr; }

class FreenectSource : public FrameSource {
 public:
  explicit FreenectSource(const SourceOptions& options) : options_(options) {
    fake_ = IsFakenect();
    if (fake_) {
      const char* path = std::getenv("FAKENECT_PATH");
      // fakenect calls exit(1) on a missing index: check first so that the error is ours.
      if (!path || !*path || !fs::exists(fs::path(path) / "INDEX.txt"))
        throw Error("freenect: no device found (fakenect is loaded but FAKENECT_PATH=" +
                    std::string(path ? path : "<unset>") + " holds no INDEX.txt)");
      dump_path_ = path;
      ReadSidecar();
    }
    if (freenect_init(&ctx_, nullptr) < 0) throw Error("freenect: no device found (freenect_init failed)");
    freenect_set_log_level(ctx_, FREENECT_LOG_ERROR);
    if (!fake_) freenect_select_subdevices(ctx_, FREENECT_DEVICE_CAMERA);
    const int count = freenect_num_devices(ctx_);
    int index = 0;
    if (!options.uri.empty()) {
      try {
        index = std::stoi(options.uri);
      } catch (const std::exception&) {
        throw Error("freenect: --device must be a device index, got '" + options.uri + "'");
      }
    }
    if (count <= 0 || index >= count) {
      freenect_shutdown(ctx_);
      ctx_ = nullptr;
      throw Error("freenect: no device found (libfreenect sees " + std::to_string(count) + " Kinect devices" +
                  (index > 0 ? ", wanted index " + std::to_string(index) : "") + ")");
    }
    if (freenect_open_device(ctx_, &dev_, index) < 0) {
      freenect_shutdown(ctx_);
      ctx_ = nullptr;
      throw Error("freenect: no device found (cannot open device " + std::to_string(index) + ")");
    }
    depth_buf_.assign(kWidth * kHeight, 0);
    rgb_buf_.assign(kWidth * kHeight * 3, 0);
    freenect_set_user(dev_, this);
    freenect_set_video_mode(dev_, freenect_find_video_mode(FREENECT_RESOLUTION_MEDIUM, FREENECT_VIDEO_RGB));
    freenect_set_depth_mode(dev_, freenect_find_depth_mode(FREENECT_RESOLUTION_MEDIUM,
                                                           fake_ ? FREENECT_DEPTH_11BIT : FREENECT_DEPTH_REGISTERED));
    freenect_set_depth_buffer(dev_, depth_buf_.data());
    freenect_set_video_buffer(dev_, rgb_buf_.data());
    freenect_set_depth_callback(dev_, &FreenectSource::OnDepth);
    freenect_set_video_callback(dev_, &FreenectSource::OnVideo);
    freenect_start_depth(dev_);
    freenect_start_video(dev_);
  }

  ~FreenectSource() override {
    if (dev_) {
      freenect_stop_depth(dev_);
      freenect_stop_video(dev_);
      freenect_close_device(dev_);
    }
    if (ctx_) freenect_shutdown(ctx_);
  }

  bool Next(SourceFrame* out) override {
    if (ended_) return false;
    got_depth_ = got_rgb_ = false;
    while (!(got_depth_ && got_rgb_)) {
      if (freenect_process_events(ctx_) < 0) {
        // fakenect does not loop: the end of INDEX.txt is the end of the input.
        if (fake_) {
          ended_ = true;
          return false;
        }
        throw Error("freenect: device lost (freenect_process_events failed)");
      }
    }
    std::vector<float> z(kWidth * kHeight, kInvalidDepth);
    if (fake_) {
      for (std::size_t i = 0; i < z.size(); ++i) z[i] = static_cast<float>(model_.DepthM(depth_frame_[i] & 0x7ff));
      out->frame = registered_ ? FrameFromRegisteredDepth(kWidth, kHeight, z, rgb_frame_.data(), intrinsics_)
                               : FrameFromDepthWithDefaultRegistration(kWidth, kHeight, z, rgb_frame_.data(),
                                                                       default_registration_);
    } else {
      for (std::size_t i = 0; i < z.size(); ++i)
        if (depth_frame_[i] > 0) z[i] = depth_frame_[i] * 0.001f;  // registered mode: mm
      out->frame = FrameFromRegisteredDepth(kWidth, kHeight, z, rgb_frame_.data(), intrinsics_);
    }
    out->index = index_++;
    out->depth_timestamp_us = Unwrap(depth_ts_, &depth_unwrap_);
    out->color_timestamp_us = Unwrap(rgb_ts_, &rgb_unwrap_);
    out->host_time_us = HostTimeUs();
    return true;
  }

  Json Describe() const override {
    Json j;
    j["backend"] = "freenect";
    j["uri"] = fake_ ? "fakenect:" + fs::absolute(dump_path_).string()
                     : "freenect:" + (options_.uri.empty() ? std::string("0") : options_.uri);
    j["device"] = {{"name", fake_ ? "fakenect replay" : "Kinect v1"},
                   {"vendor", "Microsoft (via libfreenect)"},
                   {"serial", ""},
                   {"firmware", ""},
                   {"libfreenect", fake_ ? "fakenect (libfreenect replay library)" : "libfreenect"}};
    j["intrinsics"] = IntrinsicsToJson(registered_ || !fake_ ? intrinsics_ : default_registration_.color);
    j["color_intrinsics"] = j["intrinsics"];
    j["depth_intrinsics"] = IntrinsicsToJson(registered_ || !fake_ ? intrinsics_ : default_registration_.depth);
    if (fake_) {
      j["depth_mode"] = "FREENECT_DEPTH_11BIT (fakenect serves raw disparity only)";
      j["depth_conversion"] = {{"model", "z = 1 / (a raw + b)"},
                               {"a_per_raw", model_.a_per_raw},
                               {"b_per_m", model_.b_per_m},
                               {"invalid_raw", model_.invalid_raw}};
      j["depth_unit_m"] = nullptr;  // quantised in disparity, not in depth
      if (registered_) {
        j["registration"] = "dump already registered to colour (sidecar mdreg-fakenect.json)";
      } else {
        j["registration"] = "default Kinect v1 registration (software)";
        j["default_registration"] = {
            {"t_color_from_depth_m",
             {default_registration_.t_color_from_depth_m[0], default_registration_.t_color_from_depth_m[1],
              default_registration_.t_color_from_depth_m[2]}}};
      }
      j["timestamps"] = timestamp_unit_us_ ? "fakenect file names, microseconds" : "fakenect file names, device ticks";
    } else {
      j["depth_mode"] = "FREENECT_DEPTH_REGISTERED";
      j["depth_conversion"] = "none (millimetres from the device)";
      j["depth_unit_m"] = 0.001;
      j["registration"] = "FREENECT_DEPTH_REGISTERED (libfreenect, device calibration)";
      j["timestamps"] = "device ticks";
    }
    return j;
  }

 private:
  static void OnDepth(freenect_device* dev, void* depth, std::uint32_t timestamp) {
    auto* self = static_cast<FreenectSource*>(freenect_get_user(dev));
    std::memcpy(self->depth_frame_.data(), depth, kWidth * kHeight * sizeof(std::uint16_t));
    self->depth_ts_ = timestamp;
    self->got_depth_ = true;
  }
  static void OnVideo(freenect_device* dev, void* rgb, std::uint32_t timestamp) {
    auto* self = static_cast<FreenectSource*>(freenect_get_user(dev));
    std::memcpy(self->rgb_frame_.data(), rgb, kWidth * kHeight * 3);
    self->rgb_ts_ = timestamp;
    self->got_rgb_ = true;
  }

  struct UnwrapState {
    bool started = false;
    std::uint32_t last = 0;
    std::int64_t high = 0;
  };
  // 32-bit device timestamps wrap; keep them monotonic.
  static std::int64_t Unwrap(std::uint32_t ts, UnwrapState* s) {
    if (s->started && ts < s->last && s->last - ts > 0x80000000u) s->high += (std::int64_t(1) << 32);
    s->started = true;
    s->last = ts;
    return s->high + ts;
  }

  void ReadSidecar() {
    const fs::path p = fs::path(dump_path_) / "mdreg-fakenect.json";
    if (!fs::exists(p)) return;
    std::ifstream in(p);
    Json j;
    try {
      in >> j;
    } catch (const std::exception& e) {
      throw Error("freenect: cannot parse " + p.string() + ": " + e.what());
    }
    registered_ = j.value("registered_to_color", false);
    if (j.contains("intrinsics")) intrinsics_ = IntrinsicsFromJson(j["intrinsics"]);
    if (j.contains("depth_model")) {
      model_.a_per_raw = j["depth_model"].value("a_per_raw", model_.a_per_raw);
      model_.b_per_m = j["depth_model"].value("b_per_m", model_.b_per_m);
    }
    timestamp_unit_us_ = j.value("timestamp_unit", "") == "us";
  }

  SourceOptions options_;
  bool fake_ = false;
  bool registered_ = false;  // dump sidecar: frames already registered to colour
  bool timestamp_unit_us_ = false;
  bool ended_ = false;
  std::string dump_path_;
  KinectDisparityModel model_;
  KinectDefaultRegistration default_registration_;
  Intrinsics intrinsics_;
  freenect_context* ctx_ = nullptr;
  freenect_device* dev_ = nullptr;
  std::vector<std::uint16_t> depth_buf_, depth_frame_ = std::vector<std::uint16_t>(kWidth * kHeight);
  std::vector<std::uint8_t> rgb_buf_, rgb_frame_ = std::vector<std::uint8_t>(kWidth * kHeight * 3);
  std::uint32_t depth_ts_ = 0, rgb_ts_ = 0;
  UnwrapState depth_unwrap_, rgb_unwrap_;
  bool got_depth_ = false, got_rgb_ = false;
  std::uint64_t index_ = 0;
};

}  // namespace

std::unique_ptr<FrameSource> OpenFreenectSource(const SourceOptions& options) {
  return std::make_unique<FreenectSource>(options);
}

}  // namespace mdreg
