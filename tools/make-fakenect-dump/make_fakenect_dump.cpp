// make-fakenect-dump: turns organized 640x480 PCD frames into a dump that libfreenect's replay
// library (fakenect) plays back: INDEX.txt, r-TIME-TS.ppm (RGB), d-TIME-TS.pgm (11-bit raw
// disparity, host-order uint16), a-TIME-TS.dump (accelerometer/tilt records). The input frames are
// already registered to colour; they are kept so and the sidecar mdreg-fakenect.json says so
// (fakenect ignores extra files; mdreg-capture's freenect backend reads it).
#include <CLI/CLI.hpp>
#include <libfreenect.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "kinect_model.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/metadata.hpp"
#include "mdreg/pcd_io.hpp"

namespace fs = std::filesystem;

namespace {

void WriteFile(const fs::path& path, const std::string& header, const void* data, std::size_t bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw mdreg::Error("cannot write " + path.string());
  out << header;
  out.write(static_cast<const char*>(data), static_cast<std::streamsize>(bytes));
  if (!out) throw mdreg::Error("write failed (disk full?): " + path.string());
}

int Run(int argc, char** argv) {
  CLI::App app{"make-fakenect-dump: organized PCD frames -> fakenect dump (FAKENECT_PATH)"};
  std::string out_dir;
  std::vector<std::string> inputs;
  double fps = 30;
  int repeat = 1;
  double start_time_s = 1355495000.0;
  app.add_option("--out", out_dir, "dump directory (created; must be empty)")->required();
  app.add_option("--fps", fps,
                 "frame rate written into the file names, Hz (0: all frames at one time, "
                 "fakenect then plays at full speed)")
      ->capture_default_str();
  app.add_option("--repeat", repeat, "list the input sequence this many times (later copies are symlinks)")
      ->capture_default_str();
  app.add_option("--start-time", start_time_s, "time of the first frame, s since the epoch")->capture_default_str();
  app.add_option("inputs", inputs, "organized 640x480 PCD frames, in order")->required()->check(CLI::ExistingFile);
  CLI11_PARSE(app, argc, argv);
  if (fps < 0 || repeat < 1) throw mdreg::Error("--fps must be >= 0 and --repeat >= 1");

  fs::create_directories(out_dir);
  if (!fs::is_empty(out_dir)) throw mdreg::Error("dump directory " + out_dir + " is not empty");

  const mdreg::KinectDisparityModel model;
  mdreg::Intrinsics intrinsics;
  double fit_rms_px = -1;
  std::ofstream index(fs::path(out_dir) / "INDEX.txt");
  std::vector<std::string> first_names;  // per input: a, r, d file names of the first copy
  mdreg::Json sources = mdreg::Json::array();
  std::size_t unrepresentable = 0, valid_in = 0;
  const std::size_t n = inputs.size();
  for (int rep = 0; rep < repeat; ++rep) {
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t k = rep * n + i;
      const double t = start_time_s + (fps > 0 ? k / fps : 0.0);
      // Device clock in microseconds; with --fps 0 it still advances (at 30 Hz) so that names differ
      // and the capture sees increasing timestamps, while the TIME field fakenect sleeps on does not.
      const double clock_s = fps > 0 ? k / fps : k / 30.0;
      const auto ts = static_cast<std::uint32_t>(std::llround(clock_s * 1e6) & 0xffffffffu);
      char tail[64];
      std::snprintf(tail, sizeof(tail), "-%.6f-%u", t, ts);
      const std::string a = std::string("a") + tail + ".dump", r = std::string("r") + tail + ".ppm",
                        d = std::string("d") + tail + ".pgm";
      if (rep == 0) {
        mdreg::Frame f = mdreg::LoadPcd(inputs[i]);
        if (f.width != 640 || f.height != 480)
          throw mdreg::Error(inputs[i] + ": fakenect needs 640x480 frames, got " + std::to_string(f.width) + "x" +
                             std::to_string(f.height));
        if (i == 0 && !mdreg::FitIntrinsics(f, &intrinsics, &fit_rms_px))
          throw mdreg::Error(inputs[i] + ": too few valid points to fit intrinsics");
        std::vector<std::uint16_t> raw(f.Pixels());
        for (std::size_t p = 0; p < f.Pixels(); ++p) {
          raw[p] = f.IsValid(p) ? model.Raw(f.xyz[3 * p + 2]) : model.invalid_raw;
          if (f.IsValid(p)) {
            ++valid_in;
            if (raw[p] == model.invalid_raw) ++unrepresentable;
          }
        }
        freenect_raw_tilt_state tilt{};
        tilt.accelerometer_z = FREENECT_COUNTS_PER_G;  // level, at rest: 1 g along z
        tilt.tilt_status = TILT_STATUS_STOPPED;
        WriteFile(fs::path(out_dir) / a, "", &tilt, sizeof(tilt));
        WriteFile(fs::path(out_dir) / r, "P6 640 480 255\n", f.rgb.data(), f.rgb.size());
        WriteFile(fs::path(out_dir) / d, "P5 640 480 65535\n", raw.data(), raw.size() * sizeof(std::uint16_t));
        first_names.insert(first_names.end(), {a, r, d});
        sources.push_back({{"file", fs::absolute(inputs[i]).string()}, {"sha256", mdreg::Sha256File(inputs[i])}});
      } else {
        const std::string* src = &first_names[3 * i];
        fs::create_symlink(src[0], fs::path(out_dir) / a);
        fs::create_symlink(src[1], fs::path(out_dir) / r);
        fs::create_symlink(src[2], fs::path(out_dir) / d);
      }
      index << a << "\n" << r << "\n" << d << "\n";
    }
  }
  index.close();
  if (!index) throw mdreg::Error("cannot write INDEX.txt in " + out_dir);
  mdreg::Json side{{"schema", "mdreg.fakenect_dump"},
                   {"version", 1},
                   {"registered_to_color", true},
                   {"note", "depth is kept registered to colour (the input PCDs are); fakenect ignores this file"},
                   {"intrinsics", mdreg::IntrinsicsToJson(intrinsics)},
                   {"intrinsics_fit_rms_px", fit_rms_px},
                   {"timestamp_unit", "us"},
                   {"depth_model",
                    {{"formula", "z = 1 / (a raw + b)"},
                     {"a_per_raw", model.a_per_raw},
                     {"b_per_m", model.b_per_m},
                     {"invalid_raw", model.invalid_raw}}},
                   {"fps", fps},
                   {"repeat", repeat},
                   {"valid_points_in", valid_in},
                   {"valid_points_unrepresentable", unrepresentable},
                   {"sources", sources}};
  mdreg::AtomicWriteText((fs::path(out_dir) / "mdreg-fakenect.json").string(), side.dump(2) + "\n");
  std::cout << side.dump() << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return Run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "make-fakenect-dump: error: %s\n", e.what());
    return 1;
  }
}
