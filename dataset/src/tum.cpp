// TUM RGB-D / ETH3D SLAM import (see mdreg/tum.hpp). The list files are parsed by hand: they are
// TUM's own line format, which no library we use reads; PNGs are decoded by libpng (png.hpp) after
// their header has been checked, so a wrong bit depth or size is refused before anything is allocated.
#include "mdreg/tum.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <queue>
#include <sstream>
#include <string_view>

#include "mdreg/catalogue.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/metadata.hpp"
#include "mdreg/version.hpp"
#include "png.hpp"

namespace fs = std::filesystem;

namespace mdreg {

namespace {

using Clock = std::chrono::steady_clock;

// TUM's published calibrations of the colour cameras (file formats page; pinhole part only: the
// depth images were registered by OpenNI, and mdreg does not undistort). "ros" is the default
// TUM itself uses to turn every sequence's depth into points.
struct Preset {
  const char* name;
  Intrinsics k;
};
const Preset kPresets[] = {{"fr1", {517.3, 516.5, 318.6, 255.3}},
                           {"fr2", {520.9, 521.0, 325.1, 249.7}},
                           {"fr3", {535.4, 539.2, 320.1, 247.6}},
                           {"ros", Intrinsics{}}};  // ROS's Kinect default is mdreg's (frame.hpp)

std::string Num(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}

// Strict decimal number: the whole token, finite (from_chars would accept "nan" and "inf").
bool ParseNumber(const std::string& token, double* out) {
  const char* end = token.data() + token.size();
  auto [ptr, ec] = std::from_chars(token.data(), end, *out);
  return ec == std::errc() && ptr == end && std::isfinite(*out);
}

std::string Where(const std::string& file, int line) { return file + ":" + std::to_string(line); }

// Calls add(line, timestamp, fields after the timestamp) for every "timestamp field..." line with
// exactly `fields` fields after the timestamp; '#' comments and blank lines skipped; timestamps
// strictly increasing. Streamed: at most kTumMaxListBytes, lines of at most kTumMaxLineBytes and
// kTumMaxListEntries entries, each refused naming the file (and line) before more is read.
template <class Add>
void ReadList(const std::string& path, std::size_t fields, const std::string& form, Add&& add) {
  if (!fs::is_regular_file(path))
    throw Error(path + ": missing (a TUM sequence needs rgb.txt, depth.txt and groundtruth.txt)");
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  auto too_large = [&](std::uintmax_t bytes) {
    return Error(path + ": " + std::to_string(bytes) + " bytes or more, larger than the " +
                 std::to_string(kTumMaxListBytes) + " bytes a list may have (dataset/SCHEMA.md: Input limits)");
  };
  if (ec) throw Error(path + ": cannot read its size: " + ec.message());
  if (size > kTumMaxListBytes) throw too_large(size);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot be opened for reading");
  std::string text;  // one line, at most kTumMaxLineBytes + 1 bytes
  std::vector<std::string_view> tok;
  std::size_t entries = 0, total = 0;
  double last_t = 0;
  int line = 0, last_line = 0;
  char buf[1 << 16];
  bool done = false;
  while (!done) {
    in.read(buf, sizeof buf);
    const std::size_t got = static_cast<std::size_t>(in.gcount());
    if (got == 0) {
      if (in.bad()) throw Error(path + ": read error after " + std::to_string(total) + " bytes");
      done = true;  // the last line, if it has no newline
    }
    total += got;
    if (total > kTumMaxListBytes) throw too_large(total);  // it grew after the size was read
    for (std::size_t at = 0; at < got || (done && !text.empty()); ++at) {
      const bool end_of_line = done || buf[at] == '\n';
      if (!end_of_line) {
        text.push_back(buf[at]);
        if (text.size() > kTumMaxLineBytes)
          throw Error(Where(path, line + 1) + ": line longer than " + std::to_string(kTumMaxLineBytes) +
                      " bytes (expected '" + form + "')");
        continue;
      }
      ++line;
      if (!text.empty() && text.back() == '\r') text.pop_back();
      tok.clear();
      for (std::size_t i = 0; i < text.size();) {
        while (i < text.size() && std::isspace(static_cast<unsigned char>(text[i]))) ++i;
        const std::size_t first = i;
        while (i < text.size() && !std::isspace(static_cast<unsigned char>(text[i]))) ++i;
        if (i > first) tok.emplace_back(text.data() + first, i - first);
      }
      if (!tok.empty() && tok[0][0] != '#') {
        if (tok.size() != fields + 1)
          throw Error(Where(path, line) + ": " + std::to_string(tok.size()) + " fields, expected '" + form + "'");
        if (++entries > kTumMaxListEntries)
          throw Error(Where(path, line) + ": more than " + std::to_string(kTumMaxListEntries) +
                      " entries, the most a list may have (dataset/SCHEMA.md: Input limits)");
        double t = 0;
        if (!ParseNumber(std::string(tok[0]), &t))
          throw Error(Where(path, line) + ": timestamp '" + Printable(std::string(tok[0])) + "' is not a number");
        if (entries > 1 && !(t > last_t))
          throw Error(Where(path, line) + ": timestamp " + Printable(std::string(tok[0])) +
                      " is not after the one on line " + std::to_string(last_line) + " (timestamps must increase)");
        last_t = t, last_line = line;
        add(line, t, tok);
      }
      text.clear();
      if (done) break;
    }
  }
}

// rgb.txt or depth.txt: a timestamp and a file name per entry, the names back to back in one
// string (a million entries take tens of MB, not a string object each).
struct FileList {
  std::vector<double> t;         // s, increasing
  std::vector<int> line;         // 1-based line in the list file
  std::vector<std::size_t> end;  // entry i's name is names[end[i - 1], end[i])
  std::string names;
  std::string Name(std::size_t i) const {
    const std::size_t first = i ? end[i - 1] : 0;
    return names.substr(first, end[i] - first);
  }
};

// A list entry's file, relative to the root: absolute names and names that climb out with ".."
// are refused (before any file is looked at) unless allow_outside.
FileList ReadFileList(const std::string& path, bool allow_outside) {
  FileList out;
  ReadList(path, 1, "timestamp filename", [&](int line, double t, const std::vector<std::string_view>& tok) {
    const fs::path name{std::string(tok[1])};
    const fs::path normal = name.lexically_normal();
    if (!allow_outside && (name.is_absolute() || (!normal.empty() && *normal.begin() == "..")))
      throw Error(Where(path, line) + ": '" + Printable(std::string(tok[1])) +
                  "' is outside the sequence directory (use --allow-outside-root to read it)");
    out.t.push_back(t);
    out.line.push_back(line);
    out.names.append(tok[1]);
    out.end.push_back(out.names.size());
  });
  return out;
}

struct GtPose {
  int line = 0;
  double t = 0;
  Eigen::Vector3d p;
  Eigen::Quaterniond q;
};

std::vector<GtPose> ReadGroundTruth(const std::string& path) {
  std::vector<GtPose> out;
  ReadList(path, 7, "timestamp tx ty tz qx qy qz qw", [&](int line, double t, const std::vector<std::string_view>& f) {
    double v[7];
    for (int i = 0; i < 7; ++i)
      if (!ParseNumber(std::string(f[i + 1]), &v[i]))
        throw Error(Where(path, line) + ": field " + std::to_string(i + 2) + " '" + Printable(std::string(f[i + 1])) +
                    "' is not a number");
    for (int i = 0; i < 3; ++i)  // a trajectory, not an overflow: T_b_from_a subtracts positions
      if (!(std::abs(v[i]) <= kTumMaxPositionM))
        throw Error(Where(path, line) + ": position " + "xyz"[i] + " = " + Num(v[i]) + " m is beyond +-" +
                    Num(kTumMaxPositionM) + " m (dataset/SCHEMA.md: Input limits)");
    const double norm = std::sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]);
    // TUM writes 4 decimals; anything further from unit length is not a rotation.
    if (std::abs(norm - 1) > 1e-3)
      throw Error(Where(path, line) + ": quaternion qx qy qz qw has norm " + Num(norm) + ", expected 1");
    GtPose g;
    g.line = line;
    g.t = t;
    g.p = Eigen::Vector3d(v[0], v[1], v[2]);
    g.q = Eigen::Quaterniond(v[6], v[3], v[4], v[5]).normalized();
    out.push_back(g);
  });
  return out;
}

