#include "results_io.hpp"

#include <H5Cpp.h>
#include <fcntl.h>
#include <stdio.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <tuple>

#include "estimate.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/h5_checked.hpp"
#include "mdreg/measures.hpp"
#include "mdreg/version.hpp"
#include "metrics/metrics.hpp"
#include "row_curves.hpp"

namespace fs = std::filesystem;

namespace mdreg {

namespace {

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double pos = q * (v.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(pos)), hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - lo) * (v[hi] - v[lo]);
}

std::string Num(double v, int precision = 6) {
  if (!std::isfinite(v)) return "";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", precision, v);
  return buf;
}

std::string Csv(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c == '\n' ? ' ' : c);
  return out + "\"";
}

struct Row {
  const SampleResult* s;
  const MeasureResult* m;
};

// Closes a results file that failed mid-write (its error is the one already being reported).
void AbandonFile(std::unique_ptr<H5::H5File>* file, const std::string& shown) {
  if (!*file) return;
  const hid_t id = (*file)->getId();
  file->release();  // never closed twice: a failed close leaves a dead id
  try {
    CloseH5Checked(id, shown + "/results.h5");
  } catch (const Error&) {
  }
}

H5::StrType VarString() {
  H5::StrType t(H5::PredType::C_S1, H5T_VARIABLE);
  t.setCset(H5T_CSET_UTF8);
  return t;
}

void WriteStrings(H5::Group& g, const std::string& name, const std::vector<std::string>& v) {
  hsize_t n = v.size();
  std::vector<const char*> ptrs;
  for (const auto& s : v) ptrs.push_back(s.c_str());
  H5::DataSet d = g.createDataSet(name, VarString(), H5::DataSpace(1, &n));
  if (n) d.write(ptrs.data(), VarString());
}
template <class T>
void WriteNumbers(H5::Group& g, const std::string& name, const std::vector<T>& v) {
  hsize_t n = v.size();
  const H5::PredType& file_type = std::is_floating_point_v<T> ? H5::PredType::IEEE_F64LE : H5::PredType::STD_I64LE;
  const H5::PredType& mem_type = std::is_floating_point_v<T> ? H5::PredType::NATIVE_DOUBLE : H5::PredType::NATIVE_INT64;
  H5::DataSet d = g.createDataSet(name, file_type, H5::DataSpace(1, &n));
  if (n) d.write(v.data(), mem_type);
}
// A per-row curve, (rows x width) float64, NaN in a row that has none (an empty vector).
void WriteCurves(H5::Group& g, const std::string& name, const std::vector<const std::vector<double>*>& curves,
                 std::size_t width) {
  std::vector<double> v;
  v.reserve(curves.size() * width);
  for (const std::vector<double>* c : curves) {
    if (!c->empty() && c->size() != width)  // a reader refuses a row that is neither none nor whole
      throw Error("results: a row's " + name + " has " + std::to_string(c->size()) + " values, expected none or " +
                  std::to_string(width));
    for (std::size_t k = 0; k < width; ++k) v.push_back(c->empty() ? std::nan("") : (*c)[k]);
  }
  hsize_t dims[2] = {curves.size(), width};
  H5::DataSet d = g.createDataSet(name, H5::PredType::IEEE_F64LE, H5::DataSpace(2, dims));
  if (!v.empty()) d.write(v.data(), H5::PredType::NATIVE_DOUBLE);
}
void SetAttr(H5::H5Object& o, const std::string& name, const std::string& value) {
  H5::Attribute a = o.createAttribute(name, VarString(), H5::DataSpace(H5S_SCALAR));
  a.write(VarString(), value);
}

}  // namespace

double SummaryRow::Metric(const std::string& name) const {
  for (const metrics::Column& c : metrics)
    if (c.name == name) return c.value;
  return std::nan("");
}

std::vector<std::string> SelectProtocols(const std::vector<std::string>& names) {
  std::vector<std::string> out;
  if (names.empty()) {
    for (const metrics::Protocol& p : metrics::Protocols()) out.push_back(p.name);
    return out;
  }
  for (const std::string& n : names) {
    try {
      metrics::FindProtocol(n);
    } catch (const std::invalid_argument& e) {
      throw Error(std::string("--protocol: ") + e.what());
    }
    if (std::find(out.begin(), out.end(), n) != out.end()) throw Error("--protocol: '" + n + "' given twice");
    out.push_back(n);
  }
  return out;
}

Json ProtocolsJson(const std::vector<std::string>& names) {
  Json protocols = Json::array();  // in the run's order
  for (const std::string& n : SelectProtocols(names)) {
    const metrics::Protocol& p = metrics::FindProtocol(n);
    Json params = Json::object();
    for (const metrics::Parameter& q : p.parameters) params[q.name] = q.values;
    protocols.push_back({{"name", n}, {"reference", p.reference}, {"parameters", params}});
  }
  return {{"version", kResultsMetricsVersion}, {"protocols", protocols}};
}

