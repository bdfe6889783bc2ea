// The capture daemon: a line protocol on a Unix socket (capture/PROTOCOL.md) and its client.
#pragma once
#include <string>

#include "mdreg/pcd_io.hpp"
#include "recorder.hpp"
#include "scene.hpp"
#include "source.hpp"

namespace mdreg {

struct Command {
  enum Kind { kSnap, kRecordStart, kRecordStop, kStatus, kStop } kind = kStatus;
  std::string name;  // snap / record start
  int gap_ms = -1;   // snap; -1 = the daemon's default
};

// Strict parsing: printable ASCII words separated by single spaces, at most kMaxRequestBytes,
// known verbs and argument counts only, names checked with CheckSceneName. Throws mdreg::Error.
Command ParseCommand(const std::string& line);
inline constexpr std::size_t kMaxRequestBytes = 512;

struct DaemonOptions {
  std::string out_dir;
  std::string socket_path;  // empty: DefaultSocketPath()
  // The defaults of `snap` and `record start` are those of `pair` and `record`.
  int gap_ms = PairOptions().gap_ms;    // ms, snap default
  int average = PairOptions().average;  // frames per snapshot
  PcdFormat format = kCaptureFormat;
  std::size_t queue_capacity = RecordOptions().queue_capacity;  // frames, record queue
  int writer_threads = RecordOptions().writer_threads;
  int client_timeout_ms = 2000;  // ms: a whole request line within this time of connecting, else closed
  int max_clients = 32;          // connections open at once; one more gets an error reply and is closed
  int max_snaps = 4;             // snaps in progress at once (each holds --average frames)
  void Check() const;
  Json ToJson() const;
};

std::string DefaultSocketPath();  // $XDG_RUNTIME_DIR/mdreg-capture/capture.sock or /tmp/mdreg-capture-UID/...

// Runs until `stop` or SIGTERM/SIGINT; finishes the write in progress. Returns the exit code.
int RunDaemon(const SourceOptions& source, const DaemonOptions& options, const Json& config);

// Sends one request line and returns the reply line. Throws mdreg::Error if there is no daemon.
std::string SendCommand(const std::string& socket_path, const std::string& request, int timeout_ms);

}  // namespace mdreg
