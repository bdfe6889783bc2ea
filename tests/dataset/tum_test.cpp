// import-tum on a TUM-format sequence built here from the shared Kinect frames: known poses,
// timestamp jitter, comments, ground truth missing at the ends and in a gap; every bad input
// refused with its file and line and the catalogue left byte for byte as it was.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <sstream>
#include <tuple>

#include "catalogue_compare.hpp"
#include "mdreg/catalogue.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/pcd_io.hpp"
#include "mdreg/tum.hpp"
#include "png.hpp"
#include "test_data.hpp"

namespace fs = std::filesystem;

namespace mdreg {
namespace {

constexpr double kFactor = 5000;
constexpr double kT0 = 1305031102.0;  // a TUM-like epoch timestamp (s)
constexpr double kPeriod = 0.1;       // s between depth frames
constexpr int kFrames = 14;
constexpr int kComments = 3;     // comment lines at the top of every list, as TUM writes
constexpr int kGapFrame = 6;     // ground truth has a dropout around this frame
constexpr int kBeyondFrame = 9;  // its colour timestamp is 0.03 s off: no association

// The known trajectory, camera to world: a tilted base orientation turning at a constant rate
// about a fixed oblique axis, and a constant velocity. Slerp and linear interpolation reproduce
// it exactly between any two samples, so interpolated poses are known in closed form.
Eigen::Matrix4d TrueWorldFromCamera(double t) {
  const double s = t - kT0;
  const Eigen::Matrix3d base = (Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.2, -1, 0.4).normalized())).toRotationMatrix();
  const Eigen::Matrix3d turn =
      Eigen::AngleAxisd(0.35 * s, Eigen::Vector3d(0.3, 0.9, -0.2).normalized()).toRotationMatrix();
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = base * turn;
  T.topRightCorner<3, 1>() = Eigen::Vector3d(1.2, -0.4, 0.9) + s * Eigen::Vector3d(0.21, -0.08, 0.13);
  return T;
}

double DepthTime(int k) { return kT0 + k * kPeriod; }
// Colour jitter within 0.02 s (both signs, up to the limit) except for one frame beyond it.
double RgbTime(int k) {
  static const double jitter[] = {0.004, -0.011, 0.0195, -0.0195, 0.0, 0.007, -0.003, 0.012, -0.016};
  return DepthTime(k) + (k == kBeyondFrame ? 0.03 : jitter[k % 9]);
}

// The four shared Kinect frames, loaded once.
const std::vector<Frame>& Sources() {
  static const std::vector<Frame> frames = [] {
    std::vector<Frame> f;
    for (int i = 1; i <= 3; ++i) f.push_back(LoadPcd(test::GrabberPcd(i)));
    f.push_back(LoadPcd(test::MilkPcd()));
    return f;
  }();
  return frames;
}
const Frame& SourceOf(int k) { return Sources()[k % Sources().size()]; }

void WritePng(const std::string& path, const cv::Mat& image) { ASSERT_TRUE(cv::imwrite(path, image)) << path; }

cv::Mat DepthPng(const Frame& f) {
  cv::Mat d(f.height, f.width, CV_16UC1);
  for (int v = 0; v < f.height; ++v)
    for (int u = 0; u < f.width; ++u) {
      const float* p = f.Point(u, v);
      const bool valid = f.IsValid(f.Index(u, v));
      const double units = valid ? std::round(p[2] * kFactor) : 0;
      EXPECT_LT(units, 65536) << "depth beyond the 16-bit range";
      d.at<std::uint16_t>(v, u) = static_cast<std::uint16_t>(units);
    }
  return d;
}

cv::Mat ColourPng(const Frame& f) {
  cv::Mat c(f.height, f.width, CV_8UC3);
  for (int v = 0; v < f.height; ++v)
    for (int u = 0; u < f.width; ++u) {
      const std::uint8_t* rgb = f.Color(u, v);
      c.at<cv::Vec3b>(v, u) = cv::Vec3b(rgb[2], rgb[1], rgb[0]);  // OpenCV writes BGR
    }
  return c;
}

std::string Fixed(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6f", x);
  return buf;
}
std::string Full(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}

// The sequence: frames 0, 1 and the last two lie outside the ground truth; kGapFrame falls in a
// 0.1 s dropout; kBeyondFrame has no colour partner.
// distinct: every frame's colour differs (pixel (0, 0) holds the frame number), so no two frames
// are the same PNGs (the four sources repeat; identical frames are stored once, SCHEMA.md "Frames").
std::string MakeSequence(const std::string& tag, bool distinct = false) {
  const std::string root = test::TempDir(tag) + "/rgbd_dataset_test";
  fs::create_directories(root + "/rgb");
  fs::create_directories(root + "/depth");
  std::ofstream rgb(root + "/rgb.txt"), depth(root + "/depth.txt"), gt(root + "/groundtruth.txt");
  for (int i = 0; i < kComments; ++i) {
    rgb << "# colour images\n";
    depth << "# depth maps\n";
    gt << "# ground truth trajectory\n";
  }
  for (int k = 0; k < kFrames; ++k) {
    const std::string cname = "rgb/" + Fixed(RgbTime(k)) + ".png", dname = "depth/" + Fixed(DepthTime(k)) + ".png";
    cv::Mat colour = ColourPng(SourceOf(k));
    if (distinct) colour.at<cv::Vec3b>(0, 0) = cv::Vec3b(k, k, k);
    WritePng(root + "/" + cname, colour);
    WritePng(root + "/" + dname, DepthPng(SourceOf(k)));
    rgb << Fixed(RgbTime(k)) << " " << cname << "\n";
    depth << Fixed(DepthTime(k)) << " " << dname << "\n";
  }
  // 100 Hz poses, offset from the frames, from just after frame 1 to just before frame kFrames-2.
  for (double t = DepthTime(1) + 0.0237; t < DepthTime(kFrames - 2) - 0.021; t += 0.01) {
    if (std::abs(t - DepthTime(kGapFrame)) < 0.05) continue;
    const Eigen::Matrix4d T = TrueWorldFromCamera(t);
    const Eigen::Quaterniond q(Eigen::Matrix3d(T.topLeftCorner<3, 3>()));
    gt << Full(t) << " " << Full(T(0, 3)) << " " << Full(T(1, 3)) << " " << Full(T(2, 3)) << " " << Full(q.x()) << " "
       << Full(q.y()) << " " << Full(q.z()) << " " << Full(q.w()) << "\n";
  }
  return root;
}

