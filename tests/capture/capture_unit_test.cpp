// Unit tests of the capture library: scene names, protocol parsing, the Kinect raw model, median
// snapshots, temporal noise, atomic scene writes and the record queue.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <random>
#include <thread>

#include "daemon.hpp"
#include "kinect_model.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/metadata.hpp"
#include "mdreg/pcd_io.hpp"
#include "recorder.hpp"
#include "scene.hpp"
#include "test_data.hpp"

namespace fs = std::filesystem;

namespace mdreg {
namespace {

Frame Plane(float z, int w = 64, int h = 48) {
  Intrinsics in{50, 50, (w - 1) / 2.0, (h - 1) / 2.0};
  Frame f = Frame::Allocate(w, h, in);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      float* p = f.Point(u, v);
      p[2] = z;
      p[0] = static_cast<float>((u - in.cx) * z / in.fx);
      p[1] = static_cast<float>((v - in.cy) * z / in.fy);
      f.Color(u, v)[0] = static_cast<std::uint8_t>(u);
    }
  return f;
}

void ExpectRejected(const std::string& name, const std::string& message_part) {
  try {
    CheckSceneName(name);
    ADD_FAILURE() << "accepted bad name (" << name.size() << " bytes)";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(message_part), std::string::npos) << e.what();
  }
}

TEST(SceneName, RejectsEachDangerousForm) {
  ExpectRejected("..", "not a plain name");
  ExpectRejected(".", "not a plain name");
  ExpectRejected("a/b", "contains '/'");
  ExpectRejected("../etc", "contains '/'");
  ExpectRejected("/etc/passwd", "absolute path");
  ExpectRejected(std::string("a\0b", 3), "NUL");
  ExpectRejected("a\nb", "control character");
  ExpectRejected("a\tb", "control character");
  ExpectRejected("a\x1b[31m", "control character");
  ExpectRejected(std::string(129, 'a'), "over 128");
  ExpectRejected("", "empty");
  ExpectRejected(".hidden", "starts with '.'");
  ExpectRejected("a b", "only letters");
  EXPECT_NO_THROW(CheckSceneName(std::string(128, 'a')));
  EXPECT_NO_THROW(CheckSceneName("desk-01_take.2"));
}

TEST(Protocol, ParsesTheKnownCommands) {
  EXPECT_EQ(ParseCommand("status").kind, Command::kStatus);
  EXPECT_EQ(ParseCommand("stop").kind, Command::kStop);
  Command c = ParseCommand("snap desk1 250");
  EXPECT_EQ(c.kind, Command::kSnap);
  EXPECT_EQ(c.name, "desk1");
  EXPECT_EQ(c.gap_ms, 250);
  EXPECT_EQ(ParseCommand("snap desk1").gap_ms, -1);
  EXPECT_EQ(ParseCommand("record start").kind, Command::kRecordStart);
  EXPECT_EQ(ParseCommand("record start r1").name, "r1");
  EXPECT_EQ(ParseCommand("record stop").kind, Command::kRecordStop);
}

TEST(Protocol, RejectsMalformedRequests) {
  for (const std::string& bad : std::vector<std::string>{"",
                                                         "STATUS",
                                                         "status ",
                                                         " status",
                                                         "status now",
                                                         "snap",
                                                         "snap a  100",
                                                         "snap a 10x",
                                                         "snap a -5",
                                                         "snap a 99999999",
                                                         "snap a 1 2",
                                                         "snap .. ",
                                                         "snap ..",
                                                         "snap a/b",
                                                         "snap /abs",
                                                         "record",
                                                         "record go",
                                                         "record stop now",
                                                         "reboot",
                                                         std::string("snap a\0b", 8),
                                                         "snap a\x01",
                                                         "snap \xc3\xa9t\xc3\xa9",
                                                         "snap " + std::string(200, 'x'),
                                                         std::string(600, 's')})
    EXPECT_THROW(ParseCommand(bad), Error) << "accepted: " << bad;
  // A bad byte is named in hex (it was printed in decimal behind "0x": 0xff read "0x255").
  try {
    ParseCommand("snap a\xff");
    ADD_FAILURE() << "accepted a 0xff byte";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("the byte 0xff,"), std::string::npos) << e.what();
  }
}

TEST(KinectModel, RoundTripWithinHalfARawStep) {
  KinectDisparityModel m;
  for (double z = 0.45; z < 8.0; z += 0.0137) {
    const std::uint16_t raw = m.Raw(z);
    ASSERT_NE(raw, m.invalid_raw) << z;
    const double back = m.DepthM(raw);
    // Rounding in disparity: |1/back - 1/z| <= |a|/2.
    EXPECT_LE(std::fabs(1.0 / back - 1.0 / z), std::fabs(m.a_per_raw) / 2 + 1e-12) << z;
    EXPECT_LE(std::fabs(back - z), 0.5 * m.StepM(z) * 1.05) << z;
  }
  EXPECT_EQ(m.Raw(std::nan("")), m.invalid_raw);
  EXPECT_EQ(m.Raw(-1.0), m.invalid_raw);
  EXPECT_EQ(m.Raw(11.0), m.invalid_raw);  // beyond max_depth_m
  EXPECT_TRUE(std::isnan(m.DepthM(2047)));
  // Known points of the model: raw 0 is 1/b, monotone increasing depth with raw.
  EXPECT_NEAR(m.DepthM(0), 1.0 / m.b_per_m, 1e-12);
  EXPECT_LT(m.DepthM(500), m.DepthM(900));
}