// The pose at time t, or why there is none.
struct Interpolated {
  enum Status { kOk, kOutside, kGap } status = kOk;
  Eigen::Matrix4d T_world_from_camera = Eigen::Matrix4d::Identity();
  std::size_t i0 = 0, i1 = 0;  // bracketing samples
  double weight = 0;           // of sample i1
  double nearest_s = 0;        // distance to the nearest sample
};

Interpolated InterpolatePose(const std::vector<GtPose>& gt, double t, double max_gap_s) {
  Interpolated r;
  if (gt.empty() || t < gt.front().t || t > gt.back().t) {
    r.status = Interpolated::kOutside;
    return r;
  }
  const auto it = std::upper_bound(gt.begin(), gt.end(), t, [](double x, const GtPose& g) { return x < g.t; });
  r.i1 = std::min<std::size_t>(it - gt.begin(), gt.size() - 1);
  r.i0 = r.i1 > 0 && gt[r.i1].t > t ? r.i1 - 1 : r.i1;
  const GtPose &a = gt[r.i0], &b = gt[r.i1];
  r.nearest_s = std::min(t - a.t, b.t - t);
  if (r.nearest_s > max_gap_s) {
    r.status = Interpolated::kGap;
    return r;
  }
  r.weight = r.i0 == r.i1 ? 0.0 : (t - a.t) / (b.t - a.t);
  const Eigen::Vector3d p = (1 - r.weight) * a.p + r.weight * b.p;
  const Eigen::Quaterniond q = a.q.slerp(r.weight, b.q);  // shortest arc
  r.T_world_from_camera.topLeftCorner<3, 3>() = q.toRotationMatrix();
  r.T_world_from_camera.topRightCorner<3, 1>() = p;
  return r;
}