void RemoveTree(const std::string& dir) {
  std::error_code ec;
  fs::remove_all(dir, ec);
}
// Removes a test's temporary directory when the test ends (also on a failed assertion).
struct RemoveAtEnd {
  std::string dir;
  ~RemoveAtEnd() { RemoveTree(dir); }
};

std::vector<int> UsableFrames() {
  std::vector<int> out;
  for (int k = 2; k < kFrames - 2; ++k)
    if (k != kGapFrame && k != kBeyondFrame) out.push_back(k);
  return out;
}

std::string Name(const std::string& prefix, int i, int j) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%s_%05d_%05d", prefix.c_str(), i, j);
  return buf;
}

std::string Encoded(const cv::Mat& image) {
  std::vector<uchar> buf;
  EXPECT_TRUE(cv::imencode(".png", image, buf));
  return std::string(buf.begin(), buf.end());
}
cv::Mat OpenCvDecoded(const std::string& bytes, int flags) {
  return cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data())), flags);
}

// The import's PNG decoding (libpng, png.hpp) gives what OpenCV's imdecode gave before it, to the
// bit, on the real frames: depth, colour, and colour with an alpha channel (dropped, not composed).
TEST(Png, DecodesTheRealFramesAsOpenCvDid) {
  for (int k = 0; k < 4; ++k) {
    const Frame& f = SourceOf(k);
    const std::string depth = Encoded(DepthPng(f));
    const cv::Mat want_depth = OpenCvDecoded(depth, cv::IMREAD_UNCHANGED);
    const std::vector<std::uint16_t> got_depth = DecodeGray16Png(depth, f.width, f.height, "depth.png");
    ASSERT_EQ(got_depth.size(), want_depth.total());
    EXPECT_TRUE(std::equal(got_depth.begin(), got_depth.end(), want_depth.ptr<std::uint16_t>(0))) << k;

    cv::Mat bgra;
    cv::Mat bgr = ColourPng(f);
    std::vector<cv::Mat> channels;
    cv::split(bgr, channels);
    cv::Mat alpha(f.height, f.width, CV_8UC1);
    for (int v = 0; v < f.height; ++v)
      for (int u = 0; u < f.width; ++u) alpha.at<std::uint8_t>(v, u) = static_cast<std::uint8_t>((u + 3 * v) % 256);
    channels.push_back(alpha);
    cv::merge(channels, bgra);
    for (const cv::Mat& image : {bgr, bgra}) {
      const std::string colour = Encoded(image);
      const cv::Mat want = OpenCvDecoded(colour, cv::IMREAD_COLOR);
      const std::vector<std::uint8_t> got = DecodeRgb8Png(colour, f.width, f.height, "rgb.png");
      ASSERT_EQ(got.size(), want.total() * 3);
      for (std::size_t i = 0; i < want.total(); ++i) {
        const cv::Vec3b& w = want.at<cv::Vec3b>(static_cast<int>(i));
        ASSERT_EQ(got[3 * i], w[2]) << k << " pixel " << i << " channels " << image.channels();
        ASSERT_EQ(got[3 * i + 1], w[1]) << k << " pixel " << i;
        ASSERT_EQ(got[3 * i + 2], w[0]) << k << " pixel " << i;
      }
      if (image.channels() == 3) {  // and what `export` writes reads back as the frame's colour
        EXPECT_EQ(DecodeRgb8Png(EncodeRgb8Png(got, f.width, f.height), f.width, f.height, "export.png"), got);
      }
    }
  }
}

TEST(Png, BadDataIsRefusedNamingTheFile) {
  const Frame& f = SourceOf(0);
  const std::string depth = Encoded(DepthPng(f));
  auto refused = [&](const std::string& bytes, int w, int h, const std::string& fragment) {
    try {
      DecodeGray16Png(bytes, w, h, "/data/d.png");
      ADD_FAILURE() << "accepted; expected " << fragment;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("/data/d.png: cannot be decoded ("), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  refused(depth.substr(0, depth.size() / 2), f.width, f.height, "truncated");
  std::string flipped = depth;
  flipped[depth.size() / 2] ^= 0x5a;  // inside the image data: its CRC (or the inflate) fails
  refused(flipped, f.width, f.height, "); expected a 16-bit grayscale PNG");
  refused(depth, f.width, f.height - 1, "not of the size");
  refused(Encoded(ColourPng(f)), f.width, f.height, "not a 16-bit grayscale image");
  EXPECT_THROW(DecodeRgb8Png(depth, f.width, f.height, "c.png"), Error);
  const std::vector<std::uint8_t> rgb(static_cast<std::size_t>(f.width) * f.height * 3 - 1, 0);
  try {
    EncodeRgb8Png(rgb, f.width, f.height);
    ADD_FAILURE() << "a buffer one byte short was encoded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("921599 bytes for a 640x480 RGB image"), std::string::npos) << e.what();
  }
}

TEST(TumAssociation, ClosestPairsFirstEachFrameOnce) {
  // Closest first: colour 1 takes depth 0 (3 ms), so colour 0 pairs with depth 1 (20 ms, the limit).
  auto p = AssociateTimestamps({0.0, 0.015}, {0.012, 0.02}, 0.02);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[0], std::make_pair(std::size_t(0), std::size_t(1)));
  EXPECT_EQ(p[1], std::make_pair(std::size_t(1), std::size_t(0)));
  // Beyond the limit nothing pairs; one depth frame serves only one colour frame.
  EXPECT_TRUE(AssociateTimestamps({0.0}, {0.0201}, 0.02).empty());
  p = AssociateTimestamps({0.0, 0.001}, {0.0005}, 0.02);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p[0].first, 0u);  // the tie at 0.5 ms goes to the earlier colour frame
}

