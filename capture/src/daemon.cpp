#include "daemon.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <memory>
#include <sstream>
#include <thread>

#include "mdreg/error.hpp"

namespace mdreg {

namespace fs = std::filesystem;

Command ParseCommand(const std::string& line) {
  if (line.empty()) throw Error("empty request");
  if (line.size() > kMaxRequestBytes)
    throw Error("request is " + std::to_string(line.size()) + " bytes, over " + std::to_string(kMaxRequestBytes));
  for (unsigned char c : line)
    if (c < 0x20 || c > 0x7e) throw Error("request contains a byte 0x" + std::to_string(int(c)) +
                                           " that is not printable ASCII");
  std::vector<std::string> words;
  std::size_t start = 0;
  while (true) {
    const std::size_t sp = line.find(' ', start);
    const std::string w = line.substr(start, sp == std::string::npos ? std::string::npos : sp - start);
    if (w.empty()) throw Error("request has an empty word (leading, trailing or double space)");
    words.push_back(w);
    if (sp == std::string::npos) break;
    start = sp + 1;
  }
  Command c;
  const std::string& verb = words[0];
  auto arity = [&](std::size_t lo, std::size_t hi) {
    if (words.size() < lo || words.size() > hi)
      throw Error("'" + verb + "' takes " + std::to_string(lo - 1) +
                  (hi != lo ? ".." + std::to_string(hi - 1) : std::string()) + " arguments, got " +
                  std::to_string(words.size() - 1));
  };
  if (verb == "status") {
    arity(1, 1);
    c.kind = Command::kStatus;
  } else if (verb == "stop") {
    arity(1, 1);
    c.kind = Command::kStop;
  } else if (verb == "snap") {
    arity(2, 3);
    c.kind = Command::kSnap;
    c.name = words[1];
    CheckSceneName(c.name);
    if (words.size() == 3) {
      const std::string& g = words[2];
      if (g.size() > 7 || g.find_first_not_of("0123456789") != std::string::npos)
        throw Error("snap gap-ms '" + g + "' is not a whole number of milliseconds up to 3600000");
      c.gap_ms = std::stoi(g);
      if (c.gap_ms > 3600000) throw Error("snap gap-ms " + g + " is over 3600000");
    }
  } else if (verb == "record") {
    arity(2, 3);
    if (words[1] == "start") {
      c.kind = Command::kRecordStart;
      if (words.size() == 3) {
        c.name = words[2];
        CheckSceneName(c.name);
      }
    } else if (words[1] == "stop") {
      arity(2, 2);
      c.kind = Command::kRecordStop;
    } else {
      throw Error("'record' takes start or stop, got '" + words[1] + "'");
    }
  } else {
    throw Error("unknown command '" + verb + "' (snap, record, status, stop)");
  }
  return c;
}

void DaemonOptions::Check() const {
  if (out_dir.empty()) throw Error("daemon option out_dir: --out is required");
  if (gap_ms < 0) throw Error("daemon option gap_ms: must be >= 0");
  if (average < 1 || average > 1000) throw Error("daemon option average: outside [1, 1000]");
  if (queue_capacity < 1 || queue_capacity > 1024) throw Error("daemon option queue_capacity: outside [1, 1024]");
  if (writer_threads < 1 || writer_threads > 16) throw Error("daemon option writer_threads: outside [1, 16]");
}

Json DaemonOptions::ToJson() const {
  const char* formats[] = {"binary_compressed", "binary", "ascii"};
  return {{"out_dir", out_dir}, {"socket_path", socket_path}, {"gap_ms", gap_ms}, {"average", average},
          {"format", formats[static_cast<int>(format)]}, {"queue_capacity", queue_capacity},
          {"writer_threads", writer_threads}, {"client_timeout_ms", client_timeout_ms}};
}

std::string DefaultSocketPath() {
  const char* xdg = std::getenv("XDG_RUNTIME_DIR");
  if (xdg && *xdg) return std::string(xdg) + "/mdreg-capture/capture.sock";
  return "/tmp/mdreg-capture-" + std::to_string(::getuid()) + "/capture.sock";
}

namespace {

int g_signal_pipe[2] = {-1, -1};

void OnSignal(int sig) {
  const char c = static_cast<char>(sig);
  [[maybe_unused]] ssize_t n = ::write(g_signal_pipe[1], &c, 1);
}

// The socket directory must be ours and 0700, so that only we can reach the socket.
void PrepareSocketDir(const fs::path& dir) {
  struct stat st {};
  if (::lstat(dir.c_str(), &st) != 0) {
    if (errno != ENOENT) throw Error("socket directory " + dir.string() + ": " + std::strerror(errno));
    if (::mkdir(dir.c_str(), 0700) != 0)
      throw Error("cannot create socket directory " + dir.string() + ": " + std::strerror(errno));
    if (::lstat(dir.c_str(), &st) != 0) throw Error("socket directory " + dir.string() + ": " + std::strerror(errno));
  }
  if (!S_ISDIR(st.st_mode)) throw Error("socket directory " + dir.string() + " is not a directory (or is a symlink)");
  if (st.st_uid != ::getuid())
    throw Error("socket directory " + dir.string() + " belongs to uid " + std::to_string(st.st_uid) + ", not to us");
  if ((st.st_mode & 077) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof(mode), "%04o", st.st_mode & 07777);
    throw Error("socket directory " + dir.string() + " has mode " + mode + ": it must be 0700");
  }
}

sockaddr_un Address(const std::string& path) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.size() >= sizeof(addr.sun_path)) throw Error("socket path is too long: " + path);
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  return addr;
}