Intrinsics ParseIntrinsicsFlag(const std::string& flag) {
  const Error bad("--intrinsics '" + flag + "' is not fr1, fr2, fr3, ros or fx,fy,cx,cy (px)");
  std::vector<double> v;
  std::string token;
  std::istringstream in(flag);
  while (std::getline(in, token, ',')) {
    double x;
    if (!ParseNumber(token, &x)) throw bad;
    v.push_back(x);
  }
  if (v.size() != 4 || flag.back() == ',') throw bad;
  Intrinsics k{v[0], v[1], v[2], v[3]};
  k.Check();
  return k;
}

// ETH3D's calibration.txt: one "fx fy cx cy" line.
Intrinsics ReadCalibration(const std::string& path) {
  std::istringstream in(ReadText(path));
  std::string text;
  int line = 0;
  std::vector<double> v;
  int at = 0;
  while (std::getline(in, text)) {
    ++line;
    std::istringstream tokens(text);
    std::vector<std::string> tok;
    for (std::string t; tokens >> t;) tok.push_back(t);
    if (tok.empty() || tok[0][0] == '#') continue;
    if (!v.empty())
      throw Error(Where(path, line) + ": a second calibration line (the one on line " + std::to_string(at) +
                  " is used)");
    if (tok.size() != 4)
      throw Error(Where(path, line) + ": " + std::to_string(tok.size()) + " fields, expected 'fx fy cx cy'");
    for (const std::string& t : tok) {
      double x;
      if (!ParseNumber(t, &x)) throw Error(Where(path, line) + ": '" + t + "' is not a number");
      v.push_back(x);
    }
    at = line;
  }
  if (v.empty()) throw Error(path + ": no 'fx fy cx cy' line");
  Intrinsics k{v[0], v[1], v[2], v[3]};
  try {
    k.Check();
  } catch (const Error& e) {
    throw Error(Where(path, at) + ": " + e.what());
  }
  return k;
}

struct PngHeader {
  int width = 0, height = 0, bit_depth = 0, color_type = 0;
};

// The IHDR chunk, which the PNG standard puts first.
PngHeader ReadPngHeader(const std::string& bytes, const std::string& where) {
  static const unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (bytes.size() < 33 ||
      !std::equal(kSignature, kSignature + 8, reinterpret_cast<const unsigned char*>(bytes.data())) ||
      bytes.compare(12, 4, "IHDR") != 0)
    throw Error(where + ": not a PNG file");
  auto be32 = [&](std::size_t at) {
    const auto* p = reinterpret_cast<const unsigned char*>(bytes.data()) + at;
    return (std::uint32_t(p[0]) << 24) | (std::uint32_t(p[1]) << 16) | (std::uint32_t(p[2]) << 8) | p[3];
  };
  PngHeader h;
  const std::uint32_t w = be32(16), hh = be32(20);
  if (w == 0 || hh == 0 || w > 16384 || hh > 16384)
    throw Error(where + ": PNG size " + std::to_string(w) + "x" + std::to_string(hh) + " is not plausible");
  h.width = static_cast<int>(w);
  h.height = static_cast<int>(hh);
  h.bit_depth = static_cast<unsigned char>(bytes[24]);
  h.color_type = static_cast<unsigned char>(bytes[25]);
  return h;
}