TEST(KinectModel, DefaultRegistrationMovesAPlaneByTheBaseline) {
  KinectDefaultRegistration reg;
  const int w = 640, h = 480;
  std::vector<float> z(w * h, 2.0f);
  std::vector<std::uint8_t> rgb(w * h * 3, 7);
  Frame f = FrameFromDepthWithDefaultRegistration(w, h, z, rgb.data(), reg);
  // A fronto-parallel plane stays at z = 2 m; x moves by the baseline.
  const std::size_t i = f.Index(320, 240);
  ASSERT_TRUE(f.IsValid(i));
  EXPECT_NEAR(f.xyz[3 * i + 2], 2.0, 1e-6);
  const double x_expected = (320 - reg.color.cx) * 2.0 / reg.color.fx;
  EXPECT_NEAR(f.xyz[3 * i], x_expected, 2.0 / reg.depth.fx * 1.01);  // within a depth pixel
  EXPECT_GT(static_cast<double>(f.CountValid()) / f.Pixels(), 0.8);
}

TEST(Snapshot, MedianRejectsAnOutlierFrame) {
  Frame a = Plane(1.0f), b = Plane(1.002f), c = Plane(3.0f);
  Frame m = MedianFrame({&a, &b, &c});
  const std::size_t i = m.Index(10, 10);
  EXPECT_NEAR(m.xyz[3 * i + 2], 1.002f, 1e-6);
  // x follows z along the ray.
  EXPECT_NEAR(m.xyz[3 * i] / m.xyz[3 * i + 2], a.xyz[3 * i] / a.xyz[3 * i + 2], 1e-6);
  // A pixel valid in only one of three frames is invalid in the median.
  a.xyz[3 * i + 2] = kInvalidDepth;
  b.xyz[3 * i + 2] = kInvalidDepth;
  Frame m2 = MedianFrame({&a, &b, &c});
  EXPECT_FALSE(m2.IsValid(i));
}

TEST(Snapshot, TemporalNoiseBandsMeasureKnownDifferences) {
  Frame a = Plane(1.2f), b = Plane(1.2f);
  for (std::size_t i = 0; i < b.Pixels(); ++i) b.xyz[3 * i + 2] += (i % 2 ? 0.004f : -0.004f);
  Json n = TemporalNoise(a, b, 0.5);
  ASSERT_EQ(n["bands"].size(), 1u);
  EXPECT_DOUBLE_EQ(n["bands"][0]["z_min_m"].get<double>(), 1.0);
  EXPECT_NEAR(n["bands"][0]["median_abs_dz_m"].get<double>(), 0.004, 1e-5);
  EXPECT_NEAR(n["bands"][0]["p90_abs_dz_m"].get<double>(), 0.004, 1e-5);
  EXPECT_EQ(n["pixels_valid_in_both"].get<std::size_t>(), a.Pixels());
}

TEST(WriteScene, AppearsCompleteAndNeverOverwrites) {
  const std::string dir = test::TempDir("capture-write");
  Frame a = Plane(1.0f), b = Plane(1.01f);
  Json meta{{"intrinsics", IntrinsicsToJson(a.intrinsics)}, {"kind", "pair"}};
  const std::string path = WriteScene(dir, "s1", a, b, meta, PcdFormat::kBinaryCompressed);
  EXPECT_TRUE(fs::exists(path + "/A.pcd"));
  Json m = LoadMeta(path + "/meta.json");
  EXPECT_EQ(m["schema"], "mdreg.meta");
  EXPECT_EQ(m["version"], 1);
  EXPECT_EQ(m["files"]["B.pcd"]["sha256"], Sha256File(path + "/B.pcd"));
  EXPECT_NEAR(LoadPcd(path + "/B.pcd").xyz[2], 1.01f, 1e-6);
  EXPECT_THROW(WriteScene(dir, "s1", a, b, meta, PcdFormat::kBinary), Error);
  EXPECT_THROW(WriteScene(dir, "../s2", a, b, meta, PcdFormat::kBinary), Error);
  // No temporary directory is left behind.
  int entries = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    ++entries;
    EXPECT_EQ(e.path().filename(), "s1");
  }
  EXPECT_EQ(entries, 1);
  fs::remove_all(dir);
}

TEST(Recorder, CountsDropsInsteadOfBlocking) {
  const std::string dir = test::TempDir("capture-drops");
  RecordOptions o;
  o.scene = "r";
  o.queue_capacity = 2;
  o.writer_threads = 1;
  o.format = PcdFormat::kAscii;  // slow on purpose: the writer cannot keep up
  Frame f = Plane(1.5f, 320, 240);
  Recorder rec(dir, o, {{"intrinsics", IntrinsicsToJson(f.intrinsics)}, {"backend", "test"}}, {});
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 40; ++i) {
    SourceFrame s;
    s.frame = f;
    s.index = i;
    rec.Offer(s);
  }
  const double offer_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(offer_s, 0.5);  // offering never waited for the disk
  const RecordStats st = rec.Finish();
  EXPECT_EQ(st.offered, 40);
  EXPECT_GT(st.dropped, 0);
  EXPECT_EQ(st.written + st.dropped, 40);
  EXPECT_LE(st.queue_peak, 2u);
  Json m = LoadMeta(rec.Path() + "/meta.json");
  EXPECT_TRUE(m["complete"].get<bool>());
  EXPECT_EQ(m["frames"].size(), static_cast<std::size_t>(st.written));
  for (const auto& fr : m["frames"]) EXPECT_TRUE(fs::exists(rec.Path() + "/" + fr["file"].get<std::string>()));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mdreg