std::vector<std::string> ProtocolColumns(const std::vector<std::string>& names) {
  std::vector<std::string> out;
  for (const std::string& n : SelectProtocols(names))
    for (const std::string& c : metrics::FindProtocol(n).columns) out.push_back(n + "." + c);
  return out;
}

namespace {

// What the protocols see of one row: its errors and, for mdreg's best-K columns, its details.
metrics::PairRecord Pair(const SampleResult& s, const MeasureResult& m) {
  metrics::PairRecord p;
  p.scene = s.scene;
  const MeasureInfo* info = FindMeasure(m.measure_id);
  p.modality = !info                             ? metrics::Modality::kOther
               : info->modality == Modality::k2D ? metrics::Modality::k2D
               : info->modality == Modality::k3D ? metrics::Modality::k3D
                                                 : metrics::Modality::kOther;
  p.ok = m.ok;
  p.pose = m.ok && m.T_sample_from_a.allFinite();
  p.overlap = s.overlap;
  p.rre_deg = m.rre_deg;
  p.rte_m = m.rte_m;
  p.rmse_m = m.rmse_m;
  p.superglue_error_deg = m.superglue_error_deg;
  p.imc_error_deg = m.imc_error_deg;
  p.info_error_m2 = m.info_error_m2;
  p.ir_mutual = m.ir_mutual;
  p.ir_mutual_tau1 = m.ir_mutual_tau1;
  p.ir_gt = m.ir_gt;
  p.bestk_fraction_px = m.bestk_fraction_px;
  p.mma_mutual_px = m.mma_mutual_px;
  return p;
}

}  // namespace

std::vector<SummaryRow> Summarize(const std::vector<SampleResult>& results, const std::vector<std::string>& protocols) {
  const std::vector<std::string> selected = SelectProtocols(protocols);
  struct Key {
    std::string kind, gt;
    int id;
    bool operator<(const Key& o) const { return std::tie(kind, gt, id) < std::tie(o.kind, o.gt, o.id); }
  };
  struct Group {
    std::vector<const MeasureResult*> rows;
    std::vector<metrics::PairRecord> pairs;
  };
  std::map<Key, Group> groups;
  for (const auto& s : results)
    for (const auto& m : s.measures) {
      Group& g = groups[{ToString(s.kind), ToString(s.gt), m.measure_id}];
      g.rows.push_back(&m);
      g.pairs.push_back(Pair(s, m));
    }
  auto mean = [](const std::vector<double>& v) {
    if (v.empty()) return std::nan("");
    double sum = 0;
    for (double x : v) sum += x;
    return sum / v.size();
  };
  std::vector<SummaryRow> rows;
  for (const auto& [key, group] : groups) {
    SummaryRow r;
    r.kind = key.kind;
    r.gt = key.gt;
    r.measure_id = key.id;
    r.measure = group.rows.front()->measure;
    r.samples = group.rows.size();
    std::vector<double> abs, rates, secs;
    for (const MeasureResult* m : group.rows) {
      secs.push_back(m->seconds);
      if (!m->ok) {
        ++r.failures;
        continue;
      }
      if (std::isfinite(m->abs_error_deg)) abs.push_back(m->abs_error_deg);
      rates.push_back(m->inlier_rate);
    }
    r.mean_abs = mean(abs);
    r.median_abs = Quantile(abs, 0.5);
    r.p90_abs = Quantile(abs, 0.9);
    r.max_abs = abs.empty() ? std::nan("") : *std::max_element(abs.begin(), abs.end());
    r.mean_inlier_rate = mean(rates);
    r.median_seconds = Quantile(secs, 0.5);
    for (const std::string& name : selected)
      for (const metrics::Column& c : metrics::FindProtocol(name).summarize(group.pairs))
        r.metrics.push_back({name + "." + c.name, c.value});
    rows.push_back(r);
  }
  std::sort(rows.begin(), rows.end(), [](const SummaryRow& a, const SummaryRow& b) {
    return std::tie(a.kind, a.gt, a.measure_id) < std::tie(b.kind, b.gt, b.measure_id);
  });
  return rows;
}