const char* ColorTypeName(int type) {
  switch (type) {
    case 0:
      return "grayscale";
    case 2:
      return "RGB";
    case 3:
      return "palette";
    case 4:
      return "grayscale + alpha";
    case 6:
      return "RGBA";
  }
  return "unknown colour type";
}

// One frame of the sequence, as listed and as loaded.
struct FrameFile {
  std::string rgb_path, depth_path;  // as listed, under the root
  std::string rgb_real, depth_real;  // the files read: links resolved, checked to be inside the root
  int rgb_line = 0, depth_line = 0;
  double rgb_t = 0, depth_t = 0;
  std::size_t depth_index = 0;  // entry in depth.txt, names the scene
  Interpolated pose;
};

struct Sequence {
  std::string rgb_list, depth_list, gt_list, calibration;
  std::vector<GtPose> gt;
  std::vector<FrameFile> frames;  // the usable frames the pairs use, by depth timestamp
};

// `read`: the file to hash when it is not `path` itself (the resolved name of a listed file).
Json FileJson(const std::string& path, const std::string& list, int line, const std::string& read = "") {
  const std::string& file = read.empty() ? path : read;
  Json j{{"path", fs::absolute(path).lexically_normal().string()},
         {"sha256", Sha256File(file)},
         {"bytes", fs::file_size(file)}};
  if (!list.empty()) j["list"] = fs::path(list).filename().string(), j["line"] = line;
  return j;
}

Json MatrixJson(const Eigen::Matrix4d& t) {
  Json rows = Json::array();
  for (int r = 0; r < 4; ++r) rows.push_back({t(r, 0), t(r, 1), t(r, 2), t(r, 3)});
  return rows;
}

std::string DepthWhere(const FrameFile& f, const Sequence& seq) {
  return f.depth_path + " (" + Where(seq.depth_list, f.depth_line) + ")";
}
std::string RgbWhere(const FrameFile& f, const Sequence& seq) {
  return f.rgb_path + " (" + Where(seq.rgb_list, f.rgb_line) + ")";
}

// Loads and checks one frame's PNGs and builds its organized cloud: the depth pixel's colour is
// the colour image's pixel at the same place (TUM's images are registered by the driver).
Frame LoadFrame(const FrameFile& f, const Sequence& seq, const TumImportOptions& o, const Intrinsics& k, int* width,
                int* height) {
  const std::string dwhere = DepthWhere(f, seq), cwhere = RgbWhere(f, seq);
  const std::string dbytes = ReadText(f.depth_real), cbytes = ReadText(f.rgb_real);
  const PngHeader dh = ReadPngHeader(dbytes, dwhere), ch = ReadPngHeader(cbytes, cwhere);
  if (dh.bit_depth != 16 || dh.color_type != 0)
    throw Error(dwhere + ": " + std::to_string(dh.bit_depth) + "-bit " + ColorTypeName(dh.color_type) +
                " PNG, expected 16-bit grayscale depth");
  if (ch.bit_depth != 8 || (ch.color_type != 2 && ch.color_type != 6))
    throw Error(cwhere + ": " + std::to_string(ch.bit_depth) + "-bit " + ColorTypeName(ch.color_type) +
                " PNG, expected 8-bit RGB colour");
  if (*width == 0) *width = dh.width, *height = dh.height;
  auto size_check = [&](const PngHeader& h, const std::string& where) {
    if (h.width != *width || h.height != *height)
      throw Error(where + ": " + std::to_string(h.width) + "x" + std::to_string(h.height) + " PNG, expected " +
                  std::to_string(*width) + "x" + std::to_string(*height));
  };
  size_check(dh, dwhere);
  size_check(ch, cwhere);
  const std::vector<std::uint16_t> depth = DecodeGray16Png(dbytes, *width, *height, dwhere);
  std::vector<std::uint8_t> colour = DecodeRgb8Png(cbytes, *width, *height, cwhere);  // alpha dropped
  Frame frame = Frame::Allocate(*width, *height, k);
  frame.rgb = std::move(colour);  // the frame's own layout: row-major R, G, B
  for (int v = 0; v < *height; ++v) {
    const std::uint16_t* d = depth.data() + static_cast<std::size_t>(v) * *width;
    for (int u = 0; u < *width; ++u) {
      float* p = frame.Point(u, v);
      if (d[u] == 0) {
        p[0] = p[1] = p[2] = kInvalidDepth;
        continue;
      }
      const double z = d[u] / o.depth_factor;
      p[0] = static_cast<float>((u - k.cx) * z / k.fx);
      p[1] = static_cast<float>((v - k.cy) * z / k.fy);
      p[2] = static_cast<float>(z);
    }
  }
  return frame;
}

