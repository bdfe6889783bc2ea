#include "mdreg/pcd_io.hpp"

#include <pcl/PCLPointCloud2.h>
#include <pcl/conversions.h>
#include <pcl/io/pcd_io.h>
#include <pcl/point_types.h>

#include <algorithm>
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
// PCL's reader trusts its input and crashes on some garbage, so the header and the data size are
// checked here first. Returns nothing; throws mdreg::Error naming the file and the problem.
void CheckPcdHeader(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open");
  const auto file_size = std::filesystem::file_size(path);
  std::map<std::string, std::vector<std::string>> keys;
  std::string line;
  std::size_t header_bytes = 0;
  std::string data;
  while (header_bytes < 65536 && std::getline(in, line)) {
    header_bytes += line.size() + 1;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    for (unsigned char c : line)
      if (c < 9 || (c > 13 && c < 32) || c > 126) throw Error(path + ": not a readable PCD file (binary bytes in the header)");
    std::istringstream words(line);
    std::string key, w;
    words >> key;
    std::vector<std::string> values;
    while (words >> w) values.push_back(w);
    keys[key] = values;
    if (key == "DATA") {
      data = values.empty() ? "" : values[0];
      break;
    }
  }
  if (data.empty()) throw Error(path + ": not a readable PCD file (no DATA line in the header)");
  if (data != "ascii" && data != "binary" && data != "binary_compressed")
    throw Error(path + ": not a readable PCD file (DATA '" + data + "' unknown)");
  for (const char* k : {"FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "POINTS"})
    if (!keys.count(k) || keys[k].empty()) throw Error(path + ": not a readable PCD file (header has no " + k + ")");
  const std::size_t fields = keys["FIELDS"].size();
  if (keys["SIZE"].size() != fields || keys["TYPE"].size() != fields ||
      (keys.count("COUNT") && keys["COUNT"].size() != fields))
    throw Error(path + ": not a readable PCD file (FIELDS, SIZE, TYPE and COUNT disagree)");
  std::size_t point_step = 0, width = 0, height = 0, points = 0;
  try {
    for (std::size_t i = 0; i < fields; ++i)
      point_step += std::stoul(keys["SIZE"][i]) * (keys.count("COUNT") ? std::stoul(keys["COUNT"][i]) : 1);
    width = std::stoul(keys["WIDTH"][0]);
    height = std::stoul(keys["HEIGHT"][0]);
    points = std::stoul(keys["POINTS"][0]);
  } catch (const std::exception&) {
    throw Error(path + ": not a readable PCD file (a number in the header is malformed)");
  }
  if (width * height != points)
    throw Error(path + ": not a readable PCD file (WIDTH x HEIGHT != POINTS)");
  const std::size_t remaining = file_size > header_bytes ? file_size - header_bytes : 0;
  if (data == "binary" && remaining < points * point_step)
    throw Error(path + ": PCD data is truncated (" + std::to_string(remaining) + " of " +
                std::to_string(points * point_step) + " bytes)");
  if (data == "binary_compressed") {
    std::uint32_t sizes[2] = {0, 0};
    if (!in.read(reinterpret_cast<char*>(sizes), sizeof sizes) || sizes[0] + 8u > remaining)
      throw Error(path + ": PCD data is truncated (compressed block shorter than its header says)");
    if (sizes[1] != points * point_step)
      throw Error(path + ": PCD data is corrupt (uncompressed size " + std::to_string(sizes[1]) + " != " +
                  std::to_string(points * point_step) + ")");
  }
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
  if (std::filesystem::file_size(path) == 0) throw Error(path + ": empty file, not a PCD file");
  CheckPcdHeader(path);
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
  if (static_cast<std::size_t>(blob.width) * blob.height * blob.point_step != blob.data.size())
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
  // Normalise invalid points to all-NaN (some writers use z = 0 for "no return").
  std::size_t valid = 0;
  for (std::size_t i = 0; i < frame.Pixels(); ++i) {
    if (frame.IsValid(i)) {
      ++valid;
    } else {
      frame.xyz[3 * i] = frame.xyz[3 * i + 1] = frame.xyz[3 * i + 2] = kInvalidDepth;
    }
  }
  if (valid == 0) throw Error(path + ": cloud has no valid point (all NaN)");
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
  AtomicWrite(path, [&](const std::string& tmp) {
    pcl::PCDWriter writer;
    int rc = 0;
    try {
      switch (format) {
        case PcdFormat::kBinaryCompressed: rc = writer.writeBinaryCompressed(tmp, cloud); break;
        case PcdFormat::kBinary: rc = writer.writeBinary(tmp, cloud); break;
        case PcdFormat::kAscii: rc = writer.writeASCII(tmp, cloud, 9); break;
      }
    } catch (const std::exception& e) {  // PCL throws on allocation and write failures
      throw Error(path + ": writing the PCD failed (disk full or not writable?): " + e.what());
    }
    if (rc != 0) throw Error(path + ": writing the PCD failed (disk full or not writable?)");
  });
}

}  // namespace mdreg
