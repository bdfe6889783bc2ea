// Worker processes by hand with POSIX calls: no library we use (Boost.Process needs Asio for a
// read with a deadline, and knows no process groups) waits on a socket with a deadline and a
// cancellation flag, kills a process group and tells a signal from an exit in a few lines.
#include "plugin_host/supervisor.hpp"

#include <dlfcn.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <sstream>

#include "mdreg/error.hpp"

extern char** environ;

namespace mdreg::plugin {

namespace {

using Clock = std::chrono::steady_clock;
using Bytes = std::vector<std::uint8_t>;
constexpr int kTickMs = 50;  // how often a waiting call looks at the interruption flag
// Starting a worker (loading a library, importing a module and mdreg._core) may take this long
// even when calls are limited to less: a start is not the plugin's Compute.
constexpr double kStartTimeoutS = 60;

std::atomic<bool> g_interrupted{false};
std::atomic<std::uint64_t> g_interrupted_calls{0};

Clock::time_point After(double seconds) {
  return Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

std::string Seconds(double s) {
  std::ostringstream o;
  o << s;
  return o.str();
}

// How a reaped worker ended, as a failure reason.
std::string Ending(int status) {
  if (WIFSIGNALED(status)) {
    const int sig = WTERMSIG(status);
    const char* abbrev = ::sigabbrev_np(sig);
    return "crashed (signal " + std::to_string(sig) + (abbrev ? std::string(" SIG") + abbrev : "") + ")";
  }
  if (WIFEXITED(status)) return "exited with status " + std::to_string(WEXITSTATUS(status));
  return "ended (wait status " + std::to_string(status) + ")";
}

// Kills the worker's process group (it and anything it started) and reaps it; its wait status.
int Reap(int pid, int fd) {
  if (fd >= 0) ::close(fd);
  ::kill(-pid, SIGKILL);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  return status;
}

enum class Outcome { kOk, kClosed, kTimedOut, kInterrupted, kMalformed };

// Sends `out` (may be empty) and reads one frame into `reply`, until `deadline`.
Outcome Exchange(int fd, const Bytes& out, Message* reply, Clock::time_point deadline, std::string* detail) {
  std::size_t sent = 0;
  std::uint8_t header[8];
  std::size_t got_header = 0;
  Bytes body;
  std::size_t got_body = 0;
  bool have_length = false;
  for (;;) {
    if (g_interrupted) return Outcome::kInterrupted;
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
    if (left <= 0) return Outcome::kTimedOut;
    pollfd p{fd, static_cast<short>(POLLIN | (sent < out.size() ? POLLOUT : 0)), 0};
    const int r = ::poll(&p, 1, static_cast<int>(std::min<long long>(left, kTickMs)));
    if (r < 0 && errno != EINTR) return Outcome::kClosed;
    if (r <= 0) continue;
    if ((p.revents & POLLOUT) && sent < out.size()) {
      const ssize_t n = ::send(fd, out.data() + sent, out.size() - sent, MSG_NOSIGNAL);
      if (n < 0 && errno != EAGAIN && errno != EINTR) return Outcome::kClosed;
      if (n > 0) sent += static_cast<std::size_t>(n);
    }
    if (p.revents & (POLLIN | POLLHUP | POLLERR)) {
      ssize_t n;
      if (!have_length) {
        n = ::read(fd, header + got_header, 8 - got_header);
      } else {
        n = ::read(fd, body.data() + got_body, body.size() - got_body);
      }
      if (n == 0) return Outcome::kClosed;
      if (n < 0) {
        if (errno == EAGAIN || errno == EINTR) continue;
        return Outcome::kClosed;
      }
      if (!have_length) {
        got_header += static_cast<std::size_t>(n);
        if (got_header < 8) continue;
        try {
          body.resize(FrameLength(header));
        } catch (const std::exception& e) {
          *detail = e.what();
          return Outcome::kMalformed;
        }
        have_length = true;
      } else {
        got_body += static_cast<std::size_t>(n);
      }
      if (have_length && got_body == body.size()) {
        try {
          *reply = DecodeBody(body);
        } catch (const std::exception& e) {
          *detail = e.what();
          return Outcome::kMalformed;
        }
        if (!reply->is_object() || !reply->contains("ok") || !reply->at("ok").is_boolean()) {
          *detail = "a reply without \"ok\"";
          return Outcome::kMalformed;
        }
        return Outcome::kOk;
      }
    }
  }
}

}  // namespace

void Interrupt() noexcept { g_interrupted = true; }

std::uint64_t InterruptedCalls() { return g_interrupted_calls; }

std::string WorkerExecutable() {
  namespace fs = std::filesystem;
  std::vector<fs::path> dirs;
  Dl_info info{};
  std::error_code ec;
  if (::dladdr(reinterpret_cast<void*>(&WorkerExecutable), &info) && info.dli_fname && *info.dli_fname) {
    const fs::path holder = fs::weakly_canonical(info.dli_fname, ec);
    if (!ec) dirs.push_back(holder.parent_path());
  }
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) dirs.push_back(self.parent_path());
  for (const fs::path& d : dirs) {
    const fs::path worker = d / "mdreg-plugin-worker";
    if (::access(worker.c_str(), X_OK) == 0) return worker.string();
  }
  std::string where;
  for (const fs::path& d : dirs) where += (where.empty() ? "" : ", ") + d.string();
  throw Error("mdreg-plugin-worker not found (looked in " + where +
              "): it runs C++ plugins apart from mdreg; build it with mdreg (target mdreg-plugin-worker)");
}

Workers::Workers(std::vector<std::string> command, std::string what)
    : command_(std::move(command)), what_(std::move(what)) {
  if (command_.empty()) throw Error("plugin " + what_ + ": no worker command");
}

Workers::~Workers() {
  for (const Process& p : idle_) Reap(p.pid, p.fd);
}

Workers::Process Workers::Spawn() const {
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0)
    throw Error("plugin " + what_ + ": socketpair: " + std::strerror(errno));
  // Above kWorkerFd, so that the child's dup2 onto it always clears close-on-exec.
  const int child_end = ::fcntl(sv[1], F_DUPFD_CLOEXEC, 10);
  ::close(sv[1]);
  if (child_end < 0) {
    ::close(sv[0]);
    throw Error("plugin " + what_ + ": fcntl: " + std::strerror(errno));
  }
  posix_spawn_file_actions_t actions;
  ::posix_spawn_file_actions_init(&actions);
  ::posix_spawn_file_actions_adddup2(&actions, child_end, kWorkerFd);
  ::posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
  ::posix_spawn_file_actions_adddup2(&actions, 2, 1);  // what a plugin prints never mixes into mdreg's stdout
  posix_spawnattr_t attr;
  ::posix_spawnattr_init(&attr);
  // Its own process group: a terminal's Ctrl-C reaches mdreg, which decides; the worker and what
  // it starts are killed together. Signals as at birth: the caller may ignore SIGINT or SIGPIPE.
  sigset_t none, defaults;
  sigemptyset(&none);
  sigemptyset(&defaults);
  for (int s : {SIGINT, SIGTERM, SIGPIPE, SIGHUP, SIGQUIT}) sigaddset(&defaults, s);
  ::posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETPGROUP | POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  ::posix_spawnattr_setpgroup(&attr, 0);
  ::posix_spawnattr_setsigmask(&attr, &none);
  ::posix_spawnattr_setsigdefault(&attr, &defaults);
  std::vector<char*> argv;
  for (const std::string& a : command_) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = -1;
  const int rc = ::posix_spawn(&pid, argv[0], &actions, &attr, argv.data(), environ);
  ::posix_spawn_file_actions_destroy(&actions);
  ::posix_spawnattr_destroy(&attr);
  ::close(child_end);
  if (rc != 0) {
    ::close(sv[0]);
    throw Error("plugin " + what_ + ": cannot start " + command_[0] + ": " + std::strerror(rc));
  }
  ::fcntl(sv[0], F_SETFL, ::fcntl(sv[0], F_GETFL) | O_NONBLOCK);
  return {pid, sv[0]};
}