// The association rule spelled out: every pair within max_dt, closest first (ties by index), each
// frame once (what AssociateTimestamps did with a sort of all candidates before issue 23).
std::vector<std::pair<std::size_t, std::size_t>> AllPairsClosestFirst(const std::vector<double>& a,
                                                                      const std::vector<double>& b, double max_dt) {
  std::vector<std::tuple<double, std::size_t, std::size_t>> candidates;
  for (std::size_t i = 0; i < a.size(); ++i)
    for (std::size_t j = 0; j < b.size(); ++j)
      if (std::abs(a[i] - b[j]) <= max_dt) candidates.emplace_back(std::abs(a[i] - b[j]), i, j);
  std::sort(candidates.begin(), candidates.end());
  std::vector<char> used_a(a.size(), 0), used_b(b.size(), 0);
  std::vector<std::pair<std::size_t, std::size_t>> out;
  for (const auto& [dt, i, j] : candidates) {
    if (used_a[i] || used_b[j]) continue;
    used_a[i] = used_b[j] = 1;
    out.emplace_back(i, j);
  }
  std::sort(out.begin(), out.end());
  return out;
}

TEST(TumAssociation, SamePairsAsClosestFirstOverAllPairs) {
  std::mt19937 rng(23);
  std::uniform_int_distribution<int> size(0, 40), step_ms(1, 30);
  for (int trial = 0; trial < 2000; ++trial) {
    // Timestamps on a 1 ms grid in [1, 2) s, so that ties (equal times, equal gaps) happen often.
    auto list = [&] {
      std::vector<double> t;
      int ms = step_ms(rng);
      for (int k = size(rng); k > 0 && ms < 1000; --k, ms += step_ms(rng)) t.push_back(1 + ms / 1000.0);
      return t;
    };
    const std::vector<double> a = list(), b = list();
    for (double max_dt : {0.0, 0.005, 0.02})
      ASSERT_EQ(AssociateTimestamps(a, b, max_dt), AllPairsClosestFirst(a, b, max_dt)) << "trial " << trial;
  }
}

TEST(TumAssociation, AMillionFramesAreQuick) {
  // Issue 23: 10^6 colour and depth frames 1e-7 s apart, each within 0.02 s of 200000 others.
  const std::size_t n = 1000000;
  std::vector<double> rgb(n), depth(n);
  for (std::size_t k = 0; k < n; ++k) depth[k] = 100 + k * 1e-7, rgb[k] = depth[k] + 5e-8;
  const auto t0 = std::chrono::steady_clock::now();
  const auto pairs = AssociateTimestamps(rgb, depth, 0.02);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(pairs.size(), n);
  EXPECT_LT(seconds, 5) << "O(n log n) expected";
}

TEST(TumImport, KnownPosesDepthAndColourAndSkippedFrames) {
  const std::string root = MakeSequence("tum-known");
  const RemoveAtEnd cleanup{fs::path(root).parent_path().string()};
  const std::string cat = cleanup.dir + "/c.h5";
  TumImportOptions o;
  o.catalogue = cat;
  o.root = root;
  o.pairs_gap = 2;
  const TumImportResult r = ImportTum(o);
  const std::vector<int> usable = UsableFrames();
  EXPECT_EQ(r.rgb_frames, std::size_t(kFrames));
  EXPECT_EQ(r.depth_frames, std::size_t(kFrames));
  EXPECT_EQ(r.associated, std::size_t(kFrames - 1));
  EXPECT_EQ(r.unmatched_rgb, 1u);
  EXPECT_EQ(r.unmatched_depth, 1u);
  EXPECT_EQ(r.skipped_outside_gt, 4u);
  EXPECT_EQ(r.skipped_gt_gap, 1u);
  EXPECT_EQ(r.usable_frames, usable.size());
  EXPECT_EQ(r.intrinsics_source, "ros");
  EXPECT_EQ(r.width, 640);
  EXPECT_EQ(r.height, 480);

  std::vector<std::string> expected;
  for (std::size_t i = 0; i + 2 < usable.size(); ++i)
    expected.push_back(Name("rgbd_dataset_test", usable[i], usable[i + 2]));
  EXPECT_EQ(r.scenes, expected);
  Catalogue c = Catalogue::Open(cat);
  EXPECT_EQ(c.Scenes(), expected);
  for (std::size_t n = 0; n < expected.size(); ++n) {
    const int ka = usable[n], kb = usable[n + 2];
    const SceneRecord s = c.LoadScene(expected[n]);
    EXPECT_EQ(s.gt, GroundTruth::kMocap);
    EXPECT_EQ(s.b_origin, "captured");
    const Eigen::Matrix4d truth = TrueWorldFromCamera(DepthTime(kb)).inverse() * TrueWorldFromCamera(DepthTime(ka));
    EXPECT_LT((s.T_b_from_a - truth).cwiseAbs().maxCoeff(), 1e-9) << expected[n];
    EXPECT_GT(Eigen::AngleAxisd(Eigen::Matrix3d(truth.topLeftCorner<3, 3>())).angle(), 0.05);  // non-trivial
    const Json& tum = s.meta.at("tum");
    EXPECT_NEAR(tum.at("a").at("rgb_minus_depth_s").get<double>(), RgbTime(ka) - DepthTime(ka), 1e-6);
    EXPECT_LE(tum.at("a").at("gt_interpolation").at("nearest_sample_s").get<double>(), 0.02);
    EXPECT_EQ(tum.at("a").at("depth").at("line").get<int>(), kComments + ka + 1);
    // Depth exact to the factor's quantisation, invalid where the source was; colour at the same pixel.
    for (const auto& [frame, k] : {std::make_pair(&s.a, ka), std::make_pair(&s.b, kb)}) {
      const Frame& src = SourceOf(k);
      const Intrinsics& in = frame->intrinsics;
      std::size_t valid = 0, bad = 0;
      for (int v = 0; v < src.height; ++v)
        for (int u = 0; u < src.width; ++u) {
          const std::size_t i = src.Index(u, v);
          const float* p = frame->Point(u, v);
          if (std::memcmp(frame->Color(u, v), src.Color(u, v), 3) != 0) ++bad;
          if (!src.IsValid(i)) {
            if (!std::isnan(p[0]) || !std::isnan(p[1]) || !std::isnan(p[2])) ++bad;
            continue;
          }
          ++valid;
          const double z = src.Point(u, v)[2];
          if (std::abs(p[2] - z) > 0.5 / kFactor + 1e-6) ++bad;
          if (std::abs(p[0] - (u - in.cx) * p[2] / in.fx) > 1e-6 || std::abs(p[1] - (v - in.cy) * p[2] / in.fy) > 1e-6)
            ++bad;
        }
      EXPECT_GT(valid, 100000u);
      EXPECT_EQ(bad, 0u) << expected[n] << " frame " << k;
    }
  }
}

