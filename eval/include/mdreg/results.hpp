// Results files of mdreg-eval (eval/RESULTS.md): results.csv, summary.csv, results.h5, and the
// human tables. Public: the Python batch and `score` write the same files through these.
#pragma once
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "mdreg/eval.hpp"
#include "mdreg/metrics.hpp"

namespace mdreg {

struct SummaryRow {
  std::string kind, gt, measure;  // one row per sample kind, ground-truth kind and measure
  int measure_id = -1;
  std::size_t samples = 0, failures = 0;
  // In-plane angle errors (rotation samples; NaN for view samples).
  double mean_abs = 0, median_abs = 0, p90_abs = 0, max_abs = 0, mean_inlier_rate = 0, median_seconds = 0;
  // Each selected protocol's columns (eval/METRICS.md), named "<protocol>.<column>"; NaN where undefined.
  std::vector<metrics::Column> metrics;
  double Metric(const std::string& name) const;  // NaN when absent
};
inline constexpr int kResultsMetricsVersion = metrics::kVersion;  // eval/METRICS.md

// The protocols a run scores with: `names` checked (each known, none twice; empty = all, in the
// registry's order). Throws mdreg::Error naming an unknown or repeated one and the known ones.
std::vector<std::string> SelectProtocols(const std::vector<std::string>& names);
// {"version": kResultsMetricsVersion, "protocols": [{"name", "reference", "parameters"}]}: stored in
// the results' configuration (config_json "metrics").
Json ProtocolsJson(const std::vector<std::string>& names);
// The summary "<protocol>.<column>" names of the protocols, in order.
std::vector<std::string> ProtocolColumns(const std::vector<std::string>& names);

std::vector<SummaryRow> Summarize(const std::vector<SampleResult>& results,
                                  const std::vector<std::string>& protocols = {});

struct RunInfo {
  std::string catalogue, catalogue_id;
  Json config;
  std::string config_toml;  // written as config.toml with the results ("" = no config.toml)
  int threads = 1;
  std::string command_line;
  bool force = false;                  // replace results of another catalogue (never other files, nor the catalogue)
  std::vector<std::string> protocols;  // the metrics protocols of the summary (empty = all)
};

class FileLock;  // mdreg/files.hpp

// A results directory held for one run (eval/RESULTS.md "Writing safely"). The constructor takes
// an exclusive lock beside the directory (.<name>.lock; "r/", "./r" and "r" are one directory;
// links resolved, so the link stays a link),
// waiting at most lock_timeout_s, and refuses, before any work is done and before the lock file is
// made: a directory that holds files mdreg-eval does not write (force or not), another catalogue's
// results (unless force), or the input `catalogue` (a path; "" = none), force or not.
class ResultsDir {
 public:
  // shared: the directory also holds files of others (mdreg.batch's batch.json and parts/, which
  // the batch checks): they are allowed, and each of the files is renamed into place on its own
  // (still all written and checked before the first rename) instead of exchanging the whole directory.
  ResultsDir(const std::string& dir, const std::string& catalogue, const std::string& catalogue_id, bool force,
             double lock_timeout_s = 0, bool shared = false);
  ~ResultsDir();
  ResultsDir(const ResultsDir&) = delete;
  ResultsDir& operator=(const ResultsDir&) = delete;
  // Writes config.toml, results.csv, summary.csv and results.h5 (every write, fsync and close
  // checked) into a hidden directory beside the target and swaps it into place, so the directory
  // holds the previous run's files or this run's, never a mix. On any error the previous results
  // stay; an error after the files are complete keeps them in that directory and names it.
  void Write(const RunInfo& info, const std::vector<SampleResult>& results);
  const std::string& target() const { return target_; }
  const std::string& shown() const { return dir_; }  // the name as given, without a trailing "/"

 private:
  std::string dir_, target_;
  bool shared_ = false;
  std::unique_ptr<FileLock> lock_;
};

// One-shot, for the Python batch (shared) and score (not shared: mdreg-eval's rule) writers:
// ResultsDir(dir, info.catalogue, info.catalogue_id, info.force, 0, shared).Write(info, results).
void WriteResults(const std::string& dir, const RunInfo& info, const std::vector<SampleResult>& results,
                  bool shared = true);

// Results rows read back (results.h5's /rows, or results.csv's columns, read by mdreg.Results):
// each column by its name, every number column as doubles (integers checked integral and in range
// when converted), the matrices and curves one entry per row (a curve empty where a row has none),
// the details parsed. Absent optional columns (a CSV's matrices and curves, a version-1 file's
// protocol errors) leave their fields NaN or empty.
struct ResultRows {
  std::string source;  // names the file in errors
  std::size_t n = 0;
  std::map<std::string, std::vector<std::string>> strings;
  std::map<std::string, std::vector<double>> numbers;
  std::vector<Eigen::Matrix4d> T_sample_from_a;  // empty: none
  std::vector<Eigen::Matrix3d> H_sample_from_a;
  std::map<std::string, std::vector<std::vector<double>>> curves;  // mma_mutual_px, ir_mutual_tau1, bestk_fraction_px
  std::vector<Json> details;                                       // empty: none
};
// One SampleResult per sample, in the order of its first row, its measures in row order; throws
// mdreg::Error naming the source and the row for a missing column, a length that disagrees, a
// sample whose rows disagree, a status but ok/failed, or a count that is not a count.
std::vector<SampleResult> SampleResultsFromRows(const ResultRows& rows);

// The batch part format (batch's part files, pickling in Python): a SampleResult as lossless JSON.
// Doubles keep round-trip precision; NaN is written as null and read back as NaN. The reader takes
// what earlier writers wrote (no 6-DoF fields, no protocol errors) and throws mdreg::Error
// "not a SampleResult JSON: ..." for anything else.
Json SampleResultToJson(const SampleResult& r);
SampleResult SampleResultFromJson(const Json& j);

// Human tables: the report's Figure 10 for one sample, and the summary.
std::string Figure10Table(const SampleResult& r);
// A protocol averaged per scene (metrics::Protocol::per_scene) also shows each scene's values:
// by_scene holds Summarize of each scene's samples alone (SummarizeByScene).
std::string SummaryTable(const std::vector<SummaryRow>& rows,
                         const std::map<std::string, std::vector<SummaryRow>>& by_scene = {});
std::map<std::string, std::vector<SummaryRow>> SummarizeByScene(const std::vector<SampleResult>& results,
                                                                const std::vector<std::string>& protocols);

}  // namespace mdreg
