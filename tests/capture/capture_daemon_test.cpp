// The capture daemon under slow, idle and hostile clients (issue 13, class 8): idle and dribbling
// connections must not delay another client's reply, a dribbler is cut off at its deadline, the
// connection cap refuses politely, oversized requests are refused, long commands (snap) do not
// block status, and the daemon stops cleanly with connections open. Every test runs
// `mdreg-capture daemon` on the replay of the shared Kinect frames; only a Unix socket is used.
// Every loop is bounded in count and in time.
#include <gtest/gtest.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "daemon.hpp"
#include "mdreg/metadata.hpp"
#include "test_data.hpp"

extern char** environ;

namespace fs = std::filesystem;

namespace mdreg {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// A connected client socket (blocking connect, bounded by SO_SNDTIMEO), or -1.
int Connect(const std::string& path, int connect_timeout_ms = 5000) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return -1;
  timeval tv{connect_timeout_ms / 1000, (connect_timeout_ms % 1000) * 1000};
  ::setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof(tv));
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::snprintf(addr.sun_path, sizeof(addr.sun_path), "%s", path.c_str());
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

struct Reply {
  std::string text;     // what the daemon sent
  bool closed = false;  // the daemon closed the connection (EOF or reset) within the time
  double seconds = 0;   // from the start of the exchange to the end of the reply (or the timeout)
};

// Reads until the daemon closes the connection or `timeout_s` has passed since t0.
Reply ReadUntilClosed(int fd, Clock::time_point t0, double timeout_s) {
  Reply r;
  char buf[4096];
  for (int rounds = 0; rounds < 100000; ++rounds) {
    const double left_s = timeout_s - SecondsSince(t0);
    if (left_s <= 0) break;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left_s * 1000) + 1) <= 0) continue;
    const ssize_t n = ::recv(fd, buf, sizeof(buf), MSG_DONTWAIT);
    if (n > 0) {
      r.text.append(buf, static_cast<std::size_t>(n));
    } else if (n == 0 || (errno != EAGAIN && errno != EINTR)) {
      r.closed = true;
      break;
    }
  }
  r.seconds = SecondsSince(t0);
  return r;
}

// Connects, sends `bytes`, reads the reply; the time includes the connect.
Reply Exchange(const std::string& path, const std::string& bytes, double timeout_s = 25) {
  const auto t0 = Clock::now();
  const int fd = Connect(path, static_cast<int>(timeout_s * 1000));
  if (fd < 0) return {"<no connect>", false, SecondsSince(t0)};
  ::send(fd, bytes.data(), bytes.size(), MSG_NOSIGNAL);
  Reply r = ReadUntilClosed(fd, t0, timeout_s);
  ::close(fd);
  return r;
}

Json ParseReply(const Reply& r) {
  const Json j = Json::parse(r.text, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("ok")) {
    ADD_FAILURE() << "not a JSON reply: '" << r.text << "' after " << r.seconds << " s";
    return Json{{"ok", false}, {"error", "<no reply>"}};
  }
  return j;
}

// A client that sends one byte of `text` every `interval_ms` and never a newline, until the
// daemon closes the connection, `text` runs out, or Stop(). Records when it was cut off.
class Dribbler {
 public:
  Dribbler(const std::string& path, std::string text, int interval_ms)
      : fd_(Connect(path)), t0_(Clock::now()), thread_([this, text, interval_ms] { Run(text, interval_ms); }) {}
  ~Dribbler() {
    Stop();
    if (fd_ >= 0) ::close(fd_);
  }
  void Stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  bool connected() const { return fd_ >= 0; }
  bool finished() const { return finished_; }    // cut off, out of text, or stopped
  const Reply& reply() const { return reply_; }  // after Stop()
  int bytes_sent() const { return sent_; }

 private:
  void Run(const std::string& text, int interval_ms) {
    if (fd_ < 0) return;
    for (std::size_t i = 0; i < text.size() && !stop_; ++i) {
      if (::send(fd_, &text[i], 1, MSG_NOSIGNAL) != 1) break;
      ++sent_;
      // Wait out the interval, watching for the daemon's reply and close.
      const auto next = Clock::now() + std::chrono::milliseconds(interval_ms);
      while (!stop_ && Clock::now() < next && !reply_.closed) {
        Reply part = ReadUntilClosed(fd_, Clock::now(), 0.05);
        reply_.text += part.text;
        reply_.closed = part.closed;
      }
      if (reply_.closed) break;
    }
    reply_.seconds = SecondsSince(t0_);
    finished_ = true;
  }
  int fd_;
  Clock::time_point t0_;
  std::atomic<bool> stop_{false};
  std::atomic<int> sent_{0};
  std::atomic<bool> finished_{false};
  Reply reply_;
  std::thread thread_;
};