// The same scenes written as before frames were shared: A and B stored in each scene.
std::uintmax_t UnsharedBytes(const std::string& from, const std::string& to) {
  Catalogue c = Catalogue::Open(from);
  CatalogueEditor e(to);
  for (const std::string& name : c.Scenes()) {
    e.AddScene(c.LoadScene(name));  // LoadScene leaves the frame keys empty
    e.AddPairSample(name);
  }
  e.Commit();
  return Catalogue::Open(to).StoredBytes();
}

TEST(TumImport, GapOneStoresEachFrameOnce) {
  const std::string root = MakeSequence("tum-once", /*distinct=*/true);
  const RemoveAtEnd cleanup{fs::path(root).parent_path().string()};
  TumImportOptions o;
  o.catalogue = cleanup.dir + "/c.h5";
  o.root = root;
  const TumImportResult r = ImportTum(o);
  const std::size_t frames = UsableFrames().size(), pairs = frames - 1;
  ASSERT_EQ(r.scenes.size(), pairs);
  EXPECT_EQ(r.frames_stored, frames);
  EXPECT_EQ(Catalogue::Open(o.catalogue).StoredFrames(), frames);
  // Before: two frames a pair. Now one frame a pair (plus one): the file is 8/14 of that, plus
  // what every scene has besides its frames.
  const std::uintmax_t shared = Catalogue::Open(o.catalogue).StoredBytes();
  const std::uintmax_t unshared = UnsharedBytes(o.catalogue, cleanup.dir + "/unshared.h5");
  EXPECT_EQ(Catalogue::Open(cleanup.dir + "/unshared.h5").StoredFrames(), 2 * pairs);
  EXPECT_LT(shared, 0.62 * unshared) << shared << " bytes shared, " << unshared << " unshared";
  EXPECT_GT(shared, 0.5 * unshared) << "fewer bytes than one frame a pair";
  // Scene (i, i+1)'s B is scene (i+1, i+2)'s A, pixel for pixel, and both read as imported.
  Catalogue c = Catalogue::Open(o.catalogue);
  for (std::size_t n = 0; n + 1 < pairs; ++n) {
    const SceneRecord s = c.LoadScene(r.scenes[n]), next = c.LoadScene(r.scenes[n + 1]);
    EXPECT_EQ(s.b.rgb, next.a.rgb);
    EXPECT_EQ(0, std::memcmp(s.b.xyz.data(), next.a.xyz.data(), s.b.xyz.size() * sizeof(float)));
    EXPECT_EQ(s.meta.at("tum").at("b").at("frame"), next.meta.at("tum").at("a").at("frame"));
  }
}

TEST(TumImport, AnotherGapReusesTheStoredFrames) {
  const std::string root = MakeSequence("tum-gaps", /*distinct=*/true);
  const RemoveAtEnd cleanup{fs::path(root).parent_path().string()};
  TumImportOptions o;
  o.catalogue = cleanup.dir + "/c.h5";
  o.root = root;
  ImportTum(o);
  const std::uintmax_t one_gap = Catalogue::Open(o.catalogue).StoredBytes();
  const std::size_t frames = UsableFrames().size();
  o.pairs_gap = 3;
  const TumImportResult r = ImportTum(o);
  EXPECT_EQ(r.scenes.size(), frames - 3);
  EXPECT_EQ(r.frames_stored, 0u);
  Catalogue c = Catalogue::Open(o.catalogue);
  EXPECT_EQ(c.StoredFrames(), frames);
  // The new scenes cost their own small datasets, not a frame (one frame is one_gap / frames).
  EXPECT_LT(Catalogue::Open(o.catalogue).StoredBytes() - one_gap, one_gap / frames) << "bytes added by the second gap";
  // Another depth factor makes other points: new frames, and the old ones read as before.
  o.pairs_gap = 1;
  o.depth_factor = 4000;
  o.scene_prefix = "factor4000";
  o.max_pairs = 1;
  EXPECT_EQ(ImportTum(o).frames_stored, 2u);
  Catalogue d = Catalogue::Open(o.catalogue);
  EXPECT_EQ(d.StoredFrames(), frames + 2);
  const SceneRecord a = d.LoadScene(r.scenes[0]),
                    b = d.LoadScene(Name("factor4000", UsableFrames()[0], UsableFrames()[1]));
  EXPECT_EQ(a.a.rgb, b.a.rgb);
  const std::size_t z = 3 * (240 * 640 + 320) + 2;
  ASSERT_TRUE(std::isfinite(a.a.xyz[z]));
  EXPECT_NEAR(b.a.xyz[z], a.a.xyz[z] * 5000 / 4000, 1e-6);
}