Json FrameJson(const FrameFile& f, const Sequence& seq) {
  const GtPose &g0 = seq.gt[f.pose.i0], &g1 = seq.gt[f.pose.i1];
  return Json{{"rgb", FileJson(f.rgb_path, seq.rgb_list, f.rgb_line, f.rgb_real)},
              {"depth", FileJson(f.depth_path, seq.depth_list, f.depth_line, f.depth_real)},
              {"rgb_timestamp", f.rgb_t},
              {"depth_timestamp", f.depth_t},
              {"rgb_minus_depth_s", f.rgb_t - f.depth_t},
              {"T_world_from_camera", MatrixJson(f.pose.T_world_from_camera)},
              {"gt_interpolation",
               {{"timestamps", {g0.t, g1.t}},
                {"lines", {g0.line, g1.line}},
                {"weight", f.pose.weight},
                {"nearest_sample_s", f.pose.nearest_s},
                {"bracket_s", g1.t - g0.t}}}};
}

// A frame's name under /frames: what its stored pixels are made of, hashed (SCHEMA.md "Frames"),
// so the same PNGs with the same depth factor and intrinsics are stored once, whichever import,
// gap or copy of the sequence names them.
std::string FrameKey(const Json& frame_json, double depth_factor, const Intrinsics& k) {
  char numbers[160];
  std::snprintf(numbers, sizeof numbers, " depth_factor=%.17g intrinsics=%.17g,%.17g,%.17g,%.17g", depth_factor, k.fx,
                k.fy, k.cx, k.cy);
  const std::string identity = "mdreg.frame/1 rgb_sha256=" + frame_json.at("rgb").at("sha256").get<std::string>() +
                               " depth_sha256=" + frame_json.at("depth").at("sha256").get<std::string>() + numbers;
  return "tum_" + Sha256Text(identity).substr(0, 32);
}

// The file `path` names, links resolved; refused unless it is inside real_root (or allow_outside).
std::string ResolvedInside(const fs::path& real_root, const std::string& path, const std::string& where,
                           bool allow_outside) {
  std::error_code ec;
  const fs::path real = fs::canonical(path, ec);
  if (ec) throw Error(where + ": cannot resolve the file name: " + ec.message());
  const fs::path rel = real.lexically_relative(real_root);
  if (!allow_outside && (rel.empty() || *rel.begin() == ".."))
    throw Error(where + ": is " + Printable(real.string()) + " once links are resolved, outside the sequence " +
                "directory " + Printable(real_root.string()) + " (use --allow-outside-root to read it)");
  return real.string();
}

std::string DefaultPrefix(const std::string& root) {
  fs::path p = fs::absolute(root).lexically_normal();
  if (p.filename().empty()) p = p.parent_path();
  return p.filename().string();
}

}  // namespace

void TumImportOptions::Check() const {
  if (catalogue.empty()) throw Error("import-tum: --catalogue is required");
  if (root.empty()) throw Error("import-tum: --root is required");
  if (pairs_gap < 1) throw Error("import-tum: --pairs-gap must be >= 1, got " + std::to_string(pairs_gap));
  if (max_pairs < 0) throw Error("import-tum: --max-pairs must be >= 0 (0: all), got " + std::to_string(max_pairs));
  if (!(depth_factor > 0) || !std::isfinite(depth_factor))
    throw Error("import-tum: --depth-factor must be > 0 (stored units per metre; TUM uses 5000), got " +
                Num(depth_factor));
  if (!(max_association_dt_s >= 0) || !(max_gt_gap_s >= 0))
    throw Error("import-tum: the association tolerances must be >= 0 s");
  if (!(lock_timeout_s >= 0 && lock_timeout_s <= 1e6))
    throw Error("import-tum: --lock-timeout must be within [0, 1e6] s, got " + Num(lock_timeout_s));
}

