#include "mdreg/pcd_io.hpp"

#include <pcl/PCLPointCloud2.h>
#include <pcl/conversions.h>
#include <pcl/io/pcd_io.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <cstring>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "mdreg/error.hpp"
#include "mdreg/files.hpp"

namespace mdreg {

namespace {
bool HasField(const pcl::PCLPointCloud2& c, const std::string& name) {
  return std::any_of(c.fields.begin(), c.fields.end(), [&](const pcl::PCLPointField& f) { return f.name == name; });
}

// An unsigned header number, parsed completely (no sign, no trailing garbage, no wrap).
std::size_t HeaderNumber(const std::string& path, const std::string& key, const std::string& text, std::size_t max) {
  std::size_t v = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec != std::errc() || end != text.data() + text.size() || v > max)
    throw Error(path + ": not a readable PCD file (header " + key + " '" + Printable(text) +
                "' is not a whole number 0.." + std::to_string(max) + ")");
  return v;
}

// Lines of a PCD are short (a header line, or one point): one longer than max_bytes is refused
// instead of being read into memory whole.
bool ReadLine(std::istream& in, std::string* line, std::size_t max_bytes, const std::string& path) {
  line->clear();
  char c;
  bool any = false;
  while (in.get(c)) {
    any = true;
    if (c == '\n') return true;
    if (line->size() >= max_bytes)
      throw Error(path + ": not a readable PCD file (a line longer than " + std::to_string(max_bytes) + " bytes)");
    line->push_back(c);
  }
  return any;
}
constexpr std::size_t kMaxPcdLineBytes = 65536;

struct PcdHeader {
  std::vector<std::string> fields, types;
  std::vector<std::size_t> sizes, counts;
  std::size_t width = 0, height = 0, points = 0, point_step = 0, header_bytes = 0, header_lines = 0;
  std::string data;
};

// PCL's header keys, in the order its writer puts them (COLUMNS, an old name of FIELDS, aside).
constexpr const char* kPclKeys[] = {"VERSION", "FIELDS", "SIZE",      "TYPE",   "COUNT",
                                    "WIDTH",   "HEIGHT", "VIEWPOINT", "POINTS", "DATA"};

// A line's first word as a C++ stream reads it (after blanks, tabs, CR, VT and FF).
std::string FirstWord(const std::string& line) {
  std::istringstream words(line);
  std::string w;
  words >> w;
  return w;
}

// PCL's readHeader goes on after DATA: it skips empty lines and comments and applies any line whose
// first word begins as one of its keys (it matches them by prefix), until another line; its data
// start where the DATA line ends. The first lines of the data are read here as PCL reads them, and
// refused when PCL would take one as a key (a second DATA, a COUNT after POINTS).
void CheckNothingPclReadsAfterData(const std::string& path, std::istream& in, std::size_t data_line) {
  auto space = [](int c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; };
  for (std::size_t line = data_line + 1;; ++line) {
    int c = in.get();
    if (c == EOF) return;
    if (c == '\n') continue;  // an empty line
    while (c != EOF && space(c)) c = in.get();
    if (c == EOF || c == '\n') return;  // blanks only: PCL's header ends
    std::string word;
    while (c != EOF && c != '\n' && !space(c) && word.size() < 16) {
      word.push_back(static_cast<char>(c));
      c = in.get();
    }
    if (word[0] == '#') {  // a comment: skipped by PCL, to its end
      while (c != EOF && c != '\n') c = in.get();
      if (c == EOF) return;
      continue;
    }
    bool key = word.rfind("COLUMNS", 0) == 0;
    for (const char* k : kPclKeys) key |= word.rfind(k, 0) == 0;
    if (key)
      throw Error(path + ": not a readable PCD file (line " + std::to_string(line) + ", after DATA, begins '" +
                  Printable(word) + "', which PCL's reader would take as a header key)");
    return;
  }
}

// PCL's reader trusts its input (it allocates whatever the header claims, and its ascii parser
// turns garbage into NaN), so the header is parsed and every claimed size is checked here, against
// the file's real size and the maximum frame size, before anything is allocated or read.
PcdHeader CheckPcdHeader(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open");
  const auto file_size = std::filesystem::file_size(path);
  std::map<std::string, std::vector<std::string>> keys;
  std::string line;
  PcdHeader h;
  std::string expected = "a comment (#...) or one of";
  for (const char* k : kPclKeys) expected += std::string(k == kPclKeys[0] ? " " : ", ") + k;
  expected += ", each at most once and in this order";
  auto refuse = [&](const std::string& what) {
    throw Error(path + ": not a readable PCD file (header line " + std::to_string(h.header_lines) + " " + what +
                "; expected " + expected + ")");
  };
  int last = -1;
  while (h.header_bytes < 65536 && ReadLine(in, &line, kMaxPcdLineBytes, path)) {
    h.header_bytes += line.size() + 1;
    ++h.header_lines;
    if (line.empty()) continue;  // PCL skips only an empty line: "\r" alone ends its header
    if (line.back() == '\r') line.pop_back();
    if (FirstWord(line).rfind('#', 0) == 0) continue;  // a comment, as PCL sees one
    // Only blanks and tabs separate words: PCL's split of a line knows no other (a vertical tab
    // would give it other fields than here).
    for (unsigned char c : line)
      if (c != '\t' && (c < 32 || c > 126))
        refuse("holds byte " + std::to_string(static_cast<int>(c)) + " (binary or a control character)");
    std::istringstream words(line);
    std::string key, w;
    words >> key;
    // PCL's reader ends its header at a line that is none of its keys and then reads a cloud of no
    // fields (it crashed on one); it applies the keys in turn, so that a repeated or early one
    // (COUNT after POINTS) would make its sizes differ from those checked here.
    const auto rank = std::find(std::begin(kPclKeys), std::end(kPclKeys), key) - std::begin(kPclKeys);
    if (rank == std::end(kPclKeys) - std::begin(kPclKeys))
      refuse(key.empty() ? std::string("is blank") : "'" + Printable(line.substr(0, 40)) + "'");
    if (rank <= last) refuse("'" + key + "' is repeated or out of order");
    last = static_cast<int>(rank);
    std::vector<std::string> values;
    while (words >> w) {
      if (values.size() == 1024) refuse("'" + key + "' has more than 1024 values");
      values.push_back(w);
    }
    keys[key] = values;
    if (key == "DATA") {
      h.data = values.empty() ? "" : values[0];
      break;
    }
  }
  if (!h.data.empty()) {
    CheckNothingPclReadsAfterData(path, in, h.header_lines);
    in.clear();
    in.seekg(static_cast<std::streamoff>(h.header_bytes));  // back to the data
  }
  const std::string& data = h.data;
  if (data.empty()) throw Error(path + ": not a readable PCD file (no DATA line in the header)");
  if (data != "ascii" && data != "binary" && data != "binary_compressed")
    throw Error(path + ": not a readable PCD file (DATA '" + Printable(data) + "' unknown)");
  for (const char* k : {"FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "POINTS"})
    if (!keys.count(k) || keys[k].empty()) throw Error(path + ": not a readable PCD file (header has no " + k + ")");
  h.fields = keys["FIELDS"];
  h.types = keys["TYPE"];
  const std::size_t fields = h.fields.size();
  if (keys["SIZE"].size() != fields || keys["TYPE"].size() != fields ||
      (keys.count("COUNT") && keys["COUNT"].size() != fields))
    throw Error(path + ": not a readable PCD file (FIELDS, SIZE, TYPE and COUNT disagree)");
  for (std::size_t i = 0; i < fields; ++i) {
    const std::size_t size = HeaderNumber(path, "SIZE", keys["SIZE"][i], 8);
    const std::size_t count = keys.count("COUNT") ? HeaderNumber(path, "COUNT", keys["COUNT"][i], 1024) : 1;
    if (count == 0)  // PCL drops such a field, and its values would be read as the next field's
      throw Error(path + ": not a readable PCD file (field " + Printable(h.fields[i]) +
                  " has COUNT 0; expected 1..1024)");
    const std::string& t = h.types[i];
    if ((t != "F" && t != "U" && t != "I") ||
        (t == "F" ? size != 4 && size != 8 : size != 1 && size != 2 && size != 4 && size != 8))
      throw Error(path + ": not a readable PCD file (field " + Printable(h.fields[i]) + " has TYPE " + Printable(t) +
                  " SIZE " + std::to_string(size) + "; expected F 4|8 or U|I 1|2|4|8)");
    h.sizes.push_back(size);
    h.counts.push_back(count);
    h.point_step += size * count;
  }
  // The fields a frame is read from, of the one kind PCL's conversion maps to its points (it leaves
  // 0 in a point for a field of another type or count, without an error), each named once.
  for (std::size_t i = 0; i < fields; ++i) {
    const std::string& name = h.fields[i];
    const bool coordinate = name == "x" || name == "y" || name == "z";
    if (!coordinate && name != "rgb" && name != "rgba") {
      // PCL's compressed reader skips padding when it unpacks, yet places the fields at offsets
      // that count it: the points would come out shuffled.
      if (name == "_" && data == "binary_compressed")
        throw Error(path + ": not a readable PCD file (a padding field '_' in binary_compressed data)");
      continue;
    }
    const std::string kind = h.types[i] + " " + std::to_string(h.sizes[i]);
    const bool ok = h.counts[i] == 1 && (coordinate      ? kind == "F 4"
                                         : name == "rgb" ? kind == "F 4" || kind == "U 4"
                                                         : kind == "U 4");
    if (!ok)
      throw Error(path + ": not a readable PCD file (field " + name + " is TYPE " + Printable(h.types[i]) + " SIZE " +
                  std::to_string(h.sizes[i]) + " COUNT " + std::to_string(h.counts[i]) + "; expected " +
                  (coordinate      ? "F 4"
                   : name == "rgb" ? "F 4 or U 4"
                                   : "U 4") +
                  " COUNT 1)");
    if (std::count(h.fields.begin(), h.fields.end(), name) > 1)
      throw Error(path + ": not a readable PCD file (field " + name + " is named twice)");
  }
  if (keys.count("VIEWPOINT") && keys["VIEWPOINT"].size() != 7)
    throw Error(path + ": not a readable PCD file (VIEWPOINT has " + std::to_string(keys["VIEWPOINT"].size()) +
                " values; expected 7: tx ty tz qw qx qy qz)");
  // Up to 2^31 each, so that products cannot wrap; then the frame limit.
  h.width = HeaderNumber(path, "WIDTH", keys["WIDTH"][0], 1ull << 31);
  h.height = HeaderNumber(path, "HEIGHT", keys["HEIGHT"][0], 1ull << 31);
  h.points = HeaderNumber(path, "POINTS", keys["POINTS"][0], 1ull << 31);
  if ((h.height > 1 && h.width > kMaxFrameWidth) || h.height > kMaxFrameHeight || h.width * h.height > kMaxFramePixels)
    throw Error(path + ": PCD claims a " + std::to_string(h.width) + " x " + std::to_string(h.height) +
                " frame; at most " + std::to_string(kMaxFrameWidth) + " x " + std::to_string(kMaxFrameHeight) +
                " is read (kMaxFrameWidth/Height, dataset/include/mdreg/frame.hpp)");
  if (h.width * h.height != h.points) throw Error(path + ": not a readable PCD file (WIDTH x HEIGHT != POINTS)");
  if (h.points * h.point_step > kMaxPcdDataBytes)
    throw Error(path + ": PCD claims " + std::to_string(h.points * h.point_step) + " bytes of points; at most " +
                std::to_string(kMaxPcdDataBytes) + " are read (kMaxPcdDataBytes, dataset/include/mdreg/pcd_io.hpp)");
  const std::size_t remaining = file_size > h.header_bytes ? file_size - h.header_bytes : 0;
  if (data == "binary" && remaining < h.points * h.point_step)
    throw Error(path + ": PCD data is truncated (" + std::to_string(remaining) + " of " +
                std::to_string(h.points * h.point_step) + " bytes)");
  // Every ascii value takes at least two bytes (a digit and a separator).
  std::size_t values = 0;
  for (std::size_t c : h.counts) values += c;
  if (data == "ascii" && remaining < h.points * values * 2 - (h.points ? 1 : 0))
    throw Error(path + ": PCD data is truncated (" + std::to_string(remaining) + " bytes cannot hold " +
                std::to_string(h.points) + " points of " + std::to_string(values) + " values)");
  if (data == "binary_compressed") {
    std::uint32_t sizes[2] = {0, 0};
    if (!in.read(reinterpret_cast<char*>(sizes), sizeof sizes) || sizes[0] + 8ull > remaining)
      throw Error(path + ": PCD data is truncated (compressed block shorter than its header says)");
    if (sizes[1] != h.points * h.point_step)
      throw Error(path + ": PCD data is corrupt (uncompressed size " + std::to_string(sizes[1]) +
                  " != " + std::to_string(h.points * h.point_step) + ")");
    // LZF turns at most 3 bytes into 264 (a back reference): more than that is a lie.
    if (sizes[1] > 100ull * sizes[0] + 4096)
      throw Error(path + ": PCD data is corrupt (" + std::to_string(sizes[0]) + " compressed bytes cannot hold " +
                  std::to_string(sizes[1]) + ")");
  }
  return h;
}

std::size_t FieldIndex(const PcdHeader& h, const std::string& name) {
  for (std::size_t i = 0; i < h.fields.size(); ++i)
    if (h.fields[i] == name) return i;
  return h.fields.size();
}

// The ascii body, parsed strictly: each token completely (0.1x or a stray word is an error naming
// the line and the field), "nan" only where the value is a float.
Frame ReadAsciiPcd(const std::string& path, const PcdHeader& h, const Intrinsics& intrinsics) {
  const std::size_t ix = FieldIndex(h, "x"), iy = FieldIndex(h, "y"), iz = FieldIndex(h, "z");
  std::size_t icolor = FieldIndex(h, "rgb");
  if (icolor == h.fields.size()) icolor = FieldIndex(h, "rgba");
  if (ix == h.fields.size() || iy == h.fields.size() || iz == h.fields.size())
    throw Error(path + ": PCD has no x y z fields");
  if (h.height <= 1)
    throw Error(path + ": point cloud is not organized (height " + std::to_string(h.height) +
                "); an organized W x H cloud is required");
  // Token position of each field's first value.
  std::vector<std::size_t> first(h.fields.size());
  std::size_t per_point = 0;
  for (std::size_t i = 0; i < h.fields.size(); ++i) {
    first[i] = per_point;
    per_point += h.counts[i];
  }
  Frame frame = Frame::Allocate(static_cast<int>(h.width), static_cast<int>(h.height), intrinsics);
  std::ifstream in(path, std::ios::binary);
  in.seekg(static_cast<std::streamoff>(h.header_bytes));
  std::string line;
  std::vector<std::string_view> tokens;
  std::size_t lineno = h.header_lines, point = 0;
  auto where = [&](std::size_t field) {
    return path + ":" + std::to_string(lineno) + ": point " + std::to_string(point) + " field " +
           Printable(h.fields[field]);
  };
  auto parse_float = [&](std::string_view t, std::size_t field) -> double {
    const std::string text(t);
    if (text == "nan" || text == "NaN" || text == "-nan") return std::nan("");
    double v = 0;
    const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
    if (ec != std::errc() || end != text.data() + text.size() || !std::isfinite(v))
      throw Error(where(field) + ": '" + Printable(text.substr(0, 40)) + "' is not a number (expected a float or nan)");
    return v;
  };
  auto parse_uint = [&](std::string_view t, std::size_t field) -> std::uint64_t {
    std::uint64_t v = 0;
    const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
    const std::uint64_t max = h.sizes[field] >= 8 ? ~0ull : (1ull << (8 * h.sizes[field])) - 1;
    if (ec != std::errc() || end != t.data() + t.size() || v > max)
      throw Error(where(field) + ": '" + Printable(std::string(t.substr(0, 40))) + "' is not an integer 0.." +
                  std::to_string(max));
    return v;
  };
  while (point < h.points) {
    if (!ReadLine(in, &line, kMaxPcdLineBytes, path))
      throw Error(path + ": PCD data is truncated (" + std::to_string(point) + " of " + std::to_string(h.points) +
                  " points)");
    ++lineno;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    tokens.clear();
    std::size_t pos = 0;
    while (pos < line.size()) {
      while (pos < line.size() && (line[pos] == ' ' || line[pos] == '\t')) ++pos;
      const std::size_t start = pos;
      while (pos < line.size() && line[pos] != ' ' && line[pos] != '\t') ++pos;
      if (pos > start) tokens.emplace_back(line.data() + start, pos - start);
    }
    if (tokens.empty()) continue;  // blank lines carry no point
    if (tokens.size() != per_point)
      throw Error(path + ":" + std::to_string(lineno) + ": point " + std::to_string(point) + " has " +
                  std::to_string(tokens.size()) + " values; expected " + std::to_string(per_point) +
                  " (FIELDS x COUNT)");
    for (std::size_t f = 0; f < h.fields.size(); ++f)  // every value is checked, used or not
      for (std::size_t c = 0; c < h.counts[f]; ++c) {
        if (h.types[f] == "F")
          parse_float(tokens[first[f] + c], f);
        else if (h.types[f] == "U")
          parse_uint(tokens[first[f] + c], f);
        else {
          std::int64_t v = 0;
          const std::string_view t = tokens[first[f] + c];
          const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
          if (ec != std::errc() || end != t.data() + t.size())
            throw Error(where(f) + ": '" + Printable(std::string(t.substr(0, 40))) + "' is not an integer");
        }
      }
    float* p = &frame.xyz[3 * point];
    p[0] = static_cast<float>(parse_float(tokens[first[ix]], ix));
    p[1] = static_cast<float>(parse_float(tokens[first[iy]], iy));
    p[2] = static_cast<float>(parse_float(tokens[first[iz]], iz));
    if (icolor < h.fields.size()) {
      std::uint32_t packed = 0;
      if (h.types[icolor] == "F" && h.sizes[icolor] == 4) {
        const float f = static_cast<float>(parse_float(tokens[first[icolor]], icolor));
        std::memcpy(&packed, &f, 4);  // PCL packs rgb into a float's bits
      } else {
        packed = static_cast<std::uint32_t>(parse_uint(tokens[first[icolor]], icolor));
      }
      std::uint8_t* c = &frame.rgb[3 * point];
      c[0] = (packed >> 16) & 255;
      c[1] = (packed >> 8) & 255;
      c[2] = packed & 255;
    }
    ++point;
  }
  return frame;
}

// Invalid points become all-NaN (some writers use z = 0 for "no return"); a cloud with no valid
// point is refused.
void NormaliseInvalid(const std::string& path, Frame* frame) {
  std::size_t valid = 0;
  for (std::size_t i = 0; i < frame->Pixels(); ++i) {
    if (frame->IsValid(i)) {
      ++valid;
    } else {
      frame->xyz[3 * i] = frame->xyz[3 * i + 1] = frame->xyz[3 * i + 2] = kInvalidDepth;
    }
  }
  if (valid == 0) throw Error(path + ": cloud has no valid point (all NaN)");
}

}  // namespace

PcdFormat ParsePcdFormat(const std::string& name) {
  if (name == "binary_compressed") return PcdFormat::kBinaryCompressed;
  if (name == "binary") return PcdFormat::kBinary;
  if (name == "ascii") return PcdFormat::kAscii;
  throw Error("PCD format '" + name + "' is not one of binary_compressed, binary, ascii");
}

Frame LoadPcd(const std::string& path, const Intrinsics& intrinsics) {
  if (!std::filesystem::exists(path)) throw Error(path + ": no such file");
  if (std::filesystem::is_directory(path)) throw Error(path + ": is a directory, not a PCD file");
  if (!std::filesystem::is_regular_file(path)) throw Error(path + ": not a regular file, not a PCD file");
  if (std::filesystem::file_size(path) == 0) throw Error(path + ": empty file, not a PCD file");
  const PcdHeader header = CheckPcdHeader(path);
  if (header.data == "ascii") {
    Frame frame = ReadAsciiPcd(path, header, intrinsics);
    NormaliseInvalid(path, &frame);
    return frame;
  }
  pcl::PCLPointCloud2 blob;
  pcl::PCDReader reader;
  Eigen::Vector4f origin;
  Eigen::Quaternionf orientation;
  int version = 0;
  // PCL prints its own diagnostics; ours names the file.
  if (reader.read(path, blob, origin, orientation, version) < 0)
    throw Error(path + ": not a readable PCD file (corrupt or truncated header or data)");
  if (!HasField(blob, "x") || !HasField(blob, "y") || !HasField(blob, "z"))
    throw Error(path + ": PCD has no x y z fields");
  if (blob.height <= 1)
    throw Error(path + ": point cloud is not organized (height " + std::to_string(blob.height) +
                "); an organized W x H cloud is required");
  if (static_cast<std::size_t>(blob.width) * blob.point_step != blob.row_step ||
      static_cast<std::size_t>(blob.width) * blob.height * blob.point_step != blob.data.size())
    throw Error(path + ": PCD data is truncated (" + std::to_string(blob.data.size()) + " bytes for " +
                std::to_string(blob.width) + "x" + std::to_string(blob.height) + " points)");
  const bool has_color = HasField(blob, "rgb") || HasField(blob, "rgba");
  Frame frame = Frame::Allocate(static_cast<int>(blob.width), static_cast<int>(blob.height), intrinsics);
  if (has_color) {
    pcl::PointCloud<pcl::PointXYZRGBA> cloud;
    pcl::fromPCLPointCloud2(blob, cloud);
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      const auto& p = cloud[i];
      frame.xyz[3 * i] = p.x;
      frame.xyz[3 * i + 1] = p.y;
      frame.xyz[3 * i + 2] = p.z;
      frame.rgb[3 * i] = p.r;
      frame.rgb[3 * i + 1] = p.g;
      frame.rgb[3 * i + 2] = p.b;
    }
  } else {
    pcl::PointCloud<pcl::PointXYZ> cloud;
    pcl::fromPCLPointCloud2(blob, cloud);
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      frame.xyz[3 * i] = cloud[i].x;
      frame.xyz[3 * i + 1] = cloud[i].y;
      frame.xyz[3 * i + 2] = cloud[i].z;
    }
  }
  NormaliseInvalid(path, &frame);
  return frame;
}