Message Workers::Start(double timeout_s) {
  const auto deadline = After(timeout_s);
  Process p = Spawn();
  Message hello;
  std::string detail;
  const Outcome o = Exchange(p.fd, {}, &hello, deadline, &detail);
  if (o != Outcome::kOk) {
    const int status = Reap(p.pid, p.fd);
    if (o == Outcome::kTimedOut) throw Error("plugin timed out while loading (" + Seconds(timeout_s) + " s)");
    if (o == Outcome::kInterrupted) throw Error("interrupted while loading the plugin");
    if (o == Outcome::kMalformed) throw Error("plugin worker sent " + detail);
    throw Error("plugin " + Ending(status) + " while loading");
  }
  if (!hello.at("ok").get<bool>()) {
    Reap(p.pid, p.fd);
    throw Error(hello.value("error", std::string("refused to load")));
  }
  std::lock_guard<std::mutex> lock(mutex_);
  idle_.push_back(p);
  return hello.value("descriptors", Message::array());
}

Message Workers::Call(const Message& request, double timeout_s, const std::string& name) {
  const std::string who = "plugin " + name;
  if (g_interrupted) {
    ++g_interrupted_calls;
    throw Error(who + ": not run, the run was interrupted (TERM or INT)");
  }
  Process p;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!idle_.empty()) {
      p = idle_.back();
      idle_.pop_back();
    }
  }
  std::string detail;
  auto fail = [&](Outcome o, const char* when) -> Error {
    const int status = Reap(p.pid, p.fd);
    switch (o) {
      case Outcome::kTimedOut:
        return Error(who + " timed out after " + Seconds(timeout_s) + " s (run.plugin_timeout_s)" + when +
                     "; its worker was killed");
      case Outcome::kInterrupted:
        ++g_interrupted_calls;
        return Error(who + ": cut short, the run was interrupted (TERM or INT)");
      case Outcome::kMalformed:
        return Error(who + ": its worker sent " + detail + when);
      default:
        return Error(who + " " + Ending(status) + when);
    }
  };
  if (p.pid < 0) {
    p = Spawn();
    Message hello;
    const double start_s = std::max(timeout_s, kStartTimeoutS);
    const Outcome o = Exchange(p.fd, {}, &hello, After(start_s), &detail);
    if (o == Outcome::kTimedOut) {
      Reap(p.pid, p.fd);
      throw Error(who + " timed out while loading (" + Seconds(start_s) + " s); its worker was killed");
    }
    if (o != Outcome::kOk) throw fail(o, " while loading");
    if (!hello.at("ok").get<bool>()) {
      Reap(p.pid, p.fd);
      throw Error(who + ": " + hello.value("error", std::string("refused to load")));
    }
    const Message& d = hello.value("descriptors", Message::array());
    const int index = request.at("index").get<int>();
    if (!d.is_array() || index >= static_cast<int>(d.size()) || d[index].value("name", "") != name) {
      Reap(p.pid, p.fd);
      throw Error(who + ": the plugin registers other descriptors than when it was loaded (was it replaced?)");
    }
  }
  Message reply;
  const auto deadline = After(timeout_s);
  const Outcome o = Exchange(p.fd, EncodeFrame(request), &reply, deadline, &detail);
  if (o != Outcome::kOk) throw fail(o, "");
  {
    std::lock_guard<std::mutex> lock(mutex_);
    idle_.push_back(p);
  }
  if (!reply.at("ok").get<bool>()) throw Error(reply.value("error", who + " failed"));
  return reply;
}