std::vector<std::pair<std::size_t, std::size_t>> AssociateTimestamps(const std::vector<double>& a,
                                                                     const std::vector<double>& b, double max_dt) {
  // The rule: all pairs within max_dt, closest first (ties by index), each frame used once. The
  // closest pair of frames still free is always adjacent in the merged time order of the free
  // frames (a frame between them would be closer to one of them), so a heap of adjacent pairs
  // gives the same pairs in O(n log n) time and O(n) memory: taking a pair joins its neighbours.
  const std::size_t n = a.size() + b.size(), none = n;
  std::vector<std::size_t> order;  // merged order: node k < a.size() is a[k], else b[k - a.size()]
  order.reserve(n);
  for (std::size_t i = 0, j = 0; i < a.size() || j < b.size();)
    order.push_back(j == b.size() || (i < a.size() && a[i] <= b[j]) ? i++ : a.size() + j++);
  auto time = [&](std::size_t node) { return node < a.size() ? a[node] : b[node - a.size()]; };
  std::vector<std::size_t> prev(n), next(n);  // neighbours among the free frames, by position
  for (std::size_t k = 0; k < n; ++k) prev[k] = k ? k - 1 : none, next[k] = k + 1 < n ? k + 1 : none;
  std::vector<char> taken(n, 0);
  struct Candidate {
    double dt;
    std::size_t i, j, left, right;  // indices in a and b; the pair's positions in the merged order
    bool operator>(const Candidate& o) const { return dt != o.dt ? dt > o.dt : i != o.i ? i > o.i : j > o.j; }
  };
  std::vector<Candidate> storage;
  storage.reserve(n + n / 2);  // n - 1 neighbours first, then one per pair taken: never reallocated
  std::priority_queue<Candidate, std::vector<Candidate>, std::greater<Candidate>> heap(std::greater<Candidate>(),
                                                                                       std::move(storage));
  auto consider = [&](std::size_t l, std::size_t r) {  // positions, l before r
    if (l == none || r == none) return;
    const std::size_t x = order[l], y = order[r];
    if ((x < a.size()) == (y < a.size())) return;  // two colour or two depth frames
    const double dt = std::abs(time(x) - time(y));
    if (!(dt <= max_dt)) return;
    const std::size_t i = x < a.size() ? x : y, j = (x < a.size() ? y : x) - a.size();
    heap.push({dt, i, j, l, r});
  };
  for (std::size_t k = 0; k + 1 < n; ++k) consider(k, k + 1);
  std::vector<std::pair<std::size_t, std::size_t>> out;
  while (!heap.empty()) {
    const Candidate c = heap.top();
    heap.pop();
    const std::size_t l = c.left, r = c.right;
    if (taken[l] || taken[r]) continue;  // one of them was paired since (else they are still neighbours)
    taken[l] = taken[r] = 1;
    out.emplace_back(c.i, c.j);
    const std::size_t before = prev[l], after = next[r];
    if (before != none) next[before] = after;
    if (after != none) prev[after] = before;
    consider(before, after);
  }
  std::sort(out.begin(), out.end());
  return out;
}

