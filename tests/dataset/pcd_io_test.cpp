// Organized PCD I/O: lossless round trips and a clear error for every kind of bad file.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/pcd_io.hpp"
#include "test_data.hpp"

namespace fs = std::filesystem;

namespace mdreg {
namespace {

void ExpectError(const std::string& path, const std::string& fragment) {
  try {
    LoadPcd(path);
    ADD_FAILURE() << path << ": expected an error containing '" << fragment << "'";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(path), std::string::npos) << what;
    EXPECT_NE(what.find(fragment), std::string::npos) << what;
  }
}

bool SameFrame(const Frame& a, const Frame& b) {
  if (a.width != b.width || a.height != b.height || a.rgb != b.rgb) return false;
  for (std::size_t i = 0; i < a.xyz.size(); ++i) {
    const bool na = std::isnan(a.xyz[i]), nb = std::isnan(b.xyz[i]);
    if (na != nb || (!na && a.xyz[i] != b.xyz[i])) return false;
  }
  return true;
}

TEST(PcdIo, ReadsTheSharedKinectFrames) {
  const Frame milk = LoadPcd(test::MilkPcd());
  EXPECT_EQ(milk.width, 640);
  EXPECT_EQ(milk.height, 480);
  EXPECT_GT(milk.CountValid(), 200000u);
  // mosd frames carry an extra label field, ignored.
  const Frame mosd = LoadPcd(test::DataFile("mosd/learn0.pcd"));
  EXPECT_EQ(mosd.width, 640);
  EXPECT_GT(mosd.CountValid(), 1000u);
  std::size_t colored = 0;
  for (std::size_t i = 0; i < mosd.Pixels(); ++i) colored += mosd.rgb[3 * i] + mosd.rgb[3 * i + 1] > 0;
  EXPECT_GT(colored, mosd.Pixels() / 2);
}

TEST(PcdIo, RoundTripIsLosslessInEveryFormat) {
  const Frame a = LoadPcd(test::GrabberPcd(1));
  const std::string dir = test::TempDir("pcd");
  for (auto format : {PcdFormat::kBinaryCompressed, PcdFormat::kBinary, PcdFormat::kAscii}) {
    const std::string path = dir + "/f.pcd";
    SavePcd(a, path, format);
    EXPECT_TRUE(SameFrame(a, LoadPcd(path))) << "format " << static_cast<int>(format);
  }
  fs::remove_all(dir);
}

TEST(PcdIo, BadFilesGiveClearErrors) {
  const std::string dir = test::TempDir("badpcd");
  ExpectError(dir + "/missing.pcd", "no such file");
  // Unorganized: height 1.
  AtomicWriteText(dir + "/flat.pcd",
                  "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\n"
                  "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n0 0 1\n0 1 1\n1 0 1\n");
  ExpectError(dir + "/flat.pcd", "not organized");
  AtomicWriteText(dir + "/noxyz.pcd",
                  "# .PCD v0.7\nVERSION 0.7\nFIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 2\n"
                  "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\nDATA ascii\n0 0 1\n0 1 1\n1 0 1\n1 1 1\n");
  ExpectError(dir + "/noxyz.pcd", "no x y z");
  AtomicWriteText(
      dir + "/nan.pcd",
      "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 2\n"
      "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\nDATA ascii\nnan nan nan\nnan nan nan\nnan nan nan\nnan nan nan\n");
  ExpectError(dir + "/nan.pcd", "no valid point");
  AtomicWriteText(dir + "/garbage.pcd", std::string(5000, '\x7f'));
  ExpectError(dir + "/garbage.pcd", "not a readable PCD");
  AtomicWriteText(dir + "/empty.pcd", "");
  ExpectError(dir + "/empty.pcd", "empty");
  // Truncated: a real binary and a binary_compressed file cut in half.
  const Frame a = LoadPcd(test::GrabberPcd(1));
  for (auto format : {PcdFormat::kBinary, PcdFormat::kBinaryCompressed}) {
    SavePcd(a, dir + "/full.pcd", format);
    const std::string bytes = ReadText(dir + "/full.pcd");
    AtomicWriteText(dir + "/cut.pcd", bytes.substr(0, bytes.size() / 2));
    try {
      LoadPcd(dir + "/cut.pcd");
      ADD_FAILURE() << "a truncated PCD was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(dir + "/cut.pcd"), std::string::npos) << e.what();
    }
  }
  fs::remove_all(dir);
}

TEST(PcdIo, UnwritableOutputIsAnErrorAndLeavesNothing) {
  const Frame a = LoadPcd(test::MilkPcd());
  EXPECT_THROW(SavePcd(a, "/nonexistent-dir/x.pcd"), Error);
  const std::string dir = test::TempDir("ro");
  fs::permissions(dir, fs::perms::owner_read | fs::perms::owner_exec);
  if (::geteuid() != 0) {  // root ignores directory permissions
    EXPECT_THROW(SavePcd(a, dir + "/x.pcd"), Error);
  }
  fs::permissions(dir, fs::perms::owner_all);
  EXPECT_TRUE(fs::is_empty(dir));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mdreg