struct Fd {
  int fd = -1;
  explicit Fd(int f) : fd(f) {}
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

void WriteAll(int fd, const std::string& s) {
  std::size_t off = 0;
  while (off < s.size()) {
    const ssize_t n = ::send(fd, s.data() + off, s.size() - off, MSG_NOSIGNAL);
    if (n <= 0) return;  // the client went away: its loss
    off += static_cast<std::size_t>(n);
  }
}

// Reads one line (without '\n'); false on timeout, EOF or an overlong line (error set).
bool ReadLine(int fd, std::string* line, std::string* error, std::size_t max_bytes) {
  line->clear();
  char buf[256];
  while (true) {
    const ssize_t n = ::recv(fd, buf, sizeof(buf), 0);
    if (n < 0) {
      *error = errno == EAGAIN || errno == EWOULDBLOCK ? "timeout waiting for a request line" : std::strerror(errno);
      return false;
    }
    if (n == 0) {
      *error = "connection closed before a newline";
      return false;
    }
    for (ssize_t i = 0; i < n; ++i) {
      if (buf[i] == '\n') return true;
      line->push_back(buf[i]);
      if (line->size() > max_bytes) {
        *error = "line longer than " + std::to_string(max_bytes) + " bytes";
        return false;
      }
    }
  }
}

class Daemon {
 public:
  Daemon(const SourceOptions& source, const DaemonOptions& options, const Json& config)
      : source_options_(source), options_(options), config_(config), grabber_(source) {}

