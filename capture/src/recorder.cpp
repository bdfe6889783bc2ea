#include "recorder.hpp"

#include <sys/stat.h>

#include <chrono>
#include <cinttypes>
#include <cstdio>
#include <ctime>
#include <filesystem>

#include "mdreg/error.hpp"
#include "mdreg/metadata.hpp"
#include "mdreg/version.hpp"
#include "scene.hpp"

namespace mdreg {

namespace fs = std::filesystem;

void RecordOptions::Check() const {
  CheckSceneName(scene);
  if (!(seconds >= 0)) throw Error("record option seconds: must be >= 0");
  if (frames < 0) throw Error("record option frames: must be >= 0");
  if (seconds > 0 && frames > 0) throw Error("record options seconds and frames: give one limit, not both");
  if (queue_capacity < 1 || queue_capacity > 1024)
    throw Error("record option queue_capacity: " + std::to_string(queue_capacity) + " is outside [1, 1024]");
  if (writer_threads < 1 || writer_threads > 16)
    throw Error("record option writer_threads: " + std::to_string(writer_threads) + " is outside [1, 16]");
  if (!(meta_interval_s > 0)) throw Error("record option meta_interval_s: must be > 0");
}

Json RecordOptions::ToJson() const {
  return {{"scene", scene},
          {"seconds", seconds},
          {"frames", frames},
          {"queue_capacity", queue_capacity},
          {"writer_threads", writer_threads},
          {"format", PcdFormatName(format)},
          {"meta_interval_s", meta_interval_s},
          {"wait_when_full", wait_when_full}};
}

Json RecordStats::ToJson() const {
  return {{"offered", offered},         {"written", written},       {"dropped", dropped},
          {"queue_depth", queue_depth}, {"queue_peak", queue_peak}, {"last_error", last_error}};
}

std::string UtcStamp() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y%m%dT%H%M%S", &tm);
  return buf;
}

Recorder::Recorder(const std::string& out_dir, const RecordOptions& options, Json source_description, Json config)
    : options_(options), source_(std::move(source_description)), config_(std::move(config)) {
  options_.Check();
  CheckOutputDir(out_dir);
  path_ = (fs::path(out_dir) / options_.scene).string();
  if (::mkdir(path_.c_str(), 0755) != 0)
    throw Error("cannot create recording " + path_ + ": " +
                (errno == EEXIST ? std::string("it already exists") : std::strerror(errno)));
  start_us_ = HostTimeUs();
  WriteMeta(false);
  for (int i = 0; i < options_.writer_threads; ++i) writers_.emplace_back([this] { WriterLoop(); });
}

Recorder::~Recorder() {
  if (!finished_) {
    try {
      Finish();
    } catch (...) {
    }
  }
}

// Copies a frame only once it is admitted: the daemon's grabber offers every frame, and a frame
// dropped from a full queue must not cost a 4.6 MB copy.
bool Recorder::Offer(const SourceFrame& frame) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (!Admit(lock)) return false;
  Enqueue(SourceFrame(frame));
  return true;
}

bool Recorder::Offer(SourceFrame&& frame) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (!Admit(lock)) return false;
  Enqueue(std::move(frame));
  return true;
}

bool Recorder::Admit(std::unique_lock<std::mutex>& lock) {
  ++stats_.offered;
  if (options_.wait_when_full)
    room_.wait(lock, [&] { return closing_ || failed_ || queue_.size() < options_.queue_capacity; });
  if (closing_ || failed_ || queue_.size() >= options_.queue_capacity) {
    ++stats_.dropped;
    return false;
  }
  return true;
}

void Recorder::Enqueue(SourceFrame&& frame) {
  queue_.emplace_back(next_seq_++, std::move(frame));
  stats_.queue_peak = std::max(stats_.queue_peak, queue_.size());
  cv_.notify_one();
}

void Recorder::WriterLoop() {
  for (;;) {
    SourceFrame f;
    std::uint64_t seq = 0;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [&] { return closing_ || !queue_.empty(); });
      if (queue_.empty() || failed_) return;
      seq = queue_.front().first;
      f = std::move(queue_.front().second);
      queue_.pop_front();
      room_.notify_one();
    }
    char name[48];
    std::snprintf(name, sizeof(name), "frame-%06" PRIu64 ".pcd", seq);
    try {
      SavePcd(f.frame, (fs::path(path_) / name).string(), options_.format);
    } catch (const std::exception& e) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!failed_)
        stats_.last_error =
            "writing " + (fs::path(path_) / name).string() + " failed (disk full or unwritable?): " + e.what();
      failed_ = true;  // stop; what is on disk stays valid
      queue_.clear();
      cv_.notify_all();
      room_.notify_all();
      return;
    }
    bool meta_due = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      written_[seq] = {
          {"file", name},
          {"sequence", seq},
          {"index", f.index},
          {"depth_timestamp_us", f.depth_timestamp_us},
          {"color_timestamp_us", f.color_timestamp_us},
          {"skew_us", std::llabs(f.depth_timestamp_us - f.color_timestamp_us)},
          {"host_time_us", f.host_time_us},
          {"valid_depth_fraction", f.frame.Pixels() ? double(f.frame.CountValid()) / f.frame.Pixels() : 0.0}};
      ++stats_.written;
      meta_due = HostTimeUs() - last_meta_us_ > options_.meta_interval_s * 1e6;
    }
    if (meta_due) {
      try {
        WriteMeta(false);
      } catch (const std::exception& e) {
        std::lock_guard<std::mutex> lock(mutex_);
        if (!failed_) stats_.last_error = e.what();
        failed_ = true;
        cv_.notify_all();
        room_.notify_all();
        return;
      }
    }
  }
}

