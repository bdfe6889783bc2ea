// Replay backend: a directory of organized PCD frames, or a pclzf/tiff sequence through
// pcl::ImageGrabber (frame_<time>_depth.* + frame_<time>_rgb.* files).
#include <pcl/io/image_grabber.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <map>
#include <thread>

#include "mdreg/error.hpp"
#include "mdreg/pcd_io.hpp"
#include "source.hpp"

namespace mdreg {
namespace {

namespace fs = std::filesystem;

// "frame_20121214T142255.814212..." -> microseconds since the epoch (UTC); -1 if not that form.
std::int64_t TimestampFromName(const std::string& name) {
  const auto pos = name.find("frame_");
  if (pos == std::string::npos || name.size() < pos + 6 + 22) return -1;
  const std::string t = name.substr(pos + 6, 22);  // YYYYMMDDTHHMMSS.ffffff
  std::tm tm{};
  if (t[8] != 'T' || t[15] != '.') return -1;
  try {
    tm.tm_year = std::stoi(t.substr(0, 4)) - 1900;
    tm.tm_mon = std::stoi(t.substr(4, 2)) - 1;
    tm.tm_mday = std::stoi(t.substr(6, 2));
    tm.tm_hour = std::stoi(t.substr(9, 2));
    tm.tm_min = std::stoi(t.substr(11, 2));
    tm.tm_sec = std::stoi(t.substr(13, 2));
    const std::int64_t us = std::stoll(t.substr(16, 6));
    return static_cast<std::int64_t>(timegm(&tm)) * 1000000 + us;
  } catch (const std::exception&) {
    return -1;
  }
}

Frame FrameFromCloud(const pcl::PointCloud<pcl::PointXYZRGBA>& cloud, const Intrinsics& in) {
  Frame f = Frame::Allocate(static_cast<int>(cloud.width), static_cast<int>(cloud.height), in);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const auto& p = cloud[i];
    const bool ok = std::isfinite(p.z) && p.z > 0;
    f.xyz[3 * i] = ok ? p.x : kInvalidDepth;
    f.xyz[3 * i + 1] = ok ? p.y : kInvalidDepth;
    f.xyz[3 * i + 2] = ok ? p.z : kInvalidDepth;
    f.rgb[3 * i] = p.r;
    f.rgb[3 * i + 1] = p.g;
    f.rgb[3 * i + 2] = p.b;
  }
  return f;
}

constexpr std::size_t kMaxCachedFrames = 32;  // ~150 MB of decoded 640x480 frames

class ReplaySource : public FrameSource {
 public:
  explicit ReplaySource(const SourceOptions& options) : options_(options) {
    const fs::path dir(options.uri);
    if (options.uri.empty()) throw Error("replay: no device found: --source DIR is required");
    if (!fs::is_directory(dir)) throw Error("replay: no device found: not a directory: " + options.uri);
    std::vector<std::string> pcds, pclzf, images;
    for (const auto& e : fs::directory_iterator(dir)) {
      const std::string name = e.path().filename().string();
      const std::string ext = e.path().extension().string();
      if (ext == ".pcd") pcds.push_back(e.path().string());
      if (ext == ".pclzf") pclzf.push_back(name);
      if ((ext == ".tiff" || ext == ".tif" || ext == ".png") && name.find("_depth") != std::string::npos)
        images.push_back(name);
    }
    std::sort(pcds.begin(), pcds.end());
    if (!pcds.empty()) {
      kind_ = "pcd_directory";
      files_ = pcds;
      cached_.resize(files_.size());
      // Intrinsics from the first frame's geometry: an organized PCD does not store them.
      Frame first = LoadPcd(files_[0]);
      double rms = 0;
      Intrinsics fit;
      if (FitIntrinsics(first, &fit, &rms)) {
        intrinsics_ = fit;
        intrinsics_rms_px_ = rms;
      }
    } else if (!pclzf.empty() || !images.empty()) {
      kind_ = pclzf.empty() ? "image_grabber_tiff" : "image_grabber_pclzf";
      grabber_ = std::make_unique<pcl::ImageGrabber<pcl::PointXYZRGBA>>(options.uri, 0.f, false, !pclzf.empty());
      double fx, fy, cx, cy;
      grabber_->getCameraIntrinsics(fx, fy, cx, cy);
      intrinsics_ = Intrinsics{fx, fy, cx, cy};
      for (std::size_t i = 0; i < grabber_->size(); ++i) files_.push_back(grabber_->getDepthFileNameAtIndex(i));
      cached_.resize(files_.size());
      // The grabber reports its defaults, not the sequence XML's values: fit what it produced.
      if (!files_.empty()) {
        Frame first = Load(0);
        double rms = 0;
        Intrinsics fit;
        if (FitIntrinsics(first, &fit, &rms)) {
          intrinsics_ = fit;
          intrinsics_rms_px_ = rms;
        }
      }
    }
    if (files_.empty())
      throw Error("replay: no device found: no .pcd, .pclzf or *_depth.tiff frames in " + options.uri);
    for (const auto& f : files_) timestamps_.push_back(TimestampFromName(fs::path(f).filename().string()));
    start_ = std::chrono::steady_clock::now();
  }