  int Run() {
    options_.Check();
    CheckOutputDir(options_.out_dir);
    const std::string path = options_.socket_path.empty() ? DefaultSocketPath() : options_.socket_path;
    PrepareSocketDir(fs::path(path).parent_path().empty() ? fs::path(".") : fs::path(path).parent_path());
    Fd listener(::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
    if (listener.fd < 0) throw Error(std::string("socket: ") + std::strerror(errno));
    const sockaddr_un addr = Address(path);
    struct stat st {};
    if (::lstat(path.c_str(), &st) == 0) {
      if (!S_ISSOCK(st.st_mode)) throw Error(path + " exists and is not a socket");
      Fd probe(::socket(AF_UNIX, SOCK_STREAM, 0));
      if (::connect(probe.fd, reinterpret_cast<const sockaddr*>(&addr), sizeof(addr)) == 0)
        throw Error("a daemon is already listening on " + path);
      ::unlink(path.c_str());  // stale socket of a dead daemon
    }
    const mode_t old = ::umask(0177);  // the socket is created 0600
    const int rc = ::bind(listener.fd, reinterpret_cast<const sockaddr*>(&addr), sizeof(addr));
    ::umask(old);
    if (rc != 0) throw Error("bind " + path + ": " + std::strerror(errno));
    ::chmod(path.c_str(), 0600);
    if (::listen(listener.fd, 8) != 0) throw Error(std::string("listen: ") + std::strerror(errno));

    if (::pipe2(g_signal_pipe, O_CLOEXEC | O_NONBLOCK) != 0) throw Error("pipe2 failed");
    struct sigaction sa {};
    sa.sa_handler = OnSignal;
    sigemptyset(&sa.sa_mask);
    ::sigaction(SIGTERM, &sa, nullptr);
    ::sigaction(SIGINT, &sa, nullptr);
    ::signal(SIGPIPE, SIG_IGN);

    grabber_.Start();
    std::fprintf(stderr, "mdreg-capture daemon: listening on %s, writing to %s\n", path.c_str(),
                 options_.out_dir.c_str());
    bool running = true;
    while (running) {
      pollfd fds[2] = {{listener.fd, POLLIN, 0}, {g_signal_pipe[0], POLLIN, 0}};
      if (::poll(fds, 2, 500) < 0) {
        if (errno == EINTR) continue;
        throw Error(std::string("poll: ") + std::strerror(errno));
      }
      if (fds[1].revents & POLLIN) {
        std::fprintf(stderr, "mdreg-capture daemon: signal received, finishing\n");
        break;
      }
      if (fds[0].revents & POLLIN) {
        Fd client(::accept4(listener.fd, nullptr, nullptr, SOCK_CLOEXEC));
        if (client.fd < 0) continue;
        running = Serve(client.fd);
      }
    }
    StopRecording();
    grabber_.Stop();
    ::unlink(path.c_str());
    std::fprintf(stderr, "mdreg-capture daemon: stopped\n");
    return 0;
  }

 private:
  // One request, one reply. Returns false when the daemon should stop.
  bool Serve(int fd) {
    ucred cred{};
    socklen_t len = sizeof(cred);
    if (::getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cred, &len) == 0 && cred.uid != ::getuid() && cred.uid != 0) {
      WriteAll(fd, Reply(false, "permission denied").dump() + "\n");
      return true;
    }
    timeval tv{options_.client_timeout_ms / 1000, (options_.client_timeout_ms % 1000) * 1000};
    ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
    std::string line, error;
    if (!ReadLine(fd, &line, &error, kMaxRequestBytes)) {
      WriteAll(fd, Reply(false, error).dump() + "\n");
      return true;
    }
    Json reply;
    bool keep = true;
    try {
      const Command c = ParseCommand(line);
      switch (c.kind) {
        case Command::kStatus: reply = Status(); break;
        case Command::kStop:
          reply = Reply(true, "");
          keep = false;
          break;
        case Command::kSnap: reply = Snap(c); break;
        case Command::kRecordStart: reply = RecordStart(c); break;
        case Command::kRecordStop: reply = RecordStop(); break;
      }
    } catch (const std::exception& e) {
      last_error_ = e.what();
      reply = Reply(false, e.what());
    }
    WriteAll(fd, reply.dump() + "\n");
    return keep;
  }

  static Json Reply(bool ok, const std::string& error) {
    Json j{{"ok", ok}};
    if (!ok) j["error"] = error;
    return j;
  }

  Json Snap(const Command& c) {
    PairOptions p;
    p.scene = c.name;
    p.gap_ms = c.gap_ms >= 0 ? c.gap_ms : options_.gap_ms;
    p.average = options_.average;
    p.format = options_.format;
    p.Check();
    if (fs::exists(fs::path(options_.out_dir) / p.scene)) throw Error("scene " + p.scene + " already exists");
    const int timeout_ms = 5000 + 200 * p.average;
    Snapshot a = MakeSnapshot(grabber_.TakeNext(p.average, timeout_ms));
    std::this_thread::sleep_for(std::chrono::milliseconds(p.gap_ms));
    Snapshot b = MakeSnapshot(grabber_.TakeNext(p.average, timeout_ms));
    Json config = config_;
    config["pair"] = p.ToJson();
    const std::string path =
        WriteScene(options_.out_dir, p.scene, a.frame, b.frame, PairMeta(grabber_.Describe(), p, a, b, config), p.format);
    ++scenes_written_;
    Json r = Reply(true, "");
    r["scene"] = p.scene;
    r["path"] = path;
    return r;
  }