// Runs the import and expects a refusal whose message holds every one of `needles`, with the
// catalogue byte for byte as before.
void ExpectRefused(const TumImportOptions& o, const std::vector<std::string>& needles) {
  const bool existed = fs::exists(o.catalogue);
  const std::string before = existed ? ReadText(o.catalogue) : "";
  try {
    ImportTum(o);
    ADD_FAILURE() << "accepted; expected an error with " << needles.front();
  } catch (const Error& e) {
    for (const std::string& n : needles) EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << e.what();
  }
  ASSERT_EQ(fs::exists(o.catalogue), existed);
  if (existed) {
    EXPECT_TRUE(ReadText(o.catalogue) == before) << "catalogue changed";
  }
  for (const auto& entry : fs::directory_iterator(fs::path(o.catalogue).parent_path()))
    EXPECT_EQ(entry.path().filename().string().find(".tmp-"), std::string::npos) << "left " << entry.path();
}

void Rewrite(const std::string& path, const std::function<std::string(std::string)>& edit) {
  const std::string text = edit(ReadText(path));
  std::ofstream(path, std::ios::trunc) << text;
}
std::string ReplaceLine(std::string text, int line, const std::string& with) {
  std::size_t at = 0;
  for (int i = 1; i < line; ++i) at = text.find('\n', at) + 1;
  const std::size_t end = text.find('\n', at);
  return text.replace(at, end - at, with);
}
std::string LineOf(const std::string& text, int line) {
  std::istringstream in(text);
  std::string s;
  for (int i = 0; i < line; ++i) std::getline(in, s);
  return s;
}

class TumBadInput : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { good_ = new std::string(MakeSequence("tum-bad")); }
  static void TearDownTestSuite() {
    RemoveTree(fs::path(*good_).parent_path().string());
    delete good_;
  }
  void TearDown() override { RemoveTree(dir_); }
  void SetUp() override {
    dir_ = test::TempDir("tum-bad-case");
    root_ = dir_ + "/seq";
    fs::copy(*good_, root_, fs::copy_options::recursive);
    cat_ = dir_ + "/c.h5";
    TumImportOptions first;  // an existing catalogue that must survive every refusal
    first.catalogue = cat_;
    first.root = root_;
    first.scene_prefix = "first";
    first.max_pairs = 1;
    ImportTum(first);
    o_.catalogue = cat_;
    o_.root = root_;
  }
  int DepthLine(int k) const { return kComments + k + 1; }
  std::string DepthFile(int k) const { return root_ + "/depth/" + Fixed(DepthTime(k)) + ".png"; }
  static std::string* good_;
  std::string dir_, root_, cat_;
  TumImportOptions o_;
};
std::string* TumBadInput::good_ = nullptr;

TEST_F(TumBadInput, MissingListFile) {
  fs::remove(root_ + "/groundtruth.txt");
  ExpectRefused(o_, {root_ + "/groundtruth.txt", "missing"});
}

TEST_F(TumBadInput, MalformedLines) {
  const std::string gt = root_ + "/groundtruth.txt";
  const std::string original = ReadText(gt);
  const std::string line5 = LineOf(original, 5);
  Rewrite(gt, [&](std::string t) { return ReplaceLine(t, 5, line5.substr(0, line5.rfind(' '))); });
  ExpectRefused(o_, {gt + ":5:", "7 fields", "timestamp tx ty tz qx qy qz qw"});
  Rewrite(gt, [&](std::string) { return ReplaceLine(original, 6, LineOf(original, 6) + "x"); });
  ExpectRefused(o_, {gt + ":6:", "not a number"});
  const std::string stamp7 = LineOf(original, 7).substr(0, LineOf(original, 7).find(' '));
  Rewrite(gt, [&](std::string) { return ReplaceLine(original, 7, stamp7 + " 0 0 0 nan 0 0 1"); });
  ExpectRefused(o_, {gt + ":7:", "'nan' is not a number"});
  Rewrite(gt, [&](std::string) { return ReplaceLine(original, 7, stamp7 + " 0 0 0 0.5 0 0 0.5"); });
  ExpectRefused(o_, {gt + ":7:", "norm"});
  const std::string depth = root_ + "/depth.txt";
  Rewrite(depth, [&](std::string t) { return ReplaceLine(t, DepthLine(3), "13050311O2.3 depth/x.png"); });
  ExpectRefused(o_, {depth + ":" + std::to_string(DepthLine(3)) + ":", "timestamp"});
}

TEST_F(TumBadInput, NonIncreasingTimestamps) {
  const std::string rgb = root_ + "/rgb.txt";
  const std::string text = ReadText(rgb);
  const int a = kComments + 5, b = kComments + 6;
  Rewrite(rgb, [&](std::string t) { return ReplaceLine(ReplaceLine(t, a, LineOf(text, b)), b, LineOf(text, a)); });
  ExpectRefused(o_, {rgb + ":" + std::to_string(b) + ":", "must increase"});
}

