#include "daemon.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include "mdreg/error.hpp"

namespace mdreg {

namespace fs = std::filesystem;

Command ParseCommand(const std::string& line) {
  if (line.empty()) throw Error("empty request");
  if (line.size() > kMaxRequestBytes)
    throw Error("request is " + std::to_string(line.size()) + " bytes, over " + std::to_string(kMaxRequestBytes));
  for (unsigned char c : line)
    if (c < 0x20 || c > 0x7e) {
      char hex[8];
      std::snprintf(hex, sizeof hex, "0x%02x", c);
      throw Error(std::string("request contains the byte ") + hex + ", which is not printable ASCII");
    }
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
  if (client_timeout_ms < 10 || client_timeout_ms > 600000)
    throw Error("daemon option client_timeout_ms: outside [10, 600000]");
  if (max_clients < 1 || max_clients > 1000) throw Error("daemon option max_clients: outside [1, 1000]");
  if (max_snaps < 1 || max_snaps > 64) throw Error("daemon option max_snaps: outside [1, 64]");
}

Json DaemonOptions::ToJson() const {
  return {{"out_dir", out_dir},
          {"socket_path", socket_path},
          {"gap_ms", gap_ms},
          {"average", average},
          {"format", PcdFormatName(format)},
          {"queue_capacity", queue_capacity},
          {"writer_threads", writer_threads},
          {"client_timeout_ms", client_timeout_ms},
          {"max_clients", max_clients},
          {"max_snaps", max_snaps}};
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

using Clock = std::chrono::steady_clock;

// One connection of the event loop. A connection reads its request line, waits while its command
// runs (snap and record run on their own thread), then writes its reply and is closed.
struct Client {
  enum State { kReading, kRunning, kWriting };
  int fd = -1;
  State state = kReading;
  std::string in;              // request bytes so far (at most kMaxRequestBytes + 1)
  std::string out;             // reply bytes not yet sent
  Clock::time_point deadline;  // reading: the whole line by then; writing: the reply sent by then
};

// A command that runs on its own thread; its reply goes back to the event loop through done_.
struct Job {
  Command command;
  std::thread thread;
};

// The daemon. One thread runs a poll() loop over the listener and every connection, so that no
// client waits for another: reads and writes never block, each connection has a deadline, and
// status is answered in the loop. snap, record start and record stop (which wait for frames, the
// gap, the disk) run on a thread each and post their reply back; state they share with status is
// behind state_mutex_, held only to copy it.
class Daemon {
 public:
  Daemon(const SourceOptions& source, const DaemonOptions& options, const Json& config)
      : source_options_(source), options_(options), config_(config), grabber_(source) {}
  ~Daemon() {  // also after an error in the loop: no job thread may outlive us
    SignalStop();
    for (auto& [id, job] : jobs_)
      if (job.thread.joinable()) job.thread.join();
    for (auto& [id, c] : clients_)
      if (c.fd >= 0) ::close(c.fd);
    for (int fd : wake_pipe_)
      if (fd >= 0) ::close(fd);
  }

  int Run() {
    options_.Check();
    CheckOutputDir(options_.out_dir);
    const std::string path = options_.socket_path.empty() ? DefaultSocketPath() : options_.socket_path;
    PrepareSocketDir(fs::path(path).parent_path().empty() ? fs::path(".") : fs::path(path).parent_path());
    Fd listener(::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0));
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
    if (::listen(listener.fd, SOMAXCONN) != 0) throw Error(std::string("listen: ") + std::strerror(errno));

    if (::pipe2(g_signal_pipe, O_CLOEXEC | O_NONBLOCK) != 0) throw Error("pipe2 failed");
    if (::pipe2(wake_pipe_, O_CLOEXEC | O_NONBLOCK) != 0) throw Error("pipe2 failed");
    struct sigaction sa {};
    sa.sa_handler = OnSignal;
    sigemptyset(&sa.sa_mask);
    ::sigaction(SIGTERM, &sa, nullptr);
    ::sigaction(SIGINT, &sa, nullptr);
    ::signal(SIGPIPE, SIG_IGN);

    grabber_.Start();
    std::fprintf(stderr, "mdreg-capture daemon: listening on %s, writing to %s\n", path.c_str(),
                 options_.out_dir.c_str());
    Loop(listener.fd);
    for (auto& [id, c] : clients_) Close(c);
    clients_.clear();
    StopRecording();
    grabber_.Stop();
    ::unlink(path.c_str());
    std::fprintf(stderr, "mdreg-capture daemon: stopped\n");
    return 0;
  }

 private:
  // Until stop (command or signal) and until every running command has answered.
  void Loop(int listener) {
    Clock::time_point accept_pause_until{};  // out of descriptors: stop accepting for a while
    std::vector<pollfd> fds;
    std::vector<std::uint64_t> ids;  // clients_ key of fds[3 + i]
    while (!(stopping_ && jobs_.empty())) {
      const Clock::time_point now = Clock::now();
      fds.assign({{g_signal_pipe[0], POLLIN, 0},
                  {wake_pipe_[0], POLLIN, 0},
                  {now >= accept_pause_until ? listener : -1, POLLIN, 0}});
      ids.clear();
      Clock::time_point wake = now + std::chrono::milliseconds(500);
      for (const auto& [id, c] : clients_) {
        if (c.state == Client::kRunning) continue;  // nothing to read or write until its job answers
        fds.push_back({c.fd, static_cast<short>(c.state == Client::kReading ? POLLIN : POLLOUT), 0});
        ids.push_back(id);
        wake = std::min(wake, c.deadline);
      }
      if (accept_pause_until > now) wake = std::min(wake, accept_pause_until);
      const auto wait_ms = std::chrono::ceil<std::chrono::milliseconds>(wake - now).count();
      if (::poll(fds.data(), fds.size(), static_cast<int>(std::max<std::int64_t>(0, wait_ms))) < 0) {
        if (errno == EINTR) continue;
        throw Error(std::string("poll: ") + std::strerror(errno));
      }
      if (fds[0].revents & POLLIN) {
        char sig[16];
        while (::read(g_signal_pipe[0], sig, sizeof(sig)) > 0) {
        }
        std::fprintf(stderr, "mdreg-capture daemon: signal received, finishing\n");
        BeginStop();
      }
      if (fds[1].revents & POLLIN) CollectJobs();
      // Connections first, so that a client that hung up frees its place before new ones are counted.
      for (std::size_t i = 0; i < ids.size(); ++i) {
        const short ev = fds[3 + i].revents;
        auto it = clients_.find(ids[i]);
        if (ev == 0 || it == clients_.end()) continue;
        if (it->second.state == Client::kReading) {
          ReadRequest(it->first, it->second);
        } else if (it->second.state == Client::kWriting) {
          Flush(it->second);
        }
      }
      CloseFinished();
      if (fds[2].revents & POLLIN) Accept(listener, &accept_pause_until);
      ExpireDeadlines();
      CloseFinished();
    }
  }

  void Accept(int listener, Clock::time_point* pause_until) {
    for (int n = 0; n < 64; ++n) {  // a burst at a time, then the others get their turn
      const int fd = ::accept4(listener, nullptr, nullptr, SOCK_CLOEXEC | SOCK_NONBLOCK);
      if (fd < 0) {
        if (errno == EMFILE || errno == ENFILE || errno == ENOBUFS || errno == ENOMEM) {
          std::fprintf(stderr, "mdreg-capture daemon: accept: %s\n", std::strerror(errno));
          *pause_until = Clock::now() + std::chrono::milliseconds(100);
        }
        return;  // EAGAIN: nobody else waiting
      }
      Client c;
      c.fd = fd;
      c.deadline = Clock::now() + std::chrono::milliseconds(options_.client_timeout_ms);
      const std::uint64_t id = next_client_++;
      Client& added = clients_.emplace(id, std::move(c)).first->second;
      ucred cred{};
      socklen_t len = sizeof(cred);
      if (::getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cred, &len) == 0 && cred.uid != ::getuid() && cred.uid != 0) {
        Respond(added, Reply(false, "permission denied"));
      } else if (stopping_) {
        Respond(added, Reply(false, "daemon is stopping"));
      } else if (clients_.size() > static_cast<std::size_t>(options_.max_clients)) {
        Respond(added, Reply(false, "busy: " + std::to_string(options_.max_clients) +
                                        " connections are open, the daemon's limit; try again"));
      }
    }
  }