namespace {

// Writes the four files of a run into `dir` (a fresh temporary directory): every write, fsync and
// close checked, so a full disk or a file-size limit is an error here, never a short file later.
void WriteFilesInto(const std::string& dir, const std::string& shown, const RunInfo& info,
                    const std::vector<SampleResult>& results) {
  if (!info.config_toml.empty()) WriteFileChecked(dir + "/config.toml", info.config_toml, shown + "/config.toml");
  std::vector<Row> rows;
  for (const auto& s : results)
    for (const auto& m : s.measures) rows.push_back({&s, &m});
  // results.csv
  std::ostringstream csv;
  csv << "scene,sample,gt,rotation_deg,reference_angle_deg,measure_id,measure,computed_rotation_deg,error_deg,"
         "abs_error_deg,correspondences,inliers,inlier_rate,iterations,seconds,status,reason,sample_seconds,"
         "kind,overlap,view_angle_deg,gt_translation_m,rre_deg,rte_m,rmse_m,ir_gt,superglue_error_deg,imc_error_deg,"
         "info_error_m2,ir_mutual\n";
  for (const Row& r : rows) {
    const MeasureResult& m = *r.m;
    csv << Csv(r.s->scene) << "," << Csv(r.s->sample) << "," << ToString(r.s->gt) << "," << Num(r.s->rotation_deg, 4)
        << "," << Num(r.s->reference_angle_deg, 6) << "," << m.measure_id << "," << m.measure << ","
        << Num(m.computed_rotation_deg) << "," << Num(m.error_deg) << "," << Num(m.abs_error_deg) << ","
        << m.correspondences << "," << m.inliers << "," << Num(m.inlier_rate, 4) << "," << m.iterations << ","
        << Num(m.seconds, 4) << "," << (m.ok ? "ok" : "failed") << "," << Csv(m.reason) << "," << Num(r.s->seconds, 4)
        << "," << ToString(r.s->kind) << "," << Num(r.s->overlap, 6) << "," << Num(r.s->view_angle_deg, 6) << ","
        << Num(r.s->gt_translation_m, 6) << "," << Num(m.rre_deg, 8) << "," << Num(m.rte_m, 8) << ","
        << Num(m.rmse_m, 8) << "," << Num(m.ir_gt, 6) << "," << Num(m.superglue_error_deg, 8) << ","
        << Num(m.imc_error_deg, 8) << "," << Num(m.info_error_m2, 10) << "," << Num(m.ir_mutual, 6) << "\n";
  }
  WriteFileChecked(dir + "/results.csv", csv.str(), shown + "/results.csv");
  // summary.csv
  const std::vector<SummaryRow> summary = Summarize(results, info.protocols);
  const std::vector<std::string> metric_columns = ProtocolColumns(info.protocols);
  std::ostringstream sum;
  sum << "gt,measure_id,measure,samples,failures,mean_abs_error_deg,median_abs_error_deg,p90_abs_error_deg,"
         "max_abs_error_deg,mean_inlier_rate,median_seconds,kind";
  for (const std::string& c : metric_columns) sum << "," << c;
  sum << ",metrics_version\n";
  for (const SummaryRow& r : summary) {
    sum << r.gt << "," << r.measure_id << "," << r.measure << "," << r.samples << "," << r.failures << ","
        << Num(r.mean_abs) << "," << Num(r.median_abs) << "," << Num(r.p90_abs) << "," << Num(r.max_abs) << ","
        << Num(r.mean_inlier_rate, 4) << "," << Num(r.median_seconds, 4) << "," << r.kind;
    for (const std::string& c : metric_columns) sum << "," << Num(r.Metric(c), 8);
    sum << "," << kResultsMetricsVersion << "\n";
  }
  WriteFileChecked(dir + "/summary.csv", sum.str(), shown + "/summary.csv");
  // results.h5
  {
    const std::string tmp = dir + "/results.h5";
    H5::Exception::dontPrint();
    H5::FileAccPropList fapl;
    fapl.setLibverBounds(H5F_LIBVER_EARLIEST, H5F_LIBVER_V18);
    fapl.setFcloseDegree(H5F_CLOSE_SEMI);  // an object left open fails the close instead of hiding
    std::unique_ptr<H5::H5File> file;
    try {
      file = std::make_unique<H5::H5File>(tmp, H5F_ACC_TRUNC, H5::FileCreatPropList::DEFAULT, fapl);
      H5::H5File& f = *file;
      H5::Group root = f.openGroup("/");
      SetAttr(root, "schema", "mdreg.results");
      {
        long long v = 1;
        H5::Attribute a = root.createAttribute("schema_version", H5::PredType::STD_I64LE, H5::DataSpace(H5S_SCALAR));
        a.write(H5::PredType::NATIVE_LLONG, &v);
      }
      SetAttr(root, "catalogue", info.catalogue);
      SetAttr(root, "catalogue_id", info.catalogue_id);
      SetAttr(root, "tool_version", kVersion);
      {
        long long v = kResultsMetricsVersion;
        H5::Attribute a = root.createAttribute("metrics_version", H5::PredType::STD_I64LE, H5::DataSpace(H5S_SCALAR));
        a.write(H5::PredType::NATIVE_LLONG, &v);
      }
      std::time_t t = std::time(nullptr);
      char when[32];
      std::strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
      SetAttr(root, "created_utc", when);
      SetAttr(root, "command_line", info.command_line);
      {
        H5::DataSet d = f.createDataSet("config_json", VarString(), H5::DataSpace(H5S_SCALAR));
        Json config = info.config;
        config["metrics"] = ProtocolsJson(info.protocols);
        d.write(config.dump(), VarString());
      }
      H5::Group g = f.createGroup("rows");
      std::vector<std::string> scene, sample, gt, measure, status, reason, details;
      std::vector<double> rot, ref, comp, err, abs, rate, secs, sample_secs, T, H, overlap, view_angle, gt_t, rre, rte,
          rmse, ir, sg_err, imc_err, info_err, ir_mutual;
      std::vector<std::vector<const std::vector<double>*>> curves(RowCurves().size());
      std::vector<std::string> kind;
      std::vector<long long> mid, corr, inl, iters;
      for (const Row& r : rows) {
        const MeasureResult& m = *r.m;
        scene.push_back(r.s->scene);
        sample.push_back(r.s->sample);
        gt.push_back(ToString(r.s->gt));
        measure.push_back(m.measure);
        status.push_back(m.ok ? "ok" : "failed");
        reason.push_back(m.reason);
        details.push_back(m.details.dump(-1, ' ', false, Json::error_handler_t::replace));
        rot.push_back(r.s->rotation_deg);
        ref.push_back(r.s->reference_angle_deg);
        comp.push_back(m.computed_rotation_deg);
        err.push_back(m.error_deg);
        abs.push_back(m.abs_error_deg);
        rate.push_back(m.inlier_rate);
        secs.push_back(m.seconds);
        sample_secs.push_back(r.s->seconds);
        kind.push_back(ToString(r.s->kind));
        overlap.push_back(r.s->overlap);
        view_angle.push_back(r.s->view_angle_deg);
        gt_t.push_back(r.s->gt_translation_m);
        rre.push_back(m.rre_deg);
        rte.push_back(m.rte_m);
        rmse.push_back(m.rmse_m);
        ir.push_back(m.ir_gt);
        sg_err.push_back(m.superglue_error_deg);
        imc_err.push_back(m.imc_error_deg);
        info_err.push_back(m.info_error_m2);
        ir_mutual.push_back(m.ir_mutual);
        mid.push_back(m.measure_id);
        corr.push_back(static_cast<long long>(m.correspondences));
        inl.push_back(static_cast<long long>(m.inliers));
        iters.push_back(m.iterations);
        for (int i = 0; i < 4; ++i)
          for (int j = 0; j < 4; ++j) T.push_back(m.T_sample_from_a(i, j));
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) H.push_back(m.H_sample_from_a(i, j));
        for (std::size_t c = 0; c < curves.size(); ++c) curves[c].push_back(&(m.*RowCurves()[c].field));
      }
      WriteStrings(g, "scene", scene);
      WriteStrings(g, "sample", sample);
      WriteStrings(g, "gt", gt);
      WriteNumbers(g, "rotation_deg", rot);
      WriteNumbers(g, "reference_angle_deg", ref);
      WriteNumbers(g, "measure_id", mid);
      WriteStrings(g, "measure", measure);
      WriteNumbers(g, "computed_rotation_deg", comp);
      WriteNumbers(g, "error_deg", err);
      WriteNumbers(g, "abs_error_deg", abs);
      WriteNumbers(g, "correspondences", corr);
      WriteNumbers(g, "inliers", inl);
      WriteNumbers(g, "inlier_rate", rate);
      WriteNumbers(g, "iterations", iters);
      WriteNumbers(g, "seconds", secs);
      WriteStrings(g, "status", status);
      WriteStrings(g, "reason", reason);
      WriteStrings(g, "details_json", details);
      WriteNumbers(g, "sample_seconds", sample_secs);
      WriteStrings(g, "kind", kind);
      WriteNumbers(g, "overlap", overlap);
      WriteNumbers(g, "view_angle_deg", view_angle);
      WriteNumbers(g, "gt_translation_m", gt_t);
      WriteNumbers(g, "rre_deg", rre);
      WriteNumbers(g, "rte_m", rte);
      WriteNumbers(g, "rmse_m", rmse);
      WriteNumbers(g, "ir_gt", ir);
      WriteNumbers(g, "superglue_error_deg", sg_err);
      WriteNumbers(g, "imc_error_deg", imc_err);
      WriteNumbers(g, "info_error_m2", info_err);
      WriteNumbers(g, "ir_mutual", ir_mutual);
      hsize_t n = rows.size();
      hsize_t dt[3] = {n, 4, 4}, dh[3] = {n, 3, 3};
      H5::DataSet dT = g.createDataSet("T_sample_from_a", H5::PredType::IEEE_F64LE, H5::DataSpace(3, dt));
      if (n) dT.write(T.data(), H5::PredType::NATIVE_DOUBLE);
      H5::DataSet dH = g.createDataSet("H_sample_from_a", H5::PredType::IEEE_F64LE, H5::DataSpace(3, dh));
      if (n) dH.write(H.data(), H5::PredType::NATIVE_DOUBLE);
      for (std::size_t c = 0; c < curves.size(); ++c)  // NaN in a row without
        WriteCurves(g, RowCurves()[c].name, curves[c], RowCurves()[c].width);
      H5::Group sg = f.createGroup("summary");
      std::vector<std::string> sgt, smeasure, skind;
      std::map<std::string, std::vector<double>> smetric;  // every name present even with no row
      for (const std::string& name : metric_columns) smetric[name];
      std::vector<long long> sid, ssamples, sfail;
      std::vector<double> smean, smed, sp90, smax, srate, ssec;
      for (const SummaryRow& r : summary) {
        sgt.push_back(r.gt);
        smeasure.push_back(r.measure);
        sid.push_back(r.measure_id);
        ssamples.push_back(static_cast<long long>(r.samples));
        sfail.push_back(static_cast<long long>(r.failures));
        smean.push_back(r.mean_abs);
        smed.push_back(r.median_abs);
        sp90.push_back(r.p90_abs);
        smax.push_back(r.max_abs);
        srate.push_back(r.mean_inlier_rate);
        ssec.push_back(r.median_seconds);
        skind.push_back(r.kind);
        for (const std::string& name : metric_columns) smetric[name].push_back(r.Metric(name));
      }
      WriteStrings(sg, "gt", sgt);
      WriteNumbers(sg, "measure_id", sid);
      WriteStrings(sg, "measure", smeasure);
      WriteNumbers(sg, "samples", ssamples);
      WriteNumbers(sg, "failures", sfail);
      WriteNumbers(sg, "mean_abs_error_deg", smean);
      WriteNumbers(sg, "median_abs_error_deg", smed);
      WriteNumbers(sg, "p90_abs_error_deg", sp90);
      WriteNumbers(sg, "max_abs_error_deg", smax);
      WriteNumbers(sg, "mean_inlier_rate", srate);
      WriteNumbers(sg, "median_seconds", ssec);
      WriteStrings(sg, "kind", skind);
      for (const auto& [name, values] : smetric) WriteNumbers(sg, name, values);
      WriteNumbers(sg, "metrics_version", std::vector<long long>(summary.size(), kResultsMetricsVersion));
    } catch (const H5::Exception& e) {
      AbandonFile(&file, shown);
      throw Error(shown + "/results.h5: HDF5 error in " + e.getFuncName() + ": " + e.getDetailMsg() +
                  " (disk full or file size limit?)");
    } catch (...) {
      AbandonFile(&file, shown);
      throw;
    }
    // Every group and dataset above is closed: now the file, checked.
    const hid_t id = file->getId();
    H5::H5File* wrapper = file.release();
    CloseH5Checked(id, shown + "/results.h5");
    delete wrapper;  // its id is closed: deleting it closes nothing
  }
}