TEST_F(TumBadInput, PngOfWrongBitDepthOrSize) {
  const int k = UsableFrames().front();
  const std::string line = "depth.txt:" + std::to_string(DepthLine(k));
  cv::Mat d8(480, 640, CV_8UC1, cv::Scalar(50));
  WritePng(DepthFile(k), d8);
  ExpectRefused(o_, {DepthFile(k), line, "8-bit grayscale PNG, expected 16-bit"});
  cv::Mat small(240, 320, CV_16UC1, cv::Scalar(5000));
  WritePng(DepthFile(k), small);
  ExpectRefused(o_, {DepthFile(k), line, "320x240 PNG, expected 640x480"});
  WritePng(DepthFile(k), DepthPng(SourceOf(k)));
  const std::string colour = root_ + "/rgb/" + Fixed(RgbTime(k)) + ".png";
  WritePng(colour, cv::Mat(480, 640, CV_16UC3, cv::Scalar(1, 2, 3)));
  ExpectRefused(o_, {colour, "rgb.txt:" + std::to_string(kComments + k + 1), "16-bit RGB PNG, expected 8-bit"});
  std::ofstream(colour, std::ios::trunc) << "not a png";
  ExpectRefused(o_, {colour, "not a PNG"});
  fs::remove(colour);
  ExpectRefused(o_, {colour, "rgb.txt:" + std::to_string(kComments + k + 1), "no such file"});
}

TEST_F(TumBadInput, DepthFactorAndOptions) {
  for (double f : {0.0, -5000.0, std::nan("")}) {
    o_.depth_factor = f;
    ExpectRefused(o_, {"--depth-factor must be > 0"});
  }
  o_.depth_factor = 5000;
  o_.intrinsics = "525,525,319.5";
  ExpectRefused(o_, {"--intrinsics '525,525,319.5'"});
  o_.intrinsics = "fr4";
  ExpectRefused(o_, {"--intrinsics 'fr4'"});
  o_.intrinsics = "";
  o_.pairs_gap = 0;
  ExpectRefused(o_, {"--pairs-gap"});
  o_.pairs_gap = 1;
  o_.scene_prefix = "first";  // the scene made in SetUp
  ExpectRefused(o_, {"scene 'first_00002_00003' already exists"});
}

TEST_F(TumBadInput, NoAssociablePairs) {
  Rewrite(root_ + "/rgb.txt", [&](std::string) {
    // Shifted by 45 ms: every colour frame is more than 0.02 s from every depth frame.
    std::string t = "# shifted\n";
    for (int k = 0; k < kFrames; ++k) t += Fixed(RgbTime(k) + 0.045) + " rgb/" + Fixed(RgbTime(k)) + ".png\n";
    return t;
  });
  ExpectRefused(o_, {root_ + "/rgb.txt", root_ + "/depth.txt", "no associable pair"});
}

TEST_F(TumBadInput, NoGroundTruthNearTheFrames) {
  std::ofstream(root_ + "/groundtruth.txt", std::ios::trunc) << "# only far from every frame\n"
                                                             << Fixed(kT0 + 100) << " 0 0 0 0 0 0 1\n"
                                                             << Fixed(kT0 + 101) << " 0 0 0 0 0 0 1\n";
  ExpectRefused(o_, {root_ + "/groundtruth.txt", "only 0 of 13 associated frames", "13 outside its time range"});
  fs::remove(cat_);  // and with no catalogue, none is created
  ExpectRefused(o_, {"only 0 of 13"});
}

TEST_F(TumBadInput, StoppedImportWritesNothing) {
  const std::string before = ReadText(cat_);
  std::vector<std::size_t> seen;
  const TumImportResult r = ImportTum(o_, [&](std::size_t done, std::size_t total) {
    EXPECT_EQ(total, UsableFrames().size() - 1);
    seen.push_back(done);
    return done < 2;
  });
  EXPECT_FALSE(r.completed);
  EXPECT_TRUE(r.scenes.empty()) << "two were made, then discarded: none is reported as written";
  EXPECT_EQ(r.frames_stored, 0u);
  EXPECT_EQ(seen, (std::vector<std::size_t>{1, 2}));
  EXPECT_TRUE(ReadText(cat_) == before) << "catalogue changed";
  for (const auto& entry : fs::directory_iterator(dir_))
    EXPECT_EQ(entry.path().filename().string().find(".tmp-"), std::string::npos) << "left " << entry.path();
}

TEST_F(TumBadInput, Eth3dCalibrationFile) {
  std::ofstream(root_ + "/calibration.txt") << "# fx fy cx cy\n520 521.5 321 241.25\n";
  o_.scene_prefix = "eth";
  o_.max_pairs = 1;
  const TumImportResult r = ImportTum(o_);
  EXPECT_EQ(r.intrinsics_source, "calibration.txt");
  EXPECT_EQ(r.intrinsics.fy, 521.5);
  EXPECT_EQ(Catalogue::Open(cat_).LoadScene("eth_00002_00003", false).a.intrinsics.cx, 321);
  std::ofstream(root_ + "/calibration.txt", std::ios::trunc) << "520 521.5 321\n";
  o_.replace = true;
  ExpectRefused(o_, {root_ + "/calibration.txt:1:", "expected 'fx fy cx cy'"});
}

TEST_F(TumBadInput, WindowsLineEndingsAndReplace) {
  for (const char* list : {"/rgb.txt", "/depth.txt", "/groundtruth.txt"})
    Rewrite(root_ + list, [](std::string t) {
      std::string out;
      for (char c : t) out += c == '\n' ? std::string("\r\n") : std::string(1, c);
      return out;
    });
  o_.scene_prefix = "first";
  o_.max_pairs = 2;
  o_.replace = true;  // first_00002_00003 from SetUp is replaced, first_00003_00004 added
  EXPECT_EQ(ImportTum(o_).scenes, (std::vector<std::string>{"first_00002_00003", "first_00003_00004"}));
  const Catalogue c = Catalogue::Open(cat_);
  EXPECT_EQ(c.Scenes().size(), 2u);
  const Eigen::Matrix4d truth = TrueWorldFromCamera(DepthTime(3)).inverse() * TrueWorldFromCamera(DepthTime(2));
  EXPECT_LT((c.LoadScene("first_00002_00003", false).T_b_from_a - truth).cwiseAbs().maxCoeff(), 1e-9);
}