void SavePcd(const Frame& frame, const std::string& path, PcdFormat format) {
  frame.Check(path);
  pcl::PointCloud<pcl::PointXYZRGBA> cloud(static_cast<std::uint32_t>(frame.width),
                                           static_cast<std::uint32_t>(frame.height));
  cloud.is_dense = false;
  for (std::size_t i = 0; i < frame.Pixels(); ++i) {
    auto& p = cloud[i];
    p.x = frame.xyz[3 * i];
    p.y = frame.xyz[3 * i + 1];
    p.z = frame.xyz[3 * i + 2];
    p.r = frame.rgb[3 * i];
    p.g = frame.rgb[3 * i + 1];
    p.b = frame.rgb[3 * i + 2];
    p.a = 255;
  }
  // The whole file is built in memory and written by the one checked writer (WriteFileChecked):
  // PCL's file writers do not report every failed write or close (its ascii writer reports none).
  pcl::PCLPointCloud2 blob;
  pcl::toPCLPointCloud2(cloud, blob);
  pcl::PCDWriter writer;
  const Eigen::Vector4f origin = Eigen::Vector4f::Zero();
  const Eigen::Quaternionf orientation = Eigen::Quaternionf::Identity();
  std::string bytes;
  try {
    switch (format) {
      case PcdFormat::kBinaryCompressed: {
        std::ostringstream os;
        if (writer.writeBinaryCompressed(os, blob, origin, orientation) != 0 || !os)
          throw Error(path + ": compressing the PCD failed");
        bytes = os.str();
        break;
      }
      case PcdFormat::kBinary:
        bytes = writer.generateHeaderBinary(blob, origin, orientation) + "DATA binary\n";
        bytes.append(reinterpret_cast<const char*>(blob.data.data()), blob.data.size());
        break;
      case PcdFormat::kAscii: {
        bytes = writer.generateHeaderASCII(blob, origin, orientation) + "DATA ascii\n";
        bytes.reserve(bytes.size() + frame.Pixels() * 48);
        char line[160];
        for (const auto& p : cloud.points) {
          // %.9g round-trips a float32 exactly; NaN is written as "nan", which the reader accepts.
          const int n = std::snprintf(line, sizeof line, "%.9g %.9g %.9g %u\n", p.x, p.y, p.z, p.rgba);
          bytes.append(line, static_cast<std::size_t>(n));
        }
        break;
      }
    }
  } catch (const pcl::PCLException& e) {
    throw Error(path + ": encoding the PCD failed: " + e.what());
  }
  AtomicWrite(path, [&](const std::string& tmp) { WriteFileChecked(tmp, bytes, path); });
}

}  // namespace mdreg