namespace {

// Reads the lists and the calibration, associates colour with depth and keeps the frames with
// ground truth; fills the counts, intrinsics and (for TUM's presets) the expected image size.
Sequence ReadSequence(const TumImportOptions& o, TumImportResult* out) {
  TumImportResult& result = *out;
  if (!fs::is_directory(o.root)) throw Error(o.root + ": not a directory (expected a TUM RGB-D or ETH3D sequence)");
  const fs::path root(o.root);
  Sequence seq;
  seq.rgb_list = (root / "rgb.txt").string();
  seq.depth_list = (root / "depth.txt").string();
  seq.gt_list = (root / "groundtruth.txt").string();
  const FileList rgb = ReadFileList(seq.rgb_list, o.allow_outside_root);
  const FileList depth = ReadFileList(seq.depth_list, o.allow_outside_root);
  seq.gt = ReadGroundTruth(seq.gt_list);
  result.rgb_frames = rgb.t.size();
  result.depth_frames = depth.t.size();
  result.gt_poses = seq.gt.size();

  // Intrinsics: the flag, else ETH3D's calibration.txt, else TUM's default.
  const std::string calibration = (root / "calibration.txt").string();
  bool preset = false;
  if (o.intrinsics.empty() && fs::exists(calibration)) {
    result.intrinsics = ReadCalibration(calibration);
    result.intrinsics_source = "calibration.txt";
    seq.calibration = calibration;
  } else {
    const std::string name = o.intrinsics.empty() ? "ros" : o.intrinsics;
    for (const Preset& p : kPresets)
      if (name == p.name) result.intrinsics = p.k, result.intrinsics_source = p.name, preset = true;
    if (!preset) result.intrinsics = ParseIntrinsicsFlag(name), result.intrinsics_source = "flag";
  }
  // TUM's calibrations are of its 640x480 Kinect images; other sizes need their own intrinsics.
  if (preset) result.width = 640, result.height = 480;

  const auto pairs = AssociateTimestamps(rgb.t, depth.t, o.max_association_dt_s);
  result.associated = pairs.size();
  result.unmatched_rgb = rgb.t.size() - pairs.size();
  result.unmatched_depth = depth.t.size() - pairs.size();
  std::vector<std::pair<double, std::size_t>> usable;  // (depth timestamp, pair): 16 bytes a frame
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    const Interpolated pose = InterpolatePose(seq.gt, depth.t[pairs[k].second], o.max_gt_gap_s);
    if (pose.status == Interpolated::kOutside)
      ++result.skipped_outside_gt;
    else if (pose.status == Interpolated::kGap)
      ++result.skipped_gt_gap;
    else
      usable.emplace_back(depth.t[pairs[k].second], k);
  }
  std::sort(usable.begin(), usable.end());
  result.usable_frames = usable.size();
  // Only the frames the pairs use are described (paths, lines, poses): --max-pairs 1 of a
  // million-frame list keeps two.
  const std::size_t gap = static_cast<std::size_t>(o.pairs_gap);
  const std::size_t needed =
      o.max_pairs > 0 ? std::min(usable.size(), static_cast<std::size_t>(o.max_pairs) + gap) : usable.size();
  for (std::size_t u = 0; u < needed; ++u) {
    const auto [i, j] = pairs[usable[u].second];
    FrameFile f;
    f.rgb_path = (root / rgb.Name(i)).string();
    f.depth_path = (root / depth.Name(j)).string();
    f.rgb_line = rgb.line[i];
    f.depth_line = depth.line[j];
    f.rgb_t = rgb.t[i];
    f.depth_t = depth.t[j];
    f.depth_index = j;
    f.pose = InterpolatePose(seq.gt, f.depth_t, o.max_gt_gap_s);
    seq.frames.push_back(f);
  }
  if (pairs.empty())
    throw Error(seq.rgb_list + " and " + seq.depth_list + ": no colour and depth timestamps within " +
                Num(o.max_association_dt_s) + " s of each other (no associable pair)");
  if (usable.size() <= gap)
    throw Error((usable.size() < pairs.size() ? seq.gt_list : o.root) + ": only " + std::to_string(usable.size()) +
                " of " + std::to_string(pairs.size()) + " associated frames have ground truth within " +
                Num(o.max_gt_gap_s) + " s (" + std::to_string(result.skipped_outside_gt) + " outside its time range, " +
                std::to_string(result.skipped_gt_gap) + " in gaps): no pair of frames " + std::to_string(gap) +
                " apart (--pairs-gap)");
  return seq;
}

}  // namespace