// Read back the catalogue a results file belongs to ("" if it cannot be read as mdreg results).
std::string ResultsCatalogueId(const std::string& path) {
  try {
    if (!H5::H5File::isHdf5(path)) return "";
    H5::H5File f(path, H5F_ACC_RDONLY);
    H5::Group root = f.openGroup("/");
    if (!root.attrExists("catalogue_id")) return "";
    H5::Attribute a = root.openAttribute("catalogue_id");
    if (a.getTypeClass() != H5T_STRING) return "";
    std::string id;
    a.read(a.getStrType(), id);
    return id;
  } catch (const H5::Exception&) {
    return "";
  }
}

// Exchanges two directory entries atomically (Linux renameat2); false if the file system cannot.
bool ExchangePaths(const std::string& a, const std::string& b) {
  return ::renameat2(AT_FDCWD, a.c_str(), AT_FDCWD, b.c_str(), RENAME_EXCHANGE) == 0;
}

const char* const kResultFiles[] = {"config.toml", "results.csv", "summary.csv", "results.h5"};
// The lock that versions before 0.x left inside a directory given with a trailing slash
// ("DIR/" made "DIR/..lock"): mdreg's own, not a stranger's file.
const char* const kOldLockInside = "..lock";

// `dir` as the name of one directory entry: "r/", "./r", "r/." and "r//" are all "r", and "." or
// ".." the absolute directory they name, so that the lock and the temporary directory go beside
// the results directory, never inside it.
std::string EntryName(const std::string& dir) {
  if (dir.empty()) throw Error("the results directory name is empty");
  fs::path p = fs::path(dir).lexically_normal();
  std::string s = p.string();
  while (s.size() > 1 && s.back() == '/') s.pop_back();
  const std::string last = fs::path(s).filename().string();
  if (last == "." || last == "..") {
    std::error_code ec;
    const fs::path real = fs::canonical(s, ec);  // "." and ".." exist; canonical follows the kernel's ".."
    if (ec) throw Error(dir + ": cannot resolve the directory: " + ec.message());
    s = real.string();
  }
  if (s == "/") throw Error(dir + ": the root directory cannot be a results directory");
  return s;
}

