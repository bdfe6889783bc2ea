// Continuous recording: a bounded queue between grabbing and writing that drops (and counts)
// frames instead of blocking the sensor, writer threads, and a meta.json that is rewritten
// atomically as frames land. Also the Grabber: a thread that keeps a source drained for the daemon.
#pragma once
#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "mdreg/pcd_io.hpp"
#include "source.hpp"

namespace mdreg {

struct RecordOptions {
  std::string scene;                // plain name; DIR/NAME holds frame-NNNNNN.pcd + meta.json
  double seconds = 0;               // s of grabbing; 0 = no limit (then frames or a signal ends it)
  std::int64_t frames = 0;          // frames to grab; 0 = no limit
  std::size_t queue_capacity = 16;  // frames (about 4.6 MB each) between grabbing and writing
  int writer_threads = 2;           // parallel PCD writers
  PcdFormat format = kCaptureFormat;
  double meta_interval_s = 1.0;  // s between rewrites of meta.json while recording
  // Wait for room in the queue instead of dropping a frame: for sources that can wait (a replay
  // directory, an .oni); a live sensor cannot, its frames would be lost in the driver instead.
  bool wait_when_full = false;

  void Check() const;
  Json ToJson() const;
};

struct RecordStats {
  std::int64_t offered = 0;     // frames handed to the recorder
  std::int64_t written = 0;     // frames on disk
  std::int64_t dropped = 0;     // frames refused because the queue was full
  std::size_t queue_depth = 0;  // frames waiting now
  std::size_t queue_peak = 0;   // most frames ever waiting
  std::string last_error;       // first write error (the recording stops there)
  Json ToJson() const;
};

class Recorder {
 public:
  // Creates DIR/NAME (must not exist) and its first meta.json. Throws mdreg::Error.
  Recorder(const std::string& out_dir, const RecordOptions& options, Json source_description, Json config);
  ~Recorder();
  // False (and a drop counted) when the queue is full or the recording has failed. Never blocks,
  // unless options.wait_when_full: then it waits for room (and drops only once the recording fails).
  bool Offer(const SourceFrame& frame);
  bool Offer(SourceFrame&& frame);  // the same, without copying the frame buffers
  // Writes what is queued, joins the writers and writes the final meta.json (complete: true).
  RecordStats Finish();
  RecordStats Stats() const;
  bool Failed() const { return failed_; }
  // Records a problem that did not stop the recording (device lost and reopened) in last_error.
  // With `incomplete`, the final meta.json says complete: false (the input was lost, not ended).
  void NoteError(const std::string& error, bool incomplete = false);
  const std::string& Path() const { return path_; }

 private:
  void WriterLoop();
  // Both with mutex_ held: counts the offer, waits for room (wait_when_full), counts a drop.
  bool Admit(std::unique_lock<std::mutex>& lock);
  void Enqueue(SourceFrame&& frame);
  void WriteMeta(bool complete);  // caller holds no lock

  RecordOptions options_;
  std::string path_;
  Json source_, config_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;                               // writers wait for frames
  std::condition_variable room_;                             // Offer waits for room (wait_when_full)
  std::deque<std::pair<std::uint64_t, SourceFrame>> queue_;  // (sequence number, frame)
  std::map<std::uint64_t, Json> written_;                    // by sequence number
  std::uint64_t next_seq_ = 0;  // names frame-NNNNNN.pcd: a source reopened after a loss restarts
                                // its own indices, the recording's numbering goes on
  RecordStats stats_;
  bool closing_ = false;
  std::atomic<bool> failed_{false};
  bool finished_ = false;
  bool incomplete_ = false;
  std::mutex meta_mutex_;
  std::atomic<std::int64_t> last_meta_us_{0};
  std::int64_t start_us_ = 0;
  std::vector<std::thread> writers_;
};

// Keeps a source drained on its own thread, measures its rate, hands every frame to the sinks,
// and reopens the source with backoff when it fails (device lost).
class Grabber {
 public:
  using Sink = std::function<void(const SourceFrame&)>;
  using ErrorSink = std::function<void(const std::string&)>;  // told when the device is lost
  explicit Grabber(const SourceOptions& options);             // opens the source now (throws if it cannot)
  ~Grabber();
  void Start();
  void Stop();
  int AddSink(Sink sink, ErrorSink on_error = nullptr);
  void RemoveSink(int id);
  // The next `count` frames after this call; throws mdreg::Error on timeout or end of input.
  std::vector<SourceFrame> TakeNext(int count, int timeout_ms);
  Json Describe() const;
  Json Status() const;  // state, fps, frames, last_error, reconnects

 private:
  void Loop();
  SourceOptions options_;
  std::unique_ptr<FrameSource> source_;
  Json description_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  struct Sinks {
    Sink frame;
    ErrorSink error;
  };
  std::map<int, Sinks> sinks_;
  int next_sink_ = 0;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::string state_ = "idle";
  std::string last_error_;
  std::int64_t frames_ = 0, reconnects_ = 0;
  double fps_ = 0;
  bool ended_ = false;
};

std::string UtcStamp();  // 20261212T075800 (for default scene names)

}  // namespace mdreg