class DaemonClients : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = test::TempDir("capture-daemon"); }
  void TearDown() override {
    if (pid_ > 0) {  // a test that failed half-way: do not leave a daemon behind
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
    if (!HasFailure()) fs::remove_all(dir_);
  }

  void Start() {
    socket_ = dir_ + "/sock/capture.sock";
    const std::string bin = test::BinDir() + "/mdreg-capture";
    const std::string pcd = test::DataDir() + "/kinect/grabber_sequences/pcd";
    const std::string out = dir_ + "/out", log = dir_ + "/daemon.log";
    std::vector<std::string> args = {bin,     "daemon", "--fps",    "30",    "--loop",   "--source", pcd,
                                     "--out", out,      "--socket", socket_, "--gap-ms", "50"};
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    posix_spawn_file_actions_adddup2(&actions, 1, 2);
    ASSERT_EQ(posix_spawn(&pid_, bin.c_str(), &actions, nullptr, argv.data(), environ), 0) << bin;
    posix_spawn_file_actions_destroy(&actions);
    for (int i = 0; i < 200 && !fs::exists(socket_); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    ASSERT_TRUE(fs::exists(socket_)) << "the daemon did not create " << socket_;
  }

  // The daemon's exit code, or -1 if it has not exited within `timeout_s` (then it is killed).
  int WaitExit(double timeout_s) {
    const auto t0 = Clock::now();
    int status = 0;
    while (SecondsSince(t0) < timeout_s) {
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return -1;
  }

  void StopBySigterm() {
    ::kill(pid_, SIGTERM);
    EXPECT_EQ(WaitExit(10), 0) << "the daemon did not exit 0 within 10 s of SIGTERM";
  }
  bool StatusOk() {
    const Reply r = Exchange(socket_, "status\n", 5);
    return ParseReply(r).value("ok", false);
  }

  std::vector<int> OpenIdle(int n) {
    std::vector<int> fds;
    for (int i = 0; i < n; ++i) {
      const int fd = Connect(socket_);
      EXPECT_GE(fd, 0) << "idle connection " << i;
      if (fd >= 0) fds.push_back(fd);
    }
    return fds;
  }
  static void CloseAll(std::vector<int>* fds) {
    for (int fd : *fds) ::close(fd);
    fds->clear();
  }

  std::string dir_, socket_;
  pid_t pid_ = -1;
};

// Before the fix the daemon read one client at a time with a 2 s timeout per recv: ten idle
// connections delayed this status by about 20 s and the dribbler then held the daemon for a minute.
TEST_F(DaemonClients, IdleAndDribblingClientsDoNotDelayAStatus) {
  Start();
  std::vector<int> idle = OpenIdle(10);
  Dribbler dribbler(socket_, "snap " + std::string(40, 'd'), 1500);
  ASSERT_TRUE(dribbler.connected());
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  // Within the idle clients' 2 s deadline: three status requests, each answered at once.
  for (int i = 0; i < 3; ++i) {
    const Reply r = Exchange(socket_, "status\n");
    const Json j = ParseReply(r);
    EXPECT_TRUE(j["ok"].get<bool>()) << r.text;
    EXPECT_EQ(j.value("backend", ""), "replay") << r.text;
    EXPECT_TRUE(r.closed);
    EXPECT_LT(r.seconds, 1.0) << "status " << i << " waited behind the idle and dribbling clients";
  }
  // The idle clients are told why and closed once their deadline has passed.
  for (int fd : idle) {
    const Reply r = ReadUntilClosed(fd, Clock::now(), 10);
    EXPECT_TRUE(r.closed);
    EXPECT_NE(r.text.find("\"ok\":false"), std::string::npos) << r.text;
    EXPECT_NE(r.text.find("2000 ms"), std::string::npos) << r.text;
  }
  CloseAll(&idle);
  dribbler.Stop();
  StopBySigterm();
}

TEST_F(DaemonClients, ADribblerIsCutOffAtItsDeadline) {
  Start();
  // A valid request, one byte every 400 ms: its newline would come at 2.4 s, past the 2 s deadline.
  Dribbler dribbler(socket_, "status\n", 400);
  ASSERT_TRUE(dribbler.connected());
  for (int i = 0; i < 200 && !dribbler.finished(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  dribbler.Stop();
  const Reply& r = dribbler.reply();
  EXPECT_TRUE(r.closed) << "the daemon let a dribbler run past its deadline: " << r.text;
  EXPECT_LT(dribbler.bytes_sent(), 7) << "the whole request got through";
  const Json j = ParseReply(r);
  EXPECT_FALSE(j["ok"].get<bool>());
  EXPECT_NE(j.value("error", "").find("2000 ms"), std::string::npos) << r.text;
  EXPECT_GE(r.seconds, 1.9) << "closed before its deadline";
  EXPECT_LT(r.seconds, 6.0);
  // The daemon goes on.
  EXPECT_TRUE(StatusOk());
  StopBySigterm();
}

TEST_F(DaemonClients, ConnectionsBeyondTheCapAreRefusedPolitely) {
  Start();
  const int cap = DaemonOptions().max_clients;
  std::vector<int> held = OpenIdle(cap);
  ASSERT_EQ(static_cast<int>(held.size()), cap);
  // Beyond the cap: an error reply naming the limit, then the connection is closed.
  for (int i = 0; i < 3; ++i) {
    const Reply r = Exchange(socket_, "status\n", 5);
    EXPECT_TRUE(r.closed) << r.text;
    const Json j = ParseReply(r);
    EXPECT_FALSE(j["ok"].get<bool>()) << r.text;
    EXPECT_NE(j.value("error", "").find(std::to_string(cap) + " connections"), std::string::npos) << r.text;
  }
  // Those held connections still get served within their deadline.
  for (int k = 0; k < 2; ++k) {
    ::send(held.back(), "status\n", 7, MSG_NOSIGNAL);
    const Reply r = ReadUntilClosed(held.back(), Clock::now(), 5);
    EXPECT_TRUE(ParseReply(r)["ok"].get<bool>()) << r.text;
    ::close(held.back());
    held.pop_back();
  }
  CloseAll(&held);
  // Once they are gone a normal client is served again.
  EXPECT_TRUE(StatusOk());
  StopBySigterm();
}

TEST_F(DaemonClients, OversizedRequestsAreRefused) {
  Start();
  // An endless line: cut off with an error as soon as it passes the limit, not at the deadline.
  {
    const auto t0 = Clock::now();
    const int fd = Connect(socket_);
    ASSERT_GE(fd, 0);
    const std::string chunk(4096, 'x');
    for (int i = 0; i < 256; ++i)  // up to 1 MB, until the daemon stops reading
      if (::send(fd, chunk.data(), chunk.size(), MSG_NOSIGNAL | MSG_DONTWAIT) <= 0) break;
    const Reply r = ReadUntilClosed(fd, t0, 10);
    ::close(fd);
    EXPECT_TRUE(r.closed);
    const Json j = ParseReply(r);
    EXPECT_FALSE(j["ok"].get<bool>());
    EXPECT_NE(j.value("error", "").find("longer than " + std::to_string(kMaxRequestBytes)), std::string::npos)
        << r.text;
    EXPECT_LT(r.seconds, 1.9) << "an endless line was only stopped by the deadline";
  }
  // The boundary: kMaxRequestBytes is allowed (and then fails to parse), one more is not.
  {
    const Json at = ParseReply(Exchange(socket_, std::string(kMaxRequestBytes, 'x') + "\n"));
    EXPECT_FALSE(at["ok"].get<bool>());
    EXPECT_NE(at.value("error", "").find("unknown command"), std::string::npos) << at.dump();
    const Json over = ParseReply(Exchange(socket_, std::string(kMaxRequestBytes + 1, 'x') + "\n"));
    EXPECT_FALSE(over["ok"].get<bool>());
    EXPECT_NE(over.value("error", "").find("longer than"), std::string::npos) << over.dump();
  }
  EXPECT_TRUE(StatusOk());
  StopBySigterm();
}

TEST_F(DaemonClients, ASnapDoesNotBlockOtherClients) {
  Start();
  // A snap with a 3 s gap, in flight while other clients are served.
  const auto t0 = Clock::now();
  const int snap = Connect(socket_);
  ASSERT_GE(snap, 0);
  ::send(snap, "snap slow 3000\n", 15, MSG_NOSIGNAL);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  for (int i = 0; i < 3; ++i) {
    const Reply r = Exchange(socket_, "status\n", 5);
    EXPECT_TRUE(ParseReply(r)["ok"].get<bool>()) << r.text;
    EXPECT_LT(r.seconds, 1.0) << "status waited for the snap";
  }
  // The same name while it is being written: refused; another name: written alongside.
  const Json same = ParseReply(Exchange(socket_, "snap slow 0\n", 5));
  EXPECT_FALSE(same["ok"].get<bool>()) << same.dump();
  const Json other = ParseReply(Exchange(socket_, "snap quick 0\n", 10));
  EXPECT_TRUE(other["ok"].get<bool>()) << other.dump();
  pollfd pending{snap, POLLIN, 0};
  EXPECT_EQ(::poll(&pending, 1, 0), 0) << "the slow snap answered first: the quick one waited for it";
  // The slow snap's reply comes after its gap; no deadline cuts a running command.
  const Reply r = ReadUntilClosed(snap, t0, 20);
  ::close(snap);
  const Json j = ParseReply(r);
  EXPECT_TRUE(j["ok"].get<bool>()) << r.text;
  EXPECT_GE(r.seconds, 3.0);
  EXPECT_EQ(LoadMeta(dir_ + "/out/slow/meta.json")["gap_ms"], 3000);
  EXPECT_TRUE(fs::exists(dir_ + "/out/quick/B.pcd"));
  const Json s = ParseReply(Exchange(socket_, "status\n"));
  EXPECT_EQ(s.value("scenes_written", -1), 2) << s.dump();
  StopBySigterm();
}

TEST_F(DaemonClients, StopWorksWithConnectionsOpen) {
  Start();
  std::vector<int> idle = OpenIdle(5);
  Dribbler dribbler(socket_, "statu", 200);
  const int rec = Connect(socket_);
  ASSERT_GE(rec, 0);
  ASSERT_EQ(::send(rec, "record start rec\n", 17, MSG_NOSIGNAL), 17);
  EXPECT_TRUE(ParseReply(ReadUntilClosed(rec, Clock::now(), 10))["ok"].get<bool>());
  ::close(rec);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));

  const Reply stop = Exchange(socket_, "stop\n", 5);
  EXPECT_TRUE(ParseReply(stop)["ok"].get<bool>()) << stop.text;
  EXPECT_EQ(WaitExit(10), 0);
  EXPECT_FALSE(fs::exists(socket_));
  // The open connections were told and closed.
  for (int fd : idle) {
    const Reply r = ReadUntilClosed(fd, Clock::now(), 2);
    EXPECT_TRUE(r.closed);
    EXPECT_NE(r.text.find("stopping"), std::string::npos) << r.text;
  }
  CloseAll(&idle);
  dribbler.Stop();
  EXPECT_TRUE(dribbler.reply().closed);
  EXPECT_TRUE(LoadMeta(dir_ + "/out/rec/meta.json")["complete"].get<bool>());
}

TEST_F(DaemonClients, SigtermAbandonsASnapInItsGapAndExits) {
  Start();
  std::vector<int> idle = OpenIdle(3);
  const int snap = Connect(socket_);
  ASSERT_GE(snap, 0);
  ::send(snap, "snap never 600000\n", 18, MSG_NOSIGNAL);  // a 10 min gap
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  ::kill(pid_, SIGTERM);
  EXPECT_EQ(WaitExit(10), 0) << "the daemon waited out the snap's gap";
  const Reply r = ReadUntilClosed(snap, Clock::now(), 2);
  ::close(snap);
  const Json j = ParseReply(r);
  EXPECT_FALSE(j["ok"].get<bool>());
  EXPECT_NE(j.value("error", "").find("stopping"), std::string::npos) << r.text;
  EXPECT_FALSE(fs::exists(dir_ + "/out/never"));
  EXPECT_FALSE(fs::exists(socket_));
  CloseAll(&idle);
  // Nothing half-written is left visible.
  for (const auto& e : fs::directory_iterator(dir_ + "/out"))
    EXPECT_EQ(e.path().filename().string()[0], '.') << e.path();
}

}  // namespace
}  // namespace mdreg