// The directory entry the results go to: EntryName, then symbolic links followed (a link stays a
// link, its target is written), again after each link since a link's text may end in "/" too.
std::string ResultsTarget(const std::string& dir) {
  std::string name = EntryName(dir);
  for (int hops = 0; hops < 40; ++hops) {
    const std::string next = EntryName(ResolveLinks(name));
    if (next == name) return name;
    name = next;
  }
  throw Error(dir + ": too many levels of symbolic links");
}

}  // namespace

namespace {

// Refuses a target this run may not replace (eval/RESULTS.md "Writing safely"): a directory holding
// anything but mdreg's results files (unless shared: the caller answers for the rest), another
// catalogue's results or an unreadable results.h5 (unless force), or the input catalogue (never).
// --force replaces only what mdreg writes: it never makes other files replaceable.
void CheckTarget(const std::string& dir, const fs::path& target, const std::string& catalogue,
                 const std::string& catalogue_id, bool force, bool shared) {
  std::error_code ec;
  if (!fs::exists(target)) return;
  if (!fs::is_directory(target)) throw Error(dir + ": exists and is not a directory; expected a results directory");
  if (!catalogue.empty()) {
    std::error_code ec_target;
    const fs::path real = fs::canonical(catalogue, ec), real_target = fs::canonical(target, ec_target);
    const fs::path rel = real.lexically_relative(real_target);
    if (!ec && !ec_target && !rel.empty() && *rel.begin() != "..")
      throw Error(dir + ": holds the catalogue " + catalogue +
                  " being evaluated; results replace the directory's files, never the input: use another --out");
  }
  std::vector<std::string> foreign;
  for (const auto& entry : fs::directory_iterator(target)) {
    const std::string name = entry.path().filename().string();
    if (std::find(std::begin(kResultFiles), std::end(kResultFiles), name) == std::end(kResultFiles) &&
        name != kOldLockInside)
      foreign.push_back(Printable(name));
  }
  if (!foreign.empty() && !shared) {
    std::sort(foreign.begin(), foreign.end());  // the directory's order is the file system's
    std::string list;
    for (std::size_t i = 0; i < foreign.size() && i < 5; ++i) list += (i ? ", " : "") + foreign[i];
    throw Error(dir + ": holds files mdreg-eval does not write (" + list + (foreign.size() > 5 ? ", ..." : "") +
                "); expected a results directory: use another --out (--force replaces only mdreg's results "
                "files, never other files)");
  }
  const fs::path h5 = target / "results.h5";
  if (fs::exists(h5) && !force) {
    const std::string id = ResultsCatalogueId(h5.string());
    if (id.empty())
      throw Error(h5.string() +
                  ": not readable as mdreg results (no catalogue_id); use another --out, or --force "
                  "to replace it");
    if (id != catalogue_id)
      throw Error(dir + ": holds the results of another catalogue (catalogue_id " + Printable(id) + ", this one is " +
                  Printable(catalogue_id) + "); use another --out, or --force to replace them");
  }
}

}  // namespace

