// PCD files from a hostile but ordinary user (issue 13): claimed sizes that would allocate
// gigabytes, garbage in ascii data, writes onto a full disk. The readers run in a forked child
// whose peak RSS (getrusage) is asserted under a bound.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <stdexcept>
#include <utility>
#include <vector>

#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/pcd_io.hpp"
#include "test_data.hpp"

namespace fs = std::filesystem;

namespace mdreg {
namespace {

struct ChildResult {
  int status = 0;       // 0: the child's function returned; 1: it threw mdreg::Error; else failure
  long max_rss_kb = 0;  // the child's peak resident set
  std::string message;  // what it threw
};

// Runs f in a forked child (with an optional address-space cap) and reports its peak RSS.
ChildResult InChild(const std::function<void()>& f, std::size_t rlimit_as_bytes = 0) {
  int pipefd[2];
  EXPECT_EQ(::pipe(pipefd), 0);
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(pipefd[0]);
    if (rlimit_as_bytes) {
      rlimit r{rlimit_as_bytes, rlimit_as_bytes};
      ::setrlimit(RLIMIT_AS, &r);
    }
    int code = 0;
    std::string msg;
    try {
      f();
    } catch (const Error& e) {
      code = 1;
      msg = e.what();
    } catch (const std::exception& e) {
      code = 2;
      msg = std::string("not an mdreg::Error: ") + e.what();
    }
    if (!msg.empty() && ::write(pipefd[1], msg.data(), msg.size()) < 0) code = 3;
    ::close(pipefd[1]);
    ::_exit(code);
  }
  ::close(pipefd[1]);
  ChildResult r;
  char buf[4096];
  ssize_t n;
  while ((n = ::read(pipefd[0], buf, sizeof buf)) > 0) r.message.append(buf, static_cast<std::size_t>(n));
  ::close(pipefd[0]);
  int status = 0;
  rusage usage{};
  ::wait4(pid, &status, 0, &usage);
  r.status = WIFEXITED(status) ? WEXITSTATUS(status) : 100 + WTERMSIG(status);
  r.max_rss_kb = usage.ru_maxrss;
  return r;
}

long SelfRssKb() {
  rusage u{};
  ::getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

std::string Header(const std::string& data, long w, long h, const std::string& fields = "x y z rgb",
                   const std::string& size = "4 4 4 4", const std::string& type = "F F F U") {
  return "# .PCD v0.7\nVERSION 0.7\nFIELDS " + fields + "\nSIZE " + size + "\nTYPE " + type +
         "\nCOUNT 1 1 1 1\nWIDTH " + std::to_string(w) + "\nHEIGHT " + std::to_string(h) +
         "\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + std::to_string(w * h) + "\nDATA " + data + "\n";
}

void ExpectRefusedUnder(const std::string& path, long bound_kb, const std::string& fragment) {
  const ChildResult r = InChild([&] { LoadPcd(path); });
  EXPECT_EQ(r.status, 1) << path << ": " << r.message;
  EXPECT_NE(r.message.find(path), std::string::npos) << r.message;
  EXPECT_NE(r.message.find(fragment), std::string::npos) << r.message;
  EXPECT_LT(r.max_rss_kb, bound_kb) << path << ": the reader's peak RSS";
}

TEST(HostilePcd, ClaimedSizesAreCheckedBeforeAnythingIsAllocated) {
  const std::string dir = test::TempDir("pcdbomb");
  // Bound: this process's own peak (the fork inherits it) plus 64 MiB.
  const long bound = SelfRssKb() + 64 * 1024;
  {  // 187 bytes claiming a 16383 x 16383 compressed frame (before: 8.5 GB allocated)
    std::string bytes = Header("binary_compressed", 16383, 16383);
    const std::uint32_t sizes[2] = {100, 16383u * 16383u * 16u};
    bytes.append(reinterpret_cast<const char*>(sizes), 8).append(100, 'x');
    AtomicWriteText(dir + "/huge_compressed.pcd", bytes);
    ExpectRefusedUnder(dir + "/huge_compressed.pcd", bound, "at most 4096 x 4096");
  }
  {  // within the maximum frame, but the compressed block is far too small for what it claims
    std::string bytes = Header("binary_compressed", 4096, 4096);
    const std::uint32_t sizes[2] = {100, 4096u * 4096u * 16u};
    bytes.append(reinterpret_cast<const char*>(sizes), 8).append(100, 'x');
    AtomicWriteText(dir + "/lying_compressed.pcd", bytes);
    ExpectRefusedUnder(dir + "/lying_compressed.pcd", bound, "compressed bytes cannot hold");
  }
  // A small ascii header claiming 20000 x 20000 (before: 6 GB), and 4096 x 4096 with 3 points.
  AtomicWriteText(dir + "/huge_ascii.pcd", Header("ascii", 20000, 20000) + "0 0 1 0\n");
  ExpectRefusedUnder(dir + "/huge_ascii.pcd", bound, "at most 4096 x 4096");
  AtomicWriteText(dir + "/short_ascii.pcd", Header("ascii", 4096, 4096) + "0 0 1 0\n0 0 1 0\n0 0 1 0\n");
  ExpectRefusedUnder(dir + "/short_ascii.pcd", bound, "truncated");
  AtomicWriteText(dir + "/short_binary.pcd", Header("binary", 4096, 4096) + std::string(64, '\0'));
  ExpectRefusedUnder(dir + "/short_binary.pcd", bound, "truncated");
  // Header numbers are parsed whole, never wrapped: -1 would become 2^64 - 1.
  AtomicWriteText(dir + "/negative.pcd",
                  Header("ascii", 2, 2).replace(Header("ascii", 2, 2).find("WIDTH 2"), 7, "WIDTH -1") + "0 0 1 0\n");
  ExpectRefusedUnder(dir + "/negative.pcd", bound, "WIDTH '-1'");
  // A 50 MB header line is not read into memory whole (before: 320 MB peak), nor is /dev/zero read.
  AtomicWriteText(dir + "/longline.pcd", "# .PCD v0.7\nVERSION 0.7\nFIELDS " + std::string(50'000'000, 'x') + "\n");
  ExpectRefusedUnder(dir + "/longline.pcd", bound, "a line longer than 65536 bytes");
  ExpectRefusedUnder("/dev/zero", bound, "not a regular file");
  fs::remove_all(dir);
}

TEST(HostilePcd, HeaderLinesPclWouldReadOtherwiseAreRefused) {
  // PCL's readHeader ends its header at a line that is neither a comment nor one of its keys (then
  // read a cloud of no fields: the fuzz test's input, a comment cut in two by a newline, crashed
  // mdreg-dataset ingest), goes on after DATA, applies its keys in turn and splits words only at
  // blanks, tabs and CR. Each such header is refused with the line it names; the readers run in a
  // child, so that a crash fails this test instead of ending it.
  const std::string dir = test::TempDir("pcdheaderline");
  const Frame f = LoadPcd(test::GrabberPcd(1));
  auto expect_refused = [&](const std::string& path, const std::string& fragment) {
    const ChildResult r = InChild([&] { LoadPcd(path); });
    EXPECT_EQ(r.status, 1) << path << " (" << fragment << "): " << r.message;
    EXPECT_NE(r.message.find(path + ": not a readable PCD file ("), std::string::npos) << r.message;
    EXPECT_NE(r.message.find(fragment), std::string::npos) << r.message;
  };
  for (auto format : {PcdFormat::kBinaryCompressed, PcdFormat::kBinary, PcdFormat::kAscii}) {
    SavePcd(f, dir + "/good.pcd", format);
    std::string text;
    {
      std::ifstream in(dir + "/good.pcd", std::ios::binary);
      text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
    const std::size_t version = text.find("VERSION");
    ASSERT_NE(version, std::string::npos);
    const long line_no = std::count(text.begin(), text.begin() + version, '\n') + 1;
    const std::string path = dir + "/cut.pcd";
    for (const auto& [line, fragment] :
         std::vector<std::pair<std::string, std::string>>{{"d Data file format\n", "'d Data file format'"},
                                                          {"  \t\n", "is blank"},
                                                          {"\r\n", "is blank"},
                                                          {"COLUMNS x y z rgb\n", "'COLUMNS x y z rgb'"}}) {
      AtomicWriteText(path, text.substr(0, version) + line + text.substr(version));
      expect_refused(path, "header line " + std::to_string(line_no) + " " + fragment);
    }
    AtomicWriteText(path, text.substr(0, version) + "VERSION 0.7\n" + text.substr(version));
    expect_refused(path, "header line " + std::to_string(line_no + 1) + " 'VERSION' is repeated");
    // A comment after blanks is still a comment.
    AtomicWriteText(dir + "/comment.pcd", text.substr(0, version) + "  # a note\n" + text.substr(version));
    const ChildResult r = InChild([&] {
      const Frame g = LoadPcd(dir + "/comment.pcd");
      if (g.xyz.size() != f.xyz.size() || std::memcmp(g.xyz.data(), f.xyz.data(), f.xyz.size() * sizeof(float)))
        throw std::runtime_error("the frame differs");
    });
    EXPECT_EQ(r.status, 0) << r.message;
  }
  // Within the header: a vertical tab (PCL's split keeps "x\vy" one field), COUNT after POINTS
  // (PCL keeps POINTS' sizes), COUNT 0 (PCL drops the field), more than 1024 values.
  const std::string body(4 * 16, '\0');
  std::string header = Header("binary", 2, 2);
  AtomicWriteText(dir + "/vt.pcd", std::string(header).replace(header.find("x y z"), 5, "x\vy z") + body);
  expect_refused(dir + "/vt.pcd", "header line 3 holds byte 11");
  std::string late = header;
  late.erase(late.find("COUNT 1 1 1 1\n"), 14);
  late.insert(late.find("DATA"), "COUNT 1 1 1 1\n");
  AtomicWriteText(dir + "/late.pcd", late + body);
  expect_refused(dir + "/late.pcd", "header line 10 'COUNT' is repeated or out of order");
  AtomicWriteText(dir + "/count0.pcd",
                  std::string(header).replace(header.find("COUNT 1 1 1 1"), 13, "COUNT 1 1 1 0") + body);
  expect_refused(dir + "/count0.pcd", "field rgb has COUNT 0");
  std::string many = "x";
  for (int i = 0; i < 1100; ++i) many += " x";
  AtomicWriteText(dir + "/many.pcd", std::string(header).replace(header.find("x y z rgb"), 9, many) + body);
  expect_refused(dir + "/many.pcd", "'FIELDS' has more than 1024 values");
  // After DATA: PCL would apply a key at the start of the data (here COUNT 1 1 100000000 1, after
  // blank and comment lines, which it skips).
  AtomicWriteText(dir + "/after.pcd", header + "\n# x\nCOUNT 1 1 100000000 1\n" + body);
  expect_refused(dir + "/after.pcd", "line 14, after DATA, begins 'COUNT'");
  fs::remove_all(dir);
}

TEST(HostilePcd, FieldsPclWouldNotReadAsTheyClaimAreRefused) {
  // PCL's conversion leaves 0 in a point for an x y z or colour field of another type or count,
  // without an error (these loaded as frames of x = 0 or black); its compressed reader misplaces
  // the fields after a padding field; a short VIEWPOINT fails its header; a claimed size beyond
  // kMaxPcdDataBytes is refused before anything is read.
  const std::string dir = test::TempDir("pcdfields");
  auto expect_refused = [&](const std::string& name, const std::string& text, const std::string& fragment) {
    const std::string path = dir + "/" + name + ".pcd";
    AtomicWriteText(path, text);
    const ChildResult r = InChild([&] { LoadPcd(path); });
    EXPECT_EQ(r.status, 1) << name << ": " << r.message;
    EXPECT_NE(r.message.find(path + ": "), std::string::npos) << r.message;
    EXPECT_NE(r.message.find(fragment), std::string::npos) << name << ": " << r.message;
  };
  for (const std::string data : {"binary", "ascii"}) {
    const std::string body =
        data == "binary" ? std::string(4 * 24, '\0') : std::string("0 0 1 0\n0 0 1 0\n0 0 1 0\n0 0 1 0\n");
    expect_refused("x8-" + data, Header(data, 2, 2, "x y z rgb", "8 4 4 4", "F F F U") + body,
                   "field x is TYPE F SIZE 8 COUNT 1; expected F 4 COUNT 1");
    expect_refused("zint-" + data, Header(data, 2, 2, "x y z rgb", "4 4 4 4", "F F I U") + body,
                   "field z is TYPE I SIZE 4 COUNT 1; expected F 4 COUNT 1");
    expect_refused("rgb1-" + data, Header(data, 2, 2, "x y z rgb", "4 4 4 1", "F F F U") + body,
                   "field rgb is TYPE U SIZE 1 COUNT 1; expected F 4 or U 4 COUNT 1");
    expect_refused("rgbaf-" + data, Header(data, 2, 2, "x y z rgba", "4 4 4 4", "F F F F") + body,
                   "field rgba is TYPE F SIZE 4 COUNT 1; expected U 4 COUNT 1");
    expect_refused("twice-" + data, Header(data, 2, 2, "x y z x") + body, "field x is named twice");
    std::string viewpoint = Header(data, 2, 2);
    viewpoint.replace(viewpoint.find("VIEWPOINT 0 0 0 1 0 0 0"), 23, "VIEWPOINT 0 0 0");
    expect_refused("viewpoint-" + data, viewpoint + body, "VIEWPOINT has 3 values; expected 7");
  }
  expect_refused("padding", Header("binary_compressed", 2, 2, "x y z _") + std::string(64, '\0'),
                 "a padding field '_' in binary_compressed data");
  expect_refused("huge",
                 "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb label\nSIZE 4 4 4 4 8\nTYPE F F F U U\n"
                 "COUNT 1 1 1 1 1024\nWIDTH 4096\nHEIGHT 4096\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 16777216\n"
                 "DATA binary\n" +
                     std::string(64, '\0'),
                 "bytes of points; at most 1073741824 are read (kMaxPcdDataBytes");
  fs::remove_all(dir);
}

TEST(HostilePcd, AsciiTokensAreParsedCompletely) {
  const std::string dir = test::TempDir("pcdascii");
  const std::string head = Header("ascii", 2, 2);
  auto expect = [&](const std::string& name, const std::string& body, const std::string& fragment) {
    const std::string path = dir + "/" + name;
    AtomicWriteText(path, head + body);
    try {
      LoadPcd(path);
      ADD_FAILURE() << name << ": read without error";
    } catch (const Error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find(path + ":"), std::string::npos) << what;
      EXPECT_NE(what.find(fragment), std::string::npos) << what;
    }
  };
  // 11 header lines, so the first point is on line 12.
  expect("partial.pcd", "0 0 1 0\n0.1x 0 1 0\n0 1 1 0\n1 1 1 0\n", ":13: point 1 field x: '0.1x' is not a number");
  expect("word.pcd", "0 0 1 0\n0 0 1 0\n0 abc 1 0\n1 1 1 0\n", ":14: point 2 field y: 'abc'");
  expect("badcolor.pcd", "0 0 1 0\n0 0 1 0\n0 0 1 0\n1 1 1 -5\n", "field rgb: '-5' is not an integer");
  expect("toobig.pcd", "0 0 1 4294967296\n0 0 1 0\n0 0 1 0\n1 1 1 0\n", "'4294967296' is not an integer 0..4294967295");
  expect("few.pcd", "0 0 1 0\n0 0 100\n0 0 1 0\n1 1 1 0\n", ":13: point 1 has 3 values; expected 4");
  expect("short.pcd", "0 0 1 0\n0 0 1 0\n", "truncated");
  expect("binarybyte.pcd", "0 0 1 0\n0 0 \x01 0\n0 0 1 0\n1 1 1 0\n", "'\\x01'");
  // nan is the writers' invalid point, and is read as one.
  const std::string ok = dir + "/ok.pcd";
  AtomicWriteText(ok, head + "nan nan nan 0\n0 0 1 16711680\n0 0 2 0\n1 1 1 0\n");
  const Frame f = LoadPcd(ok);
  EXPECT_EQ(f.CountValid(), 3u);
  EXPECT_EQ(f.rgb[3], 255);
  fs::remove_all(dir);
}

// Every format onto a size-limited write (ulimit -f, SIGXFSZ ignored): an error, the previous file
// intact, no temporary left (before: ascii reported success with a truncated file).
TEST(HostilePcd, FullDiskIsAnErrorInEveryFormatAndKeepsThePreviousFile) {
  const Frame a = LoadPcd(test::GrabberPcd(1));
  const std::string dir = test::TempDir("pcdfull");
  for (auto format : {PcdFormat::kBinaryCompressed, PcdFormat::kBinary, PcdFormat::kAscii}) {
    const std::string path = dir + "/f.pcd";
    AtomicWriteText(path, "previous");
    const ChildResult r = InChild([&] {
      std::signal(SIGXFSZ, SIG_IGN);
      rlimit lim{200 * 1024, 200 * 1024};  // 200 KiB: smaller than any of the formats
      ::setrlimit(RLIMIT_FSIZE, &lim);
      SavePcd(a, path, format);
    });
    EXPECT_EQ(r.status, 1) << "format " << static_cast<int>(format) << ": " << r.message;
    EXPECT_NE(r.message.find("write failed"), std::string::npos) << r.message;
    EXPECT_EQ(ReadText(path), "previous") << "format " << static_cast<int>(format);
    std::size_t entries = 0;
    for (const auto& e : fs::directory_iterator(dir)) entries += e.path().filename() != "f.pcd";
    EXPECT_EQ(entries, 0u) << "a temporary file was left";
  }
  fs::remove_all(dir);
}

// Writing through a symbolic link replaces the file it names; the link stays.
TEST(HostilePcd, WritesFollowSymbolicLinks) {
  const Frame a = LoadPcd(test::GrabberPcd(1));
  const std::string dir = test::TempDir("pcdlink");
  fs::create_directories(dir + "/real");
  AtomicWriteText(dir + "/real/f.pcd", "previous");
  fs::create_symlink("real/f.pcd", dir + "/link.pcd");
  SavePcd(a, dir + "/link.pcd");
  EXPECT_TRUE(fs::is_symlink(dir + "/link.pcd"));
  EXPECT_EQ(LoadPcd(dir + "/real/f.pcd").CountValid(), a.CountValid());
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mdreg
