// mdreg's side of plugin workers: a pool of child processes that run one plugin's descriptors
// (protocol.hpp), and Descriptor2D / Descriptor3D objects that call them. A worker that crashes,
// exits or overruns its time limit is killed and replaced at the next call: a failing plugin costs
// the calls it was in, as failed rows with the reason (eval/PLUGINS.md "What a failing plugin costs").
#pragma once
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "mdreg/descriptor.hpp"
#include "plugin_host/protocol.hpp"

namespace mdreg::plugin {

// Async-signal-safe (a SIGTERM/SIGINT handler calls it): every call in progress ends within
// 50 ms, its worker killed, and every later call fails at once. For the process's lifetime.
void Interrupt() noexcept;
// How many calls Interrupt ended or refused so far.
std::uint64_t InterruptedCalls();

// mdreg-plugin-worker beside the program or library that holds this code (bin/ for mdreg-eval,
// the package directory for mdreg._core). Throws mdreg::Error when it is not there.
std::string WorkerExecutable();

class Workers {
 public:
  // command: the worker's argv (argv[0] a path); what: names the plugin in errors.
  Workers(std::vector<std::string> command, std::string what);
  ~Workers();
  Workers(const Workers&) = delete;
  Workers& operator=(const Workers&) = delete;
  // Starts a worker and returns its hello's "descriptors" (the worker is kept for the next call).
  // Throws mdreg::Error: the worker's own refusal, or that it crashed, exited or timed out.
  Message Start(double timeout_s);
  // One request on an idle worker (one is started when none is idle, so concurrent calls run in
  // parallel; a start may take max(timeout_s, 60 s)), within timeout_s. Returns the reply, or throws mdreg::Error:
  // the plugin's exception message, or "plugin NAME crashed (signal 11 SIGSEGV)", "... exited with
  // status 0", "... timed out after N s (run.plugin_timeout_s)", "... run interrupted".
  Message Call(const Message& request, double timeout_s, const std::string& name);

 private:
  struct Process {
    int pid = -1;
    int fd = -1;
  };
  Process Spawn() const;
  std::vector<std::string> command_;
  std::string what_;
  std::mutex mutex_;
  std::vector<Process> idle_;
};

std::shared_ptr<const Descriptor2D> RemoteDescriptor2D(std::shared_ptr<Workers> workers, int index, std::string name,
                                                       double timeout_s);
std::shared_ptr<const Descriptor3D> RemoteDescriptor3D(std::shared_ptr<Workers> workers, int index, std::string name,
                                                       double timeout_s);

}  // namespace mdreg::plugin