TumImportResult ImportTum(const TumImportOptions& o, const Progress& progress) {
  o.Check();
  const auto t0 = Clock::now();
  TumImportResult result;
  Sequence seq = ReadSequence(o, &result);
  const std::size_t gap = static_cast<std::size_t>(o.pairs_gap);
  std::size_t count = seq.frames.size() - gap;
  if (o.max_pairs > 0) count = std::min<std::size_t>(count, o.max_pairs);

  // Every file a pair needs exists and, links resolved, lies inside the root, before any is read.
  const fs::path real_root = fs::canonical(o.root);
  for (std::size_t i = 0; i < count + gap; ++i) {
    FrameFile& f = seq.frames[i];
    if (!fs::is_regular_file(f.depth_path)) throw Error(DepthWhere(f, seq) + ": no such file");
    if (!fs::is_regular_file(f.rgb_path)) throw Error(RgbWhere(f, seq) + ": no such file");
    f.depth_real = ResolvedInside(real_root, f.depth_path, DepthWhere(f, seq), o.allow_outside_root);
    f.rgb_real = ResolvedInside(real_root, f.rgb_path, RgbWhere(f, seq), o.allow_outside_root);
  }
  const std::string prefix = o.scene_prefix.empty() ? DefaultPrefix(o.root) : o.scene_prefix;
  CheckPlainName(prefix, "scene prefix");
  std::vector<std::string> names;
  for (std::size_t i = 0; i < count; ++i) {
    char buf[48];
    std::snprintf(buf, sizeof buf, "_%05zu_%05zu", seq.frames[i].depth_index, seq.frames[i + gap].depth_index);
    names.push_back(prefix + buf);
    CheckPlainName(names.back(), "scene name");
  }

  Json lists{{"rgb", FileJson(seq.rgb_list, "", 0)},
             {"depth", FileJson(seq.depth_list, "", 0)},
             {"groundtruth", FileJson(seq.gt_list, "", 0)}};
  if (!seq.calibration.empty()) lists["calibration"] = FileJson(seq.calibration, "", 0);

  CatalogueEditor editor(o.catalogue, o.lock_timeout_s);
  for (const std::string& name : names)
    if (editor.HasScene(name) && !o.replace)
      throw Error("scene '" + name + "' already exists in " + o.catalogue + " (use --replace)");
  // Frames i .. i + gap stay loaded so that each is decoded once; past kMaxCachedGap (about 4.6 MB
  // a 640x480 frame) memory matters more than decoding a frame twice. A frame the catalogue holds
  // already (an earlier import of the sequence, another gap) is linked, not decoded.
  constexpr std::size_t kMaxCachedGap = 16;
  struct Described {
    Json json;        // FrameJson, its files hashed once
    std::string key;  // its name under /frames (SCHEMA.md "Frames")
    Frame frame;      // pixels unless stored already (then only the size)
  };
  std::map<std::size_t, Described> cache;
  auto frame = [&](std::size_t i) -> const Described& {
    auto it = cache.find(i);
    if (it != cache.end()) return it->second;
    Described d;
    d.json = FrameJson(seq.frames[i], seq);
    d.key = FrameKey(d.json, o.depth_factor, result.intrinsics);
    d.json["frame"] = std::string("/frames/") + d.key;
    int w = 0, h = 0;
    if (editor.HasFrame(d.key, &w, &h)) {
      d.frame.width = w, d.frame.height = h, d.frame.intrinsics = result.intrinsics;
      if (result.width == 0) result.width = w, result.height = h;
    } else {
      d.frame = LoadFrame(seq.frames[i], seq, o, result.intrinsics, &result.width, &result.height);
      ++result.frames_stored;
    }
    return cache.emplace(i, std::move(d)).first->second;
  };
  for (std::size_t i = 0; i < count; ++i) {
    cache.erase(cache.begin(), gap <= kMaxCachedGap ? cache.lower_bound(i) : cache.end());
    const FrameFile &fa = seq.frames[i], &fb = seq.frames[i + gap];
    SceneRecord scene;
    scene.name = names[i];
    const Described& da = frame(i);
    const Described& db = frame(i + gap);
    scene.a = da.frame;
    scene.b = db.frame;
    scene.a_frame_key = da.key;
    scene.b_frame_key = db.key;
    scene.b_origin = "captured";
    scene.gt = GroundTruth::kMocap;
    scene.is_static = false;
    scene.T_b_from_a = fb.pose.T_world_from_camera.inverse() * fa.pose.T_world_from_camera;
    const Eigen::Matrix4d& t = scene.T_b_from_a;
    const Json &a = da.json, &b = db.json;
    scene.meta = Json{{"tool", {{"name", "mdreg-dataset"}, {"version", kVersion}, {"command", o.command_line}}},
                      {"source_a", a["depth"]},
                      {"source_b", b["depth"]},
                      {"intrinsics", IntrinsicsToJson(result.intrinsics)},
                      {"intrinsics_source", result.intrinsics_source},
                      {"residual",
                       {{"T_b_from_a", MatrixJson(t)},
                        {"rotation_deg", RotationMagnitudeDeg(t)},
                        {"rotation_about_optical_axis_deg", AngleFromRigidDeg(t)},
                        {"translation_m", t.topRightCorner<3, 1>().norm()},
                        {"static", false},
                        {"source", "mocap: groundtruth.txt"}}},
                      {"tum",
                       {{"root", fs::absolute(o.root).lexically_normal().string()},
                        {"lists", lists},
                        {"depth_factor", o.depth_factor},
                        {"pairs_gap", o.pairs_gap},
                        {"max_association_dt_s", o.max_association_dt_s},
                        {"max_gt_gap_s", o.max_gt_gap_s},
                        {"a", a},
                        {"b", b}}}};
    if (editor.HasScene(scene.name)) editor.RemoveScene(scene.name);  // --replace, checked above
    editor.AddScene(scene);
    editor.AddPairSample(scene.name, /*replace=*/true);  // scored as captured, in SE(3)
    result.scenes.push_back(scene.name);
    if (progress && !progress(i + 1, count)) {
      result.completed = false;  // all or nothing: the editor's destructor discards the changes
      result.scenes.clear();     // none was written
      result.frames_stored = 0;
      result.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
      return result;
    }
  }
  editor.Commit();
  result.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return result;
}

}  // namespace mdreg