  bool Next(SourceFrame* out) override {
    std::size_t i = next_ % files_.size();
    const std::uint64_t loop = next_ / files_.size();
    if (loop > 0 && !options_.loop) return false;
    if (options_.replay_fps > 0) {  // pace like a sensor
      const auto due = start_ + std::chrono::microseconds(static_cast<std::int64_t>(1e6 * next_ / options_.replay_fps));
      std::this_thread::sleep_until(due);
    }
    if (files_.size() <= kMaxCachedFrames) {
      if (!cached_[i]) cached_[i] = std::make_shared<Frame>(Load(i));
      out->frame = *cached_[i];
    } else {
      out->frame = Load(i);
    }
    out->index = next_;
    const std::int64_t period_us =
        options_.replay_fps > 0 ? static_cast<std::int64_t>(1e6 / options_.replay_fps) : 33333;
    std::int64_t ts = timestamps_[i];
    if (ts < 0) ts = static_cast<std::int64_t>(i) * period_us;
    if (loop > 0) {  // keep timestamps increasing across loops
      const std::int64_t t0 = timestamps_[0] >= 0 ? timestamps_[0] : 0;
      const std::int64_t tn =
          timestamps_.back() >= 0 ? timestamps_.back() : static_cast<std::int64_t>(files_.size() - 1) * period_us;
      ts += static_cast<std::int64_t>(loop) * (tn - t0 + period_us);
    }
    out->depth_timestamp_us = ts;
    out->color_timestamp_us = ts;  // one file holds both: no skew to measure
    out->host_time_us = HostTimeUs();
    ++next_;
    return true;
  }

  bool CanWait() const override { return true; }

  Json Describe() const override {
    Json j;
    j["backend"] = "replay";
    j["uri"] = fs::absolute(options_.uri).string();
    j["device"] = {{"name", "replay"}, {"vendor", "mdreg"},   {"serial", ""},
                   {"firmware", ""},   {"input_kind", kind_}, {"input_frames", files_.size()}};
    j["intrinsics"] = IntrinsicsToJson(intrinsics_);
    j["color_intrinsics"] = IntrinsicsToJson(intrinsics_);
    j["depth_intrinsics"] = IntrinsicsToJson(intrinsics_);
    j["intrinsics_source"] = intrinsics_rms_px_ >= 0 ? "least-squares fit to the first frame"
                                                     : "defaults (the first frame has too few valid points)";
    if (intrinsics_rms_px_ >= 0) j["intrinsics_fit_rms_px"] = intrinsics_rms_px_;
    j["depth_unit_m"] = kind_ == "pcd_directory" ? Json(nullptr) : Json(0.001);
    j["registration"] = "as recorded (input frames are already registered to colour)";
    j["depth_conversion"] = "none";
    j["timestamps"] = "from frame_<time> file names when present, else index / rate";
    return j;
  }

 private:
  Frame Load(std::size_t i) const {
    if (grabber_) {
      auto cloud = (*grabber_)[i];
      if (!cloud || cloud->empty()) throw Error("replay: cannot read frame " + files_[i]);
      return FrameFromCloud(*cloud, intrinsics_);
    }
    return LoadPcd(files_[i], intrinsics_);
  }

  SourceOptions options_;
  std::string kind_;
  std::vector<std::string> files_;
  std::vector<std::int64_t> timestamps_;
  std::vector<std::shared_ptr<Frame>> cached_;  // decoded once: replay speed is not disk-bound
  std::unique_ptr<pcl::ImageGrabber<pcl::PointXYZRGBA>> grabber_;
  Intrinsics intrinsics_;
  double intrinsics_rms_px_ = -1;
  std::uint64_t next_ = 0;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace

std::unique_ptr<FrameSource> OpenReplaySource(const SourceOptions& options) {
  return std::make_unique<ReplaySource>(options);
}

}  // namespace mdreg