ResultsDir::ResultsDir(const std::string& dir, const std::string& catalogue, const std::string& catalogue_id,
                       bool force, double lock_timeout_s, bool shared)
    : dir_(dir), target_(ResultsTarget(dir)), shared_(shared) {
  while (dir_.size() > 1 && dir_.back() == '/') dir_.pop_back();  // "r/" is shown as "r": "r/results.csv"
  const fs::path target(target_);
  // Checked before anything is made: a refused directory gets no lock file beside it.
  CheckTarget(dir, target, catalogue, catalogue_id, force, shared);
  const fs::path parent = target.has_parent_path() ? target.parent_path() : fs::path(".");
  std::error_code ec;
  fs::create_directories(parent, ec);
  if (ec) throw Error(dir + ": cannot create the parent directory " + parent.string() + ": " + ec.message());
  if (::access(parent.c_str(), W_OK) != 0) throw Error(dir + ": directory " + parent.string() + " is not writable");
  lock_ = std::make_unique<FileLock>(LockPathFor(target_), lock_timeout_s, "results directory " + dir);
  CheckTarget(dir, target, catalogue, catalogue_id, force, shared);  // again, now that no other run can change it
}

ResultsDir::~ResultsDir() = default;

void ResultsDir::Write(const RunInfo& info, const std::vector<SampleResult>& results) {
  const fs::path target(target_);
  const std::string tmp = TempNameBeside(target_);
  std::error_code ec;
  if (!fs::create_directory(tmp, ec)) throw Error(dir_ + ": cannot create " + tmp + ": " + ec.message());
  try {
    WriteFilesInto(tmp, dir_, info, results);
    FsyncPath(tmp);
  } catch (...) {
    fs::remove_all(tmp, ec);  // incomplete: nothing of it is worth keeping
    throw;
  }
  // The run's results are complete in tmp: from here on a failure keeps them there, and says so.
  const auto kept = [&](const std::string& why, bool previous_intact) {
    return Error(dir_ + ": cannot put the results in place (" + why + "); " +
                 (previous_intact ? "the previous results are unchanged, and " : "") +
                 "this run's complete results are kept in " + tmp + " (move it there by hand)");
  };
  if (shared_) {
    fs::create_directories(target, ec);
    if (ec) throw kept("cannot create the directory: " + ec.message(), true);
    for (const char* name : kResultFiles) {
      if (!fs::exists(fs::path(tmp) / name)) continue;
      fs::rename(fs::path(tmp) / name, target / name, ec);
      if (ec) throw kept(std::string("cannot rename ") + name + ": " + ec.message(), false);
    }
    fs::remove_all(tmp, ec);
  } else if (!fs::exists(target)) {
    fs::rename(tmp, target, ec);
    if (ec) throw kept("cannot rename: " + ec.message(), true);
  } else if (ExchangePaths(tmp, target_)) {
    fs::remove_all(tmp, ec);  // it now holds the previous results
  } else {
    // No atomic exchange on this file system: the old directory moves aside for a moment.
    const std::string old = TempNameBeside(target_) + ".old";
    fs::rename(target, old, ec);
    if (ec) throw kept("cannot move the previous results aside: " + ec.message(), true);
    fs::rename(tmp, target, ec);
    if (ec) {
      std::error_code back;
      fs::rename(old, target, back);
      if (back)
        throw Error(dir_ + ": cannot put the results in place (" + ec.message() + "); the previous results are in " +
                    old + " and this run's in " + tmp + " (move them back by hand)");
      throw kept("cannot rename: " + ec.message(), true);
    }
    fs::remove_all(old, ec);
  }
  FsyncPath(target.has_parent_path() ? target.parent_path().string() : std::string("."));
}

