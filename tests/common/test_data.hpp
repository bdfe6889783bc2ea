// Where tests find the shared Kinect recordings and the built tools.
#pragma once
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <unistd.h>

namespace mdreg::test {

// $MDREG_DATA, else ../shared/data beside the source tree. A test that needs the data fails
// (never skips) when it is missing.
inline std::string DataDir() {
  const char* env = std::getenv("MDREG_DATA");
  std::string dir = env && *env ? env : std::string(MDREG_SOURCE_DIR) + "/../shared/data";
  if (!std::filesystem::is_directory(dir + "/kinect")) {
    ADD_FAILURE() << "test data not found at " << dir << " (set MDREG_DATA)";
  }
  return dir;
}
inline std::string DataFile(const std::string& relative) {
  std::string path = DataDir() + "/" + relative;
  if (!std::filesystem::exists(path)) ADD_FAILURE() << "missing test data file " << path;
  return path;
}
inline std::string GrabberPcd(int index) {  // 1, 2 or 3
  static const char* names[] = {"frame_20121214T142255.814212", "frame_20121214T142256.068683",
                                "frame_20121214T142256.332395"};
  return DataFile(std::string("kinect/grabber_sequences/pcd/") + names[index - 1] + ".pcd");
}
inline std::string MilkPcd() { return DataFile("kinect/milk_cartoon_all_small_clorox.pcd"); }

inline std::string BinDir() {
  const char* env = std::getenv("MDREG_BIN");
  return env && *env ? env : std::string(MDREG_BINARY_DIR) + "/bin";
}

// A fresh temporary directory per call, removed by the caller if it wishes.
inline std::string TempDir(const std::string& tag) {
  auto dir = std::filesystem::temp_directory_path() /
             ("mdreg-test-" + tag + "-" + std::to_string(::getpid()) + "-" + std::to_string(std::rand()));
  std::filesystem::create_directories(dir);
  return dir.string();
}

// While one lives, new catalogues are one file (schema version 2, MDREG_CATALOGUE_VERSION=2), for
// tests that copy, rename or compare catalogues as files (a version-3 index names <its name>.d).
struct OneFileCatalogues {
  OneFileCatalogues() { ::setenv("MDREG_CATALOGUE_VERSION", "2", 1); }
  ~OneFileCatalogues() { ::unsetenv("MDREG_CATALOGUE_VERSION"); }
  OneFileCatalogues(const OneFileCatalogues&) = delete;
  OneFileCatalogues& operator=(const OneFileCatalogues&) = delete;
};

}  // namespace mdreg::test