TEST_F(TumBadInput, ListsAreStreamedWithinTheirLimits) {
  const std::string depth = root_ + "/depth.txt";
  const int lines = kComments + kFrames;
  std::ofstream(depth, std::ios::app) << "1305031200.0 depth/" << std::string(kTumMaxLineBytes, 'x') << "\n";
  ExpectRefused(o_, {depth + ":" + std::to_string(lines + 1) + ":", "line longer than 4096 bytes"});
  const std::string rgb = root_ + "/rgb.txt";
  fs::resize_file(rgb, kTumMaxListBytes + 1);  // sparse: no disk space, and nothing read
  ExpectRefused(o_, {rgb + ": " + std::to_string(kTumMaxListBytes + 1) + " bytes", "larger than the 268435456"});
}

TEST_F(TumBadInput, ListedFilesMustStayInsideTheRoot) {
  const std::string rgb = root_ + "/rgb.txt";
  const std::string text = ReadText(rgb);
  const int line = kComments + UsableFrames().front() + 1;
  const std::string stamp = LineOf(text, line).substr(0, LineOf(text, line).find(' '));
  const std::string outside = dir_ + "/outside.png",
                    real = root_ + "/rgb/" + Fixed(RgbTime(UsableFrames().front())) + ".png";
  fs::copy_file(real, outside);
  const std::string where = rgb + ":" + std::to_string(line);
  for (const std::string& name : {std::string("rgb/../../outside.png"), outside}) {
    Rewrite(rgb, [&](std::string) { return ReplaceLine(text, line, stamp + " " + name); });
    ExpectRefused(o_, {where, "outside the sequence directory", "--allow-outside-root"});
  }
  // A link inside the root that leads out of it, as listed or as a directory on the way.
  fs::create_symlink(outside, root_ + "/rgb/link.png");
  Rewrite(rgb, [&](std::string) { return ReplaceLine(text, line, stamp + " rgb/link.png"); });
  ExpectRefused(o_, {where, "outside the sequence directory"});
  fs::create_directory_symlink(dir_, root_ + "/up");
  Rewrite(rgb, [&](std::string) { return ReplaceLine(text, line, stamp + " up/outside.png"); });
  ExpectRefused(o_, {where, "outside the sequence directory"});
  o_.allow_outside_root = true;
  o_.scene_prefix = "out";
  o_.max_pairs = 1;
  EXPECT_EQ(ImportTum(o_).scenes.size(), 1u);
  // A link that stays inside is read without the switch.
  o_.allow_outside_root = false;
  o_.replace = true;
  fs::remove(root_ + "/rgb/link.png");
  fs::create_symlink(real, root_ + "/rgb/link.png");
  Rewrite(rgb, [&](std::string) { return ReplaceLine(text, line, stamp + " rgb/link.png"); });
  EXPECT_EQ(ImportTum(o_).scenes.size(), 1u);
}

TEST_F(TumBadInput, GroundTruthBeyondItsBoundIsRefused) {
  // Issue 23: +-1.7e308 gave T_b_from_a with inf, imported and verified as OK.
  const std::string gt = root_ + "/groundtruth.txt";
  const std::string original = ReadText(gt);
  const std::string stamp = LineOf(original, 8).substr(0, LineOf(original, 8).find(' '));
  for (const char* x : {"1.7e308", "-1.7e308", "1000000.5"}) {
    Rewrite(gt, [&](std::string) { return ReplaceLine(original, 8, stamp + " 0 " + x + " 0 0 0 0 1"); });
    ExpectRefused(o_, {gt + ":8:", "position y", "beyond +-1e+06 m"});
  }
}

// The library call writes what the command line writes: the same scenes, frames, pair samples and
// metadata (the command line the library is given is the one the tool records), with progress per
// pair.
TEST(TumCli, LibraryWritesWhatTheCommandLineWrites) {
  const test::OneFileCatalogues one_file;  // copied and renamed as files
  const std::string root = MakeSequence("tum-same");
  const RemoveAtEnd cleanup{fs::path(root).parent_path().string()};
  const std::string cat = cleanup.dir + "/c.h5", cli = cleanup.dir + "/cli.h5", empty = cleanup.dir + "/empty.h5";
  {
    CatalogueEditor editor(empty);  // one catalogue (its id and creation time) for both
    editor.Commit();
  }
  fs::copy_file(empty, cat);
  const std::string command = test::BinDir() + "/mdreg-dataset import-tum --catalogue " + cat + " --root " + root +
                              " --scene-prefix tum --max-pairs 3 --intrinsics fr1 --quiet";
  ASSERT_EQ(std::system((command + " >" + cleanup.dir + "/log 2>&1").c_str()), 0) << ReadText(cleanup.dir + "/log");
  fs::rename(cat, cli);  // the library writes the same path, so that the recorded command is the same
  fs::copy_file(empty, cat);
  TumImportOptions o;
  o.catalogue = cat;
  o.root = root;
  o.scene_prefix = "tum";
  o.max_pairs = 3;
  o.intrinsics = "fr1";
  o.command_line = command;
  std::vector<std::size_t> seen;
  const TumImportResult r = ImportTum(o, [&](std::size_t done, std::size_t total) {
    EXPECT_EQ(total, 3u);
    seen.push_back(done);
    return true;
  });
  EXPECT_TRUE(r.completed);
  EXPECT_EQ(seen, (std::vector<std::size_t>{1, 2, 3}));
  EXPECT_EQ(r.scenes.size(), 3u);
  test::ExpectSameCatalogue(cat, cli);
}