void WriteResults(const std::string& dir, const RunInfo& info, const std::vector<SampleResult>& results, bool shared) {
  ResultsDir(dir, info.catalogue, info.catalogue_id, info.force, 0, shared).Write(info, results);
}

namespace {
// A vote has no inlier rate of its own (its "inliers" are the winning cluster's votes).
bool IsFusion(int measure_id) {
  const MeasureInfo* m = FindMeasure(measure_id);
  return m && m->kind == MeasureKind::kFusion;
}
}  // namespace

namespace {
// A view sample's table: the 6-DoF errors of every measure, best first.
std::string ViewTable(const SampleResult& r) {
  std::vector<const MeasureResult*> order;
  for (const auto& m : r.measures) order.push_back(&m);
  std::stable_sort(order.begin(), order.end(), [](const MeasureResult* a, const MeasureResult* b) {
    if (a->ok != b->ok) return a->ok;
    return a->ok && a->rre_deg < b->rre_deg;
  });
  std::ostringstream s;
  char line[256];
  std::snprintf(line, sizeof line, "%s/%s  view %.2f deg, %.3f m (overlap %.3f, gt %s)\n", r.scene.c_str(),
                r.sample.c_str(), r.view_angle_deg, r.gt_translation_m, r.overlap, ToString(r.gt));
  s << line << "measure             rre_deg     rte_m    rmse_m   ir_gt  inliers   seconds\n";
  for (const MeasureResult* m : order) {
    const std::string id = m->measure + " (" + std::to_string(m->measure_id) + ")";
    if (m->ok)
      std::snprintf(line, sizeof line, "%-16s %10s %9s %9s %7s %8zu %9.3f\n", id.c_str(), Num(m->rre_deg, 4).c_str(),
                    Num(m->rte_m, 4).c_str(), Num(m->rmse_m, 4).c_str(), Num(m->ir_gt, 3).c_str(), m->inliers,
                    m->seconds);
    else
      std::snprintf(line, sizeof line, "%-16s %10s %9s  failed: %s\n", id.c_str(), "-", "-",
                    m->reason.substr(0, 80).c_str());
    s << line;
  }
  return s.str();
}
}  // namespace

std::string Figure10Table(const SampleResult& r) {
  if (!IsInPlane(r.kind)) return ViewTable(r);
  const MeasureResult* mdv = nullptr;
  for (const auto& m : r.measures)
    if (m.measure_id == eval::kMdv) mdv = &m;
  std::vector<const MeasureResult*> order;
  for (const auto& m : r.measures) order.push_back(&m);
  std::stable_sort(order.begin(), order.end(), [](const MeasureResult* a, const MeasureResult* b) {
    if (a->ok != b->ok) return a->ok;
    return a->ok && a->abs_error_deg < b->abs_error_deg;
  });
  std::ostringstream s;
  char line[256];
  std::snprintf(line, sizeof line, "%s/%s  rotation %.2f deg (reference %.4f, gt %s)\n", r.scene.c_str(),
                r.sample.c_str(), r.rotation_deg, r.reference_angle_deg, ToString(r.gt));
  s << line;
  s << "DescID         ComputedRot  EstError  InlierRate  ObjFuncEstErr  ObjFuncRot  numVotes   seconds\n";
  for (const MeasureResult* m : order) {
    std::string id = m->measure + " (" + std::to_string(m->measure_id) + ")";
    if (m->ok) {
      std::snprintf(line, sizeof line, "%-14s %11.3f  %8.3f  %10s  %13s  %10s  %8s  %8.3f\n", id.c_str(),
                    m->computed_rotation_deg, m->error_deg,
                    IsFusion(m->measure_id) ? "n/a" : Num(m->inlier_rate, 3).c_str(),
                    mdv && mdv->ok ? Num(mdv->abs_error_deg, 3).c_str() : "n/a",
                    mdv && mdv->ok ? Num(mdv->computed_rotation_deg, 3).c_str() : "n/a",
                    mdv && mdv->ok ? std::to_string(mdv->inliers).c_str() : "n/a", m->seconds);
    } else {
      std::snprintf(line, sizeof line, "%-14s %11s  %8s  failed: %s\n", id.c_str(), "-", "-",
                    m->reason.substr(0, 80).c_str());
    }
    s << line;
  }
  if (mdv && mdv->details.contains("clusters")) {
    s << "MDv vote clusters:";
    int i = 0;
    for (const auto& c : mdv->details["clusters"]) {
      s << (i == mdv->details.value("winner", -1) ? "\n  * " : "\n    ");
      s << "mean " << Num(c.value("mean_deg", 0.0), 3) << " deg, members";
      for (const auto& member : c["members"]) s << " " << member.get<int>();
      ++i;
    }
    s << "\n";
  }
  return s.str();
}

