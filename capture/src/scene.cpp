#include "scene.hpp"

#include <fcntl.h>
#include <stdio.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <thread>

#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/metadata.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/version.hpp"

namespace mdreg {

namespace fs = std::filesystem;

void PairOptions::Check() const {
  CheckSceneName(scene);
  if (gap_ms < 0 || gap_ms > 3600 * 1000)
    throw Error("pair option gap_ms: " + std::to_string(gap_ms) + " is outside [0, 3600000] ms");
  if (average < 1 || average > 1000)
    throw Error("pair option average: " + std::to_string(average) + " is outside [1, 1000] frames");
  if (!(noise_band_m > 0)) throw Error("pair option noise_band_m must be > 0");
}

Json PairOptions::ToJson() const {
  return {{"scene", scene},
          {"gap_ms", gap_ms},
          {"average", average},
          {"format", PcdFormatName(format)},
          {"noise_band_m", noise_band_m}};
}

void CheckSceneName(const std::string& name) {
  // Explicit messages for the dangerous cases; CheckPlainName then enforces the character set.
  if (name.find('\0') != std::string::npos) throw Error("scene name contains a NUL byte");
  for (unsigned char c : name)
    if (c < 0x20 || c == 0x7f)
      throw Error("scene name contains a control character (0x" + std::to_string(static_cast<int>(c)) + ")");
  if (!name.empty() && name[0] == '/') throw Error("scene name '" + name + "' is an absolute path");
  if (name.find('/') != std::string::npos) throw Error("scene name '" + name + "' contains '/'");
  if (name == "." || name == "..") throw Error("scene name '" + name + "' is not a plain name");
  if (name.size() > 128) throw Error("scene name is " + std::to_string(name.size()) + " bytes, over 128");
  if (!name.empty() && name[0] == '.')
    throw Error("scene name '" + name + "' starts with '.': hidden names are reserved for temporary files");
  CheckPlainName(name, "scene name");
}

Frame MedianFrame(const std::vector<const Frame*>& frames) {
  if (frames.empty()) throw Error("MedianFrame: no frames");
  const Frame& first = *frames[0];
  for (const Frame* f : frames)
    if (f->width != first.width || f->height != first.height) throw Error("MedianFrame: frame sizes differ");
  if (frames.size() == 1) return first;
  Frame out = Frame::Allocate(first.width, first.height, first.intrinsics);
  const std::size_t n = frames.size();
  std::vector<float> z;
  std::vector<std::size_t> which;
  std::vector<std::uint8_t> c(n);
  z.reserve(n);
  for (std::size_t i = 0; i < out.Pixels(); ++i) {
    z.clear();
    which.clear();
    for (std::size_t k = 0; k < n; ++k)
      if (frames[k]->IsValid(i)) {
        z.push_back(frames[k]->xyz[3 * i + 2]);
        which.push_back(k);
      }
    float* p = &out.xyz[3 * i];
    if (2 * z.size() > n) {
      std::vector<float> sorted = z;
      std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
      const float zm = sorted[sorted.size() / 2];
      const float* q = &frames[which[0]]->xyz[3 * i];  // the pixel ray
      p[0] = q[0] * zm / q[2];
      p[1] = q[1] * zm / q[2];
      p[2] = zm;
    } else {
      p[0] = p[1] = p[2] = kInvalidDepth;
    }
    for (int ch = 0; ch < 3; ++ch) {
      for (std::size_t k = 0; k < n; ++k) c[k] = frames[k]->rgb[3 * i + ch];
      std::nth_element(c.begin(), c.begin() + n / 2, c.end());
      out.rgb[3 * i + ch] = c[n / 2];
    }
  }
  return out;
}

Snapshot MakeSnapshot(std::vector<SourceFrame> frames) {
  Snapshot s;
  std::vector<const Frame*> ptrs;
  for (const auto& f : frames) ptrs.push_back(&f.frame);
  s.frame = MedianFrame(ptrs);
  s.valid_fraction = s.frame.Pixels() ? static_cast<double>(s.frame.CountValid()) / s.frame.Pixels() : 0.0;
  for (auto& f : frames) {
    f.frame.xyz.clear();
    f.frame.rgb.clear();
  }
  s.sources = std::move(frames);
  return s;
}

namespace {
double Quantile(std::vector<double>& v, double q) {
  if (v.empty()) return std::nan("");
  const std::size_t k = std::min(v.size() - 1, static_cast<std::size_t>(q * (v.size() - 1) + 0.5));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[k];
}
}  // namespace

Json TemporalNoise(const Frame& a, const Frame& b, double band_m) {
  if (a.width != b.width || a.height != b.height) throw Error("TemporalNoise: A and B sizes differ");
  std::vector<std::vector<double>> bands;
  std::size_t both = 0;
  for (std::size_t i = 0; i < a.Pixels(); ++i) {
    if (!a.IsValid(i) || !b.IsValid(i)) continue;
    const double za = a.xyz[3 * i + 2], zb = b.xyz[3 * i + 2];
    const std::size_t k = static_cast<std::size_t>(za / band_m);
    if (k >= 40) continue;  // beyond 20 m (at 0.5 m bands): not a Kinect reading
    if (bands.size() <= k) bands.resize(k + 1);
    bands[k].push_back(std::fabs(za - zb));
    ++both;
  }
  Json out;
  out["band_m"] = band_m;
  out["pixels_valid_in_both"] = both;
  out["statistic"] = "|z_A - z_B| per pixel valid in both, banded by z_A";
  Json rows = Json::array();
  for (std::size_t k = 0; k < bands.size(); ++k) {
    if (bands[k].empty()) continue;
    auto& v = bands[k];
    const std::size_t count = v.size();
    const double med = Quantile(v, 0.5);
    const double p90 = Quantile(v, 0.9);
    rows.push_back({{"z_min_m", k * band_m},
                    {"z_max_m", (k + 1) * band_m},
                    {"pixels", count},
                    {"median_abs_dz_m", med},
                    {"p90_abs_dz_m", p90}});
  }
  out["bands"] = rows;
  return out;
}

std::string HostName() {
  char buf[256] = {0};
  if (gethostname(buf, sizeof(buf) - 1) != 0) return "";
  return buf;
}

namespace {
Json SnapshotJson(const Snapshot& s, const std::string& file) {
  Json frames = Json::array();
  for (const auto& f : s.sources)
    frames.push_back({{"index", f.index},
                      {"depth_timestamp_us", f.depth_timestamp_us},
                      {"color_timestamp_us", f.color_timestamp_us},
                      {"skew_us", std::llabs(f.depth_timestamp_us - f.color_timestamp_us)},
                      {"host_time_us", f.host_time_us}});
  return {{"file", file},
          {"frames", frames},
          {"frames_averaged", s.sources.size()},
          {"valid_depth_fraction", s.valid_fraction},
          {"width", s.frame.width},
          {"height", s.frame.height}};
}
}  // namespace

Json CaptureMetaHeader(const Json& source, const std::string& kind, const std::string& scene) {
  Json m;
  m["schema"] = kMetaSchema;
  m["version"] = kMetaVersion;
  m["kind"] = kind;
  m["scene"] = scene;
  m["intrinsics"] = source.at("intrinsics");
  for (const char* key : {"backend", "uri", "device", "color_intrinsics", "depth_intrinsics", "depth_unit_m",
                          "registration", "depth_mode", "depth_conversion", "timestamps"})
    if (source.contains(key)) m[key] = source[key];
  m["source"] = source;
  return m;
}

Json PairMeta(const Json& src, const PairOptions& options, const Snapshot& a, const Snapshot& b, const Json& config) {
  Json m = CaptureMetaHeader(src, "pair", options.scene);
  m["gap_ms"] = options.gap_ms;
  m["snapshots"] = {{"A", SnapshotJson(a, "A.pcd")}, {"B", SnapshotJson(b, "B.pcd")}};
  m["temporal_noise"] = TemporalNoise(a.frame, b.frame, options.noise_band_m);
  KinectNoiseOptions model;
  m["noise_model"] = {{"name", "kinect_v1_axial"}, {"formula", "sigma(z) = a + b (z - c)^2"},
                      {"a_m", model.axial_a_m},    {"b_per_m", model.axial_b_per_m},
                      {"c_m", model.axial_c_m},    {"reference", "Nguyen, Izadi, Lovell 2012"}};
  m["host"] = HostName();
  m["software"] = {{"name", "mdreg-capture"}, {"version", kVersion}};
  m["config"] = config;
  return m;
}

void CheckOutputDir(const std::string& out_dir) {
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (!fs::is_directory(out_dir)) throw Error("output directory " + out_dir + " cannot be created: " + ec.message());
  if (::access(out_dir.c_str(), W_OK) != 0)
    throw Error("output directory " + out_dir + " is not writable: " + std::strerror(errno));
}

std::string WriteScene(const std::string& out_dir, const std::string& scene, const Frame& a, const Frame& b, Json meta,
                       PcdFormat format) {
  CheckSceneName(scene);
  CheckOutputDir(out_dir);
  const fs::path target = fs::path(out_dir) / scene;
  if (fs::exists(target)) throw Error("scene " + target.string() + " already exists");
  static std::atomic<int> counter{0};
  const fs::path tmp =
      fs::path(out_dir) / ("." + scene + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
  try {
    fs::create_directory(tmp);
    SavePcd(a, (tmp / "A.pcd").string(), format);
    SavePcd(b, (tmp / "B.pcd").string(), format);
    meta["files"] = {{"A.pcd", {{"sha256", Sha256File((tmp / "A.pcd").string())}}},
                     {"B.pcd", {{"sha256", Sha256File((tmp / "B.pcd").string())}}}};
    SaveMeta(meta, (tmp / "meta.json").string());
    FsyncPath(tmp.string());
    // The scene appears complete or not at all, and never replaces an existing one.
    if (::renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, target.c_str(), RENAME_NOREPLACE) != 0)
      throw Error("cannot rename " + tmp.string() + " to " + target.string() + ": " + std::strerror(errno));
    FsyncPath(out_dir);
  } catch (...) {
    std::error_code ec;
    fs::remove_all(tmp, ec);
    throw;
  }
  return target.string();
}

std::string CapturePair(FrameSource& source, const std::string& out_dir, const PairOptions& options,
                        const Json& config) {
  options.Check();
  CheckOutputDir(out_dir);
  if (fs::exists(fs::path(out_dir) / options.scene))
    throw Error("scene " + (fs::path(out_dir) / options.scene).string() + " already exists");
  auto grab = [&](const char* which) {
    std::vector<SourceFrame> frames;
    for (int i = 0; i < options.average; ++i) {
      SourceFrame f;
      if (!source.Next(&f))
        throw Error(std::string("end of input before snapshot ") + which + " was complete (" +
                    std::to_string(frames.size()) + " of " + std::to_string(options.average) + " frames)");
      frames.push_back(std::move(f));
    }
    return MakeSnapshot(std::move(frames));
  };
  Snapshot a = grab("A");
  std::this_thread::sleep_for(std::chrono::milliseconds(options.gap_ms));
  Snapshot b = grab("B");
  Json meta = PairMeta(source.Describe(), options, a, b, config);
  return WriteScene(out_dir, options.scene, a.frame, b.frame, meta, options.format);
}

}  // namespace mdreg