namespace {

// A descriptor whose Compute is a call on the plugin's workers.
template <class Base, class In, class Out, Out (*Decode)(const Message&)>
class Remote final : public Base {
 public:
  Remote(std::shared_ptr<Workers> w, int index, std::string name, double timeout_s)
      : workers_(std::move(w)), index_(index), name_(std::move(name)), timeout_s_(timeout_s) {}
  Out Compute(const In& input) const override {
    return Decode(workers_->Call(EncodeRequest(index_, input), timeout_s_, name_));
  }

 private:
  std::shared_ptr<Workers> workers_;
  int index_;
  std::string name_;
  double timeout_s_;
};
using Remote2D = Remote<Descriptor2D, Image2D, Features2DOut, DecodeFeatures2D>;
using Remote3D = Remote<Descriptor3D, Cloud3D, Descriptors3DOut, DecodeDescriptors3D>;

}  // namespace

std::shared_ptr<const Descriptor2D> RemoteDescriptor2D(std::shared_ptr<Workers> workers, int index, std::string name,
                                                       double timeout_s) {
  return std::make_shared<Remote2D>(std::move(workers), index, std::move(name), timeout_s);
}

std::shared_ptr<const Descriptor3D> RemoteDescriptor3D(std::shared_ptr<Workers> workers, int index, std::string name,
                                                       double timeout_s) {
  return std::make_shared<Remote3D>(std::move(workers), index, std::move(name), timeout_s);
}

}  // namespace mdreg::plugin