  // Reads what has arrived, at most up to one byte past the limit; answers a whole line.
  void ReadRequest(std::uint64_t id, Client& c) {
    char buf[kMaxRequestBytes + 1];
    const ssize_t n = ::recv(c.fd, buf, kMaxRequestBytes + 1 - c.in.size(), 0);
    if (n < 0) {
      if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) Close(c);
      return;
    }
    if (n == 0) {  // the client may have shut down only its sending side: tell it why
      Respond(c, Reply(false, "connection closed before a newline"));
      return;
    }
    const std::size_t old = c.in.size();
    c.in.append(buf, static_cast<std::size_t>(n));
    const std::size_t nl = c.in.find('\n', old);
    if (nl != std::string::npos) {
      Dispatch(id, c, c.in.substr(0, nl));
    } else if (c.in.size() > kMaxRequestBytes) {
      Respond(c, Reply(false, "request line longer than " + std::to_string(kMaxRequestBytes) + " bytes"));
    }
  }

  void Dispatch(std::uint64_t id, Client& c, const std::string& line) {
    if (stopping_) {
      Respond(c, Reply(false, "daemon is stopping"));
      return;
    }
    try {
      const Command command = ParseCommand(line);
      switch (command.kind) {
        case Command::kStatus:
          Respond(c, Status());
          return;
        case Command::kStop:
          Respond(c, Reply(true, ""));
          BeginStop();
          return;
        case Command::kSnap:
          if (snaps_.count(command.name))
            throw Error("scene " + command.name + " is being captured by another request");
          if (snaps_.size() >= static_cast<std::size_t>(options_.max_snaps))
            throw Error("busy: " + std::to_string(snaps_.size()) +
                        " snaps are in progress, the daemon's limit; try again when one has finished");
          StartJob(id, c, command);
          snaps_.insert(command.name);
          return;
        case Command::kRecordStart:
        case Command::kRecordStop:
          if (record_busy_) throw Error("busy: a record start or stop is in progress; try again");
          StartJob(id, c, command);
          record_busy_ = true;
          return;
      }
    } catch (const std::exception& e) {
      NoteError(e.what());
      Respond(c, Reply(false, e.what()));
    }
  }

  void StartJob(std::uint64_t id, Client& c, const Command& command) {
    Job& job = jobs_[id];
    job.command = command;
    try {
      job.thread = std::thread([this, id, command] { Post(id, RunJob(command)); });
    } catch (...) {
      jobs_.erase(id);
      throw;
    }
    c.state = Client::kRunning;  // no deadline while the command runs
  }

  // On a job's thread: the command's reply, errors included.
  Json RunJob(const Command& command) {
    try {
      switch (command.kind) {
        case Command::kSnap:
          return Snap(command);
        case Command::kRecordStart:
          return RecordStart(command);
        case Command::kRecordStop:
          return RecordStop();
        default:
          throw Error("not a job");
      }
    } catch (const std::exception& e) {
      NoteError(e.what());
      return Reply(false, e.what());
    }
  }

  void Post(std::uint64_t id, Json reply) {
    {
      std::lock_guard<std::mutex> lock(done_mutex_);
      done_.emplace_back(id, std::move(reply));
    }
    const char c = 'j';
    [[maybe_unused]] ssize_t n = ::write(wake_pipe_[1], &c, 1);  // full pipe: already awake
  }

  // In the loop: joins the jobs that have answered and hands their replies to their clients.
  void CollectJobs() {
    char drain[64];
    while (::read(wake_pipe_[0], drain, sizeof(drain)) > 0) {
    }
    std::vector<std::pair<std::uint64_t, Json>> done;
    {
      std::lock_guard<std::mutex> lock(done_mutex_);
      done.swap(done_);
    }
    for (auto& [id, reply] : done) {
      auto job = jobs_.find(id);
      job->second.thread.join();  // it has posted: only returning is left
      if (job->second.command.kind == Command::kSnap) {
        snaps_.erase(job->second.command.name);
      } else {
        record_busy_ = false;
      }
      jobs_.erase(job);
      auto client = clients_.find(id);
      if (client != clients_.end()) Respond(client->second, reply);
    }
  }

  void Respond(Client& c, const Json& reply) {
    c.out = reply.dump() + "\n";
    c.state = Client::kWriting;
    c.deadline = Clock::now() + std::chrono::milliseconds(options_.client_timeout_ms);
    Flush(c);
  }

  // Sends what the socket takes now; closes once the reply is out or the client has gone.
  void Flush(Client& c) {
    while (!c.out.empty()) {
      const ssize_t n = ::send(c.fd, c.out.data(), c.out.size(), MSG_NOSIGNAL);
      if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) return;  // POLLOUT will resume
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;  // the client went away: its loss
      c.out.erase(0, static_cast<std::size_t>(n));
    }
    Close(c);
  }

  void Close(Client& c) {
    if (c.fd >= 0) ::close(c.fd);
    c.fd = -1;
  }

  void ExpireDeadlines() {
    const Clock::time_point now = Clock::now();
    for (auto& [id, c] : clients_) {
      if (c.fd < 0 || c.state == Client::kRunning || now < c.deadline) continue;
      if (c.state == Client::kReading) {
        Respond(c, Reply(false, "no complete request line within " + std::to_string(options_.client_timeout_ms) +
                                    " ms of connecting"));
      } else {
        Close(c);  // it does not read its reply
      }
    }
  }

  void CloseFinished() {
    for (auto it = clients_.begin(); it != clients_.end();) it = it->second.fd < 0 ? clients_.erase(it) : std::next(it);
  }

  // Stop taking commands: connections still sending theirs are told; running commands finish
  // (a snap waiting out its gap gives up), then Loop returns.
  void BeginStop() {
    SignalStop();
    for (auto& [id, c] : clients_)
      if (c.fd >= 0 && c.state == Client::kReading) Respond(c, Reply(false, "daemon is stopping"));
  }

  void SignalStop() {
    {
      std::lock_guard<std::mutex> lock(stop_mutex_);
      stopping_ = true;
    }
    stop_cv_.notify_all();
  }

  // Sleeps `ms`; false if the daemon began stopping first.
  bool SleepUnlessStopping(int ms) {
    std::unique_lock<std::mutex> lock(stop_mutex_);
    return !stop_cv_.wait_for(lock, std::chrono::milliseconds(ms), [&] { return stopping_; });
  }

  void NoteError(const std::string& error) {
    std::lock_guard<std::mutex> lock(state_mutex_);
    last_error_ = error;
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
    if (!SleepUnlessStopping(p.gap_ms))
      throw Error("daemon is stopping: snap " + p.scene + " abandoned during its gap, nothing written");
    Snapshot b = MakeSnapshot(grabber_.TakeNext(p.average, timeout_ms));
    Json config = config_;
    config["pair"] = p.ToJson();
    const std::string path = WriteScene(options_.out_dir, p.scene, a.frame, b.frame,
                                        PairMeta(grabber_.Describe(), p, a, b, config), p.format);
    {
      std::lock_guard<std::mutex> lock(state_mutex_);
      ++scenes_written_;
    }
    Json r = Reply(true, "");
    r["scene"] = p.scene;
    r["path"] = path;
    return r;
  }

  // Record start and stop never run at once (record_busy_), so recorder_ changes only here.
  Json RecordStart(const Command& c) {
    {
      std::lock_guard<std::mutex> lock(state_mutex_);
      if (recorder_) throw Error("already recording " + recorder_->Path() + " (record stop first)");
    }
    RecordOptions r;
    r.scene = c.name.empty() ? "record-" + UtcStamp() : c.name;
    r.queue_capacity = options_.queue_capacity;
    r.writer_threads = options_.writer_threads;
    r.format = options_.format;
    Json config = config_;
    config["record"] = r.ToJson();
    auto recorder = std::make_shared<Recorder>(options_.out_dir, r, grabber_.Describe(), config);
    Recorder* rec = recorder.get();
    const int sink = grabber_.AddSink([rec](const SourceFrame& f) { rec->Offer(f); },
                                      [rec](const std::string& error) { rec->NoteError(error); });
    {
      std::lock_guard<std::mutex> lock(state_mutex_);
      recorder_ = recorder;
      sink_ = sink;
    }
    Json reply = Reply(true, "");
    reply["scene"] = r.scene;
    reply["path"] = recorder->Path();
    return reply;
  }

  Json RecordStop() {
    std::string path;
    {
      std::lock_guard<std::mutex> lock(state_mutex_);
      if (!recorder_) throw Error("not recording");
      path = recorder_->Path();
    }
    Json reply = Reply(true, "");
    reply["path"] = path;
    reply["stats"] = StopRecording().ToJson();
    return reply;
  }

  // Drains the queue outside state_mutex_: status goes on answering (recording: true) meanwhile.
  RecordStats StopRecording() {
    std::shared_ptr<Recorder> rec;
    int sink = -1;
    {
      std::lock_guard<std::mutex> lock(state_mutex_);
      rec = recorder_;
      sink = sink_;
    }
    if (!rec) return {};
    grabber_.RemoveSink(sink);  // after this no frame reaches the recorder
    RecordStats s = rec->Finish();
    std::lock_guard<std::mutex> lock(state_mutex_);
    last_record_ = s;
    recorder_.reset();
    return s;
  }

  Json Status() {
    std::shared_ptr<Recorder> rec;
    RecordStats s;
    std::string own_error;
    int scenes = 0;
    {
      std::lock_guard<std::mutex> lock(state_mutex_);
      rec = recorder_;
      s = last_record_;
      own_error = last_error_;
      scenes = scenes_written_;
    }
    if (rec) s = rec->Stats();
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
    j["recording"] = rec != nullptr;
    if (rec) j["recording_path"] = rec->Path();
    j["frames_written"] = s.written;
    j["drops"] = s.dropped;
    j["queue_depth"] = s.queue_depth;
    struct statvfs vfs {};
    j["disk_free_bytes"] = ::statvfs(options_.out_dir.c_str(), &vfs) == 0
                               ? Json(static_cast<std::uint64_t>(vfs.f_bavail) * vfs.f_frsize)
                               : Json(nullptr);
    std::string err = s.last_error;
    if (err.empty()) err = g.value("last_error", "");
    if (err.empty()) err = own_error;
    j["last_error"] = err;
    j["scenes_written"] = scenes;
    return j;
  }

  SourceOptions source_options_;
  DaemonOptions options_;
  Json config_;
  Grabber grabber_;

  // The loop's own (only its thread touches them).
  std::map<std::uint64_t, Client> clients_;
  std::uint64_t next_client_ = 0;
  std::map<std::uint64_t, Job> jobs_;  // by client id
  std::set<std::string> snaps_;        // scene names being captured
  bool record_busy_ = false;           // a record start or stop is running
  int wake_pipe_[2] = {-1, -1};        // a job has posted its reply

  std::mutex done_mutex_;
  std::vector<std::pair<std::uint64_t, Json>> done_;  // (client id, reply) posted by jobs

  std::mutex stop_mutex_;
  std::condition_variable stop_cv_;
  bool stopping_ = false;  // written under stop_mutex_ by the loop; read by the loop and, locked, by jobs

  // Shared by status (the loop) and the jobs.
  std::mutex state_mutex_;
  std::shared_ptr<Recorder> recorder_;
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