// The command line end to end: import, rotate on top of the measured motion, verify, evaluate;
// results keep the mocap kind.
TEST(TumCli, ImportRotateVerifyEvaluate) {
  const std::string root = MakeSequence("tum-cli");
  const RemoveAtEnd cleanup{fs::path(root).parent_path().string()};
  const std::string dir = cleanup.dir, cat = dir + "/c.h5", bin = test::BinDir();
  auto run = [&](const std::string& cmd) {
    const int rc = std::system((cmd + " >" + dir + "/log 2>&1").c_str());
    return std::make_pair(rc, ReadText(dir + "/log"));
  };
  auto [rc, log] = run(bin + "/mdreg-dataset import-tum --catalogue " + cat + " --root " + root +
                       " --scene-prefix tum --max-pairs 2 --intrinsics fr1");
  ASSERT_EQ(rc, 0) << log;
  EXPECT_NE(log.find("skipped 4 frames outside the ground truth's time range and 1 with no pose within 0.02 s"),
            std::string::npos)
      << log;
  EXPECT_NE(log.find("(1 colour and 1 depth frames unmatched)"), std::string::npos) << log;
  EXPECT_NE(log.find("2 scene(s) added"), std::string::npos) << log;
  std::tie(rc, log) =
      run(bin + "/mdreg-dataset import-tum --catalogue " + cat + " --root " + root + " --depth-factor 0");
  EXPECT_NE(rc, 0);
  EXPECT_NE(log.find("--depth-factor must be > 0"), std::string::npos) << log;
  std::tie(rc, log) = run(bin + "/mdreg-dataset rotate --catalogue " + cat + " --rotations 0,20 --quiet");
  ASSERT_EQ(rc, 0) << log;
  const Catalogue c = Catalogue::Open(cat);
  ASSERT_EQ(c.Samples().size(), 2u * 3);  // per scene: its pair sample and two rotations
  for (const SampleInfo& s : c.Samples()) {
    EXPECT_EQ(s.gt, GroundTruth::kMocap);
    const SampleRecord rec = c.LoadSample(s.scene, s.name);
    if (s.kind == SampleKind::kPair) {  // written by the import: B as captured, the mocap motion
      EXPECT_EQ(s.name, "pair");
      EXPECT_TRUE(rec.T_sample_from_a == c.LoadScene(s.scene, false).T_b_from_a) << s.Id();
      continue;
    }
    EXPECT_EQ(s.kind, SampleKind::kPairRotation) << s.Id() << ": rotated real motion is not in-plane";
    const Eigen::Matrix4d expected =
        (Eigen::Matrix4d() << std::cos(s.rotation_deg * M_PI / 180), -std::sin(s.rotation_deg * M_PI / 180), 0, 0,
         std::sin(s.rotation_deg * M_PI / 180), std::cos(s.rotation_deg * M_PI / 180), 0, 0, 0, 0, 1, 0, 0, 0, 0, 1)
            .finished() *
        c.LoadScene(s.scene, false).T_b_from_a;
    EXPECT_LT((rec.T_sample_from_a - expected).cwiseAbs().maxCoeff(), 1e-12) << s.Id();
  }
  std::tie(rc, log) = run(bin + "/mdreg-dataset verify --catalogue " + cat);
  EXPECT_EQ(rc, 0) << log;
#ifdef MDREG_TEST_HAVE_EVAL  // the evaluator is an optional part of the build (MDREG_BUILD_EVAL)
  std::tie(rc, log) = run(bin + "/mdreg-eval --catalogue " + cat + " --out " + dir +
                          "/r --rotations 20 --measures SIFT,ORB --threads 1 --quiet");
  ASSERT_EQ(rc, 0) << log;
  std::istringstream rows(ReadText(dir + "/r/results.csv"));
  std::string header, row;
  std::getline(rows, header);
  ASSERT_EQ(header.rfind("scene,sample,gt,", 0), 0u) << header;
  int n = 0;
  while (std::getline(rows, row)) {
    ++n;
    EXPECT_NE(row.find(",rot_+020.00,mocap,"), std::string::npos) << row;
  }
  EXPECT_EQ(n, 2 * 2);  // 2 scenes x 2 measures
  const std::string summary = ReadText(dir + "/r/summary.csv");
  EXPECT_NE(summary.find("\nmocap,0,SIFT,2,"), std::string::npos) << summary;
  EXPECT_NE(summary.find(",pair_rotation,"), std::string::npos) << summary;
  // The pair samples alone, scored in SE(3): every row has its geodesic rotation error.
  std::tie(rc, log) = run(bin + "/mdreg-eval --catalogue " + cat + " --out " + dir +
                          "/p --kind pair --measures SIFT --threads 1 --quiet");
  ASSERT_EQ(rc, 0) << log;
  std::istringstream prow(ReadText(dir + "/p/results.csv"));
  auto fields = [](const std::string& line) {
    std::vector<std::string> f;
    std::stringstream in(line);
    for (std::string x; std::getline(in, x, ',');) f.push_back(x);
    return f;
  };
  std::getline(prow, header);
  const std::vector<std::string> names = fields(header);
  const auto col = [&](const char* n) { return std::find(names.begin(), names.end(), n) - names.begin(); };
  int pairs = 0;
  while (std::getline(prow, row)) {
    ++pairs;
    const std::vector<std::string> f = fields(row);
    ASSERT_GT(f.size(), static_cast<std::size_t>(col("rte_m"))) << row;
    EXPECT_EQ(f[col("sample")], "pair") << row;
    EXPECT_EQ(f[col("kind")], "pair") << row;
    EXPECT_EQ(f[col("gt")], "mocap") << row;
    // The test's frames do not move as its trajectory says, so only the form is checked: an
    // estimate scored in SE(3) has its errors, a failure none.
    if (f[col("status")] == "ok") {
      EXPECT_TRUE(std::isfinite(std::stod(f[col("rre_deg")]))) << row;
      EXPECT_TRUE(std::isfinite(std::stod(f[col("rte_m")]))) << row;
    } else {
      EXPECT_EQ(f[col("rre_deg")], "") << row;
    }
  }
  EXPECT_EQ(pairs, 2);
  EXPECT_EQ(summary.find("\nexact,"), std::string::npos) << summary;
  EXPECT_EQ(summary.find("\nestimated,"), std::string::npos) << summary;
#endif
}

}  // namespace
}  // namespace mdreg