  Json RecordStart(const Command& c) {
    if (recorder_) throw Error("already recording " + recorder_->Path() + " (record stop first)");
    RecordOptions r;
    r.scene = c.name.empty() ? "record-" + UtcStamp() : c.name;
    r.queue_capacity = options_.queue_capacity;
    r.writer_threads = options_.writer_threads;
    r.format = options_.format;
    Json config = config_;
    config["record"] = r.ToJson();
    recorder_ = std::make_unique<Recorder>(options_.out_dir, r, grabber_.Describe(), config);
    Recorder* rec = recorder_.get();
    sink_ = grabber_.AddSink([rec](const SourceFrame& f) { rec->Offer(f); },
                             [rec](const std::string& error) { rec->NoteError(error); });
    Json reply = Reply(true, "");
    reply["scene"] = r.scene;
    reply["path"] = recorder_->Path();
    return reply;
  }

  Json RecordStop() {
    if (!recorder_) throw Error("not recording");
    Json reply = Reply(true, "");
    reply["path"] = recorder_->Path();
    reply["stats"] = StopRecording().ToJson();
    return reply;
  }

  RecordStats StopRecording() {
    if (!recorder_) return {};
    grabber_.RemoveSink(sink_);
    RecordStats s = recorder_->Finish();
    last_record_ = s;
    recorder_.reset();
    return s;
  }

  Json Status() {
    Json j = Reply(true, "");
    const Json d = grabber_.Describe();
    const Json g = grabber_.Status();
    j["backend"] = d.value("backend", "");
    j["device"] = d.value("device", Json::object());
    j["uri"] = d.value("uri", "");
    j["state"] = g["state"];
    j["fps"] = g["fps"];
    j["frames"] = g["frames"];
    j["reconnects"] = g["reconnects"];
    const RecordStats s = recorder_ ? recorder_->Stats() : last_record_;
    j["recording"] = recorder_ != nullptr;
    if (recorder_) j["recording_path"] = recorder_->Path();
    j["frames_written"] = s.written;
    j["drops"] = s.dropped;
    j["queue_depth"] = s.queue_depth;
    struct statvfs vfs {};
    j["disk_free_bytes"] = ::statvfs(options_.out_dir.c_str(), &vfs) == 0
                               ? Json(static_cast<std::uint64_t>(vfs.f_bavail) * vfs.f_frsize)
                               : Json(nullptr);
    std::string err = s.last_error;
    if (err.empty()) err = g.value("last_error", "");
    if (err.empty()) err = last_error_;
    j["last_error"] = err;
    j["scenes_written"] = scenes_written_;
    return j;
  }

  SourceOptions source_options_;
  DaemonOptions options_;
  Json config_;
  Grabber grabber_;
  std::unique_ptr<Recorder> recorder_;
  int sink_ = -1;
  RecordStats last_record_;
  std::string last_error_;
  int scenes_written_ = 0;
};

}  // namespace

int RunDaemon(const SourceOptions& source, const DaemonOptions& options, const Json& config) {
  Daemon d(source, options, config);
  return d.Run();
}

std::string SendCommand(const std::string& socket_path, const std::string& request, int timeout_ms) {
  Fd s(::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
  const sockaddr_un addr = Address(socket_path);
  if (::connect(s.fd, reinterpret_cast<const sockaddr*>(&addr), sizeof(addr)) != 0)
    throw Error("no daemon at " + socket_path + ": " + std::strerror(errno));
  timeval tv{timeout_ms / 1000, (timeout_ms % 1000) * 1000};
  ::setsockopt(s.fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  WriteAll(s.fd, request + "\n");
  std::string line, error;
  if (!ReadLine(s.fd, &line, &error, 1 << 20)) throw Error("no reply from " + socket_path + ": " + error);
  return line;
}

}  // namespace mdreg