void Recorder::WriteMeta(bool complete) {
  std::lock_guard<std::mutex> meta_lock(meta_mutex_);
  Json m = CaptureMetaHeader(source_, "record", options_.scene);
  Json frames = Json::array();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [index, j] : written_) frames.push_back(j);
    m["stats"] = stats_.ToJson();
    m["stats"]["queue_depth"] = queue_.size();
  }
  m["frames"] = frames;
  m["complete"] = complete;
  m["start_host_time_us"] = start_us_;
  m["updated_host_time_us"] = HostTimeUs();
  m["host"] = HostName();
  m["software"] = {{"name", "mdreg-capture"}, {"version", kVersion}};
  m["config"] = config_;
  // Only frames already renamed into place are listed, so the list never names a missing file.
  SaveMeta(m, (fs::path(path_) / "meta.json").string());
  last_meta_us_ = HostTimeUs();
}

RecordStats Recorder::Finish() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (finished_) return stats_;
    closing_ = true;
    cv_.notify_all();
    room_.notify_all();
  }
  for (auto& t : writers_) t.join();
  writers_.clear();
  finished_ = true;
  try {
    bool complete;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      complete = !failed_ && !incomplete_;
    }
    WriteMeta(complete);
  } catch (const std::exception& e) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stats_.last_error.empty()) stats_.last_error = e.what();
    failed_ = true;
  }
  return Stats();
}

void Recorder::NoteError(const std::string& error, bool incomplete) {
  std::lock_guard<std::mutex> lock(mutex_);
  stats_.last_error = error;
  incomplete_ = incomplete_ || incomplete;
}

RecordStats Recorder::Stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  RecordStats s = stats_;
  s.queue_depth = queue_.size();
  return s;
}

// ---------------------------------------------------------------------------------------------

Grabber::Grabber(const SourceOptions& options) : options_(options) {
  source_ = OpenSource(options_);
  description_ = source_->Describe();
}

Grabber::~Grabber() { Stop(); }

void Grabber::Start() {
  stop_ = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    state_ = "running";
  }
  thread_ = std::thread([this] { Loop(); });
}

void Grabber::Stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

int Grabber::AddSink(Sink sink, ErrorSink on_error) {
  std::lock_guard<std::mutex> lock(mutex_);
  sinks_[next_sink_] = {std::move(sink), std::move(on_error)};
  return next_sink_++;
}

void Grabber::RemoveSink(int id) {
  std::lock_guard<std::mutex> lock(mutex_);
  sinks_.erase(id);
}

void Grabber::Loop() {
  double backoff_s = 0.5;
  auto window_start = std::chrono::steady_clock::now();
  int window_frames = 0;
  while (!stop_) {
    SourceFrame f;
    bool ok = false;
    try {
      if (!source_) {
        source_ = OpenSource(options_);
        std::lock_guard<std::mutex> lock(mutex_);
        description_ = source_->Describe();
        state_ = "running";
        backoff_s = 0.5;
      }
      ok = source_->Next(&f);
      if (!ok) {
        std::lock_guard<std::mutex> lock(mutex_);
        state_ = "end of input";
        ended_ = true;
        cv_.notify_all();
        break;
      }
    } catch (const std::exception& e) {
      // Device lost: report, drop the source, reopen with exponential backoff (max 8 s).
      {
        std::lock_guard<std::mutex> lock(mutex_);
        last_error_ = e.what();
        state_ = "reconnecting";
        ++reconnects_;
        for (auto& [id, sink] : sinks_)
          if (sink.error) sink.error(std::string("device lost: ") + e.what());
      }
      std::fprintf(stderr, "mdreg-capture: %s; reconnecting in %.1f s\n", e.what(), backoff_s);
      source_.reset();
      for (double waited = 0; waited < backoff_s && !stop_; waited += 0.1)
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      backoff_s = std::min(8.0, backoff_s * 2);
      continue;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    ++frames_;
    ++window_frames;
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - window_start).count();
    if (dt >= 1.0) {
      fps_ = window_frames / dt;
      window_frames = 0;
      window_start = std::chrono::steady_clock::now();
    }
    for (auto& [id, sink] : sinks_) sink.frame(f);
    cv_.notify_all();
  }
}

std::vector<SourceFrame> Grabber::TakeNext(int count, int timeout_ms) {
  auto taken = std::make_shared<std::vector<SourceFrame>>();
  const int id = AddSink([taken, count](const SourceFrame& f) {
    if (static_cast<int>(taken->size()) < count) taken->push_back(f);
  });
  std::unique_lock<std::mutex> lock(mutex_);
  const bool done = cv_.wait_for(lock, std::chrono::milliseconds(timeout_ms),
                                 [&] { return static_cast<int>(taken->size()) >= count || ended_; });
  sinks_.erase(id);
  if (static_cast<int>(taken->size()) < count)
    throw Error(std::string(ended_ ? "end of input" : "timeout") + " after " + std::to_string(taken->size()) + " of " +
                std::to_string(count) + " frames" + (done ? "" : " (" + state_ + ")"));
  return std::move(*taken);
}

Json Grabber::Describe() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return description_;
}

Json Grabber::Status() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return {
      {"state", state_}, {"fps", fps_}, {"frames", frames_}, {"last_error", last_error_}, {"reconnects", reconnects_}};
}

}  // namespace mdreg