std::string SummaryTable(const std::vector<SummaryRow>& rows,
                         const std::map<std::string, std::vector<SummaryRow>>& by_scene) {
  std::ostringstream s;
  char line[256];
  // The mdreg protocol's headline at the end, as before metrics_version 2 (empty without it):
  // mean_rre and mean_rte over every pair with an estimate, rr_1/2 = mdreg.rr_1deg_2cm.
  std::snprintf(line, sizeof line, "%-9s %-9s %-9s %7s %5s %9s %9s %9s %9s %8s %9s %9s %9s %7s\n", "kind", "gt",
                "measure", "samples", "fail", "mean|err|", "median", "p90", "max", "inliers", "median_s", "mean_rre",
                "mean_rte", "rr_1/2");
  s << line;
  for (const SummaryRow& r : rows) {
    std::snprintf(line, sizeof line, "%-9s %-9s %-9s %7zu %5zu %9s %9s %9s %9s %8s %9.3f %9s %9s %7s\n", r.kind.c_str(),
                  r.gt.c_str(), r.measure.c_str(), r.samples, r.failures, Num(r.mean_abs, 4).c_str(),
                  Num(r.median_abs, 4).c_str(), Num(r.p90_abs, 4).c_str(), Num(r.max_abs, 4).c_str(),
                  Num(r.mean_inlier_rate, 3).c_str(), r.median_seconds,
                  Num(r.Metric("mdreg.mean_rre_all_deg"), 4).c_str(), Num(r.Metric("mdreg.mean_rte_all_m"), 4).c_str(),
                  Num(r.Metric("mdreg.rr_1deg_2cm"), 3).c_str());
    s << line;
  }
  if (rows.empty()) return s.str();
  // Then one table per protocol, its console columns under its name (a column per value, 4
  // decimals); a per-scene protocol's table has each scene's rows, then the overall ones.
  std::vector<std::string> protocols;
  for (const metrics::Column& c : rows.front().metrics) {
    const std::string p = c.name.substr(0, c.name.find('.'));
    if (std::find(protocols.begin(), protocols.end(), p) == protocols.end()) protocols.push_back(p);
  }
  for (const std::string& p : protocols) {
    const metrics::Protocol& protocol = metrics::FindProtocol(p);
    const std::vector<std::string>& shown = protocol.console.empty() ? protocol.columns : protocol.console;
    const bool scenes = protocol.per_scene && !by_scene.empty();
    s << "\nprotocol " << p << " (eval/METRICS.md" << (scenes ? "; each scene, then the mean over scenes" : "")
      << (protocol.console.empty() ? "" : "; every column in summary.csv") << ")\n";
    auto row = [&](const std::string& scene, const SummaryRow& r) {
      if (scenes) {
        std::snprintf(line, sizeof line, "%-16s ", scene.c_str());
        s << line;
      }
      std::snprintf(line, sizeof line, "%-9s %-9s %-9s", r.kind.c_str(), r.gt.c_str(), r.measure.c_str());
      s << line;
      for (const std::string& name : shown) {
        const bool count = name.size() > 6 && name.compare(name.size() - 6, 6, "_pairs") == 0;  // a pair count
        std::snprintf(line, sizeof line, " %*s", static_cast<int>(name.size()),
                      Num(r.Metric(p + "." + name), count ? 0 : 4).c_str());
        s << line;
      }
      s << "\n";
    };
    if (scenes) {
      std::snprintf(line, sizeof line, "%-16s ", "scene");
      s << line;
    }
    std::snprintf(line, sizeof line, "%-9s %-9s %-9s", "kind", "gt", "measure");
    s << line;
    for (const std::string& name : shown) s << " " << name;
    s << "\n";
    for (const auto& [scene, scene_rows] : scenes ? by_scene : std::map<std::string, std::vector<SummaryRow>>{})
      for (const SummaryRow& r : scene_rows) row(scene, r);
    for (const SummaryRow& r : rows) row("(all)", r);
  }
  return s.str();
}

std::map<std::string, std::vector<SummaryRow>> SummarizeByScene(const std::vector<SampleResult>& results,
                                                                const std::vector<std::string>& protocols) {
  std::map<std::string, std::vector<SampleResult>> of;
  for (const SampleResult& r : results) of[r.scene].push_back(r);
  std::map<std::string, std::vector<SummaryRow>> out;
  for (const auto& [scene, rs] : of) out[scene] = Summarize(rs, protocols);
  return out;
}

}  // namespace mdreg
