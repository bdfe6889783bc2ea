// Bindings of the evaluator (eval/include/mdreg/eval.hpp): options, per-sample evaluation, results.
// Option names and defaults come from mdreg::EvalConfig::Defaults().ToJson(): nothing is restated.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <cstdio>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "convert.hpp"
#include "mdreg/results.hpp"  // mdreg-eval's own writer: batch output has the same format
#include "mdreg/catalogue.hpp"
#include "mdreg/error.hpp"
#include "mdreg/eval.hpp"
#include "mdreg/measures.hpp"

namespace mdreg::py {

namespace {

// Leaf paths of a nested JSON object: {"a": {"b": 1}} -> {"a.b": 1}.
void Flatten(const Json& j, const std::string& prefix, std::map<std::string, Json>* out) {
  if (j.is_object() && !j.empty()) {
    for (auto it = j.begin(); it != j.end(); ++it) {
      Flatten(it.value(), prefix.empty() ? it.key() : prefix + "." + it.key(), out);
    }
  } else {
    (*out)[prefix] = j;
  }
}

std::map<std::string, Json> FlatDefaults() {
  static const std::map<std::string, Json> flat = [] {
    std::map<std::string, Json> f;
    Flatten(EvalConfig::Defaults().ToJson(), "", &f);
    return f;
  }();
  return flat;
}

// Python keyword names cannot hold dots: "ransac2d_threshold_px" names "ransac2d.threshold_px".
std::string KeywordName(const std::string& key) {
  std::string k = key;
  for (char& c : k) {
    if (c == '.') c = '_';
  }
  return k;
}

std::string ResolveKey(const std::string& name) {
  const auto& flat = FlatDefaults();
  if (flat.count(name)) return name;
  std::vector<std::string> hits;
  for (const auto& kv : flat) {
    if (KeywordName(kv.first) == name) hits.push_back(kv.first);
  }
  if (hits.size() == 1) return hits[0];
  if (hits.size() > 1) throw Error("option '" + name + "' is ambiguous: write it with a dot, e.g. '" + hits[0] + "'");
  // A key that moved (into a measure's own section) gets the configuration's message naming where
  // it went, written with its dot or as a keyword (run_refine_max_depth_m: run.refine_max_depth_m).
  std::vector<std::string> old_keys = {name};
  if (const std::size_t u = name.find('_'); u != std::string::npos)
    old_keys.push_back(name.substr(0, u) + "." + name.substr(u + 1));
  for (const std::string& old_key : old_keys) {
    try {
      EvalConfig::Defaults().SetJson(old_key, Json());
    } catch (const Error& e) {
      if (std::string(e.what()).find("' is now '") != std::string::npos) throw;
    }
  }
  std::string known;
  for (const auto& kv : flat) known += (known.empty() ? "" : ", ") + kv.first;
  throw Error("unknown evaluator option '" + name + "' (known: " + known + ")");
}

// One keyword as (configuration key, value) pairs: a section given as a dict,
// EvalOptions(ransac2d={"threshold_px": 3.0}), gives one pair per field.
void Collect(const std::string& name, pyb::handle value, std::vector<std::pair<std::string, pyb::handle>>* out) {
  const auto& flat = FlatDefaults();
  if (!flat.count(name) && pyb::isinstance<pyb::dict>(value)) {
    bool is_section = false;
    for (const auto& kv : flat) is_section |= kv.first.rfind(name + ".", 0) == 0;
    if (is_section) {
      for (auto item : pyb::reinterpret_borrow<pyb::dict>(value))
        Collect(name + "." + pyb::str(item.first).cast<std::string>(), item.second, out);
      return;
    }
  }
  out->push_back({ResolveKey(name), value});
}

void SetKey(EvalConfig& config, const std::string& key, pyb::handle value) {
  if (pyb::isinstance<pyb::str>(value) && !FlatDefaults().at(key).is_string()) {
    config.Set(key, value.cast<std::string>());  // "0.1", "true": parsed as the C++ field's type
  } else {
    config.SetJson(key, JsonFromPython(value));
  }
}

// o["key"] = value, o.set(key, value): in the order the caller sets them (a later run.profile
// applies its values over earlier ones, as --set does).
void SetOne(EvalConfig& config, const std::string& name, pyb::handle value) {
  std::vector<std::pair<std::string, pyb::handle>> items;
  Collect(name, value, &items);
  for (const auto& [key, v] : items) SetKey(config, key, v);
}

EvalConfig FromKwargs(const pyb::kwargs& kwargs) {
  EvalConfig config = EvalConfig::Defaults();
  std::vector<std::pair<std::string, pyb::handle>> items;
  for (auto item : kwargs) Collect(pyb::str(item.first).cast<std::string>(), item.second, &items);
  EvalConfig::ProfileFirst(&items);  // explicit values win, as in mdreg-eval --config
  for (const auto& [key, v] : items) SetKey(config, key, v);
  config.Check();
  return config;
}

EvalConfig FromJson(const Json& j) {
  EvalConfig config = EvalConfig::Defaults();
  std::map<std::string, Json> flat;
  Flatten(j, "", &flat);
  std::vector<std::pair<std::string, Json>> items(flat.begin(), flat.end());
  EvalConfig::ProfileFirst(&items);
  for (const auto& [key, value] : items) config.SetJson(key, value);
  config.Check();
  return config;
}

std::string Repr(const EvalConfig& config) {
  std::map<std::string, Json> now;
  Flatten(config.ToJson(), "", &now);
  const auto& defaults = FlatDefaults();
  std::string changed;
  for (const auto& kv : now) {
    auto d = defaults.find(kv.first);
    if (d != defaults.end() && d->second == kv.second) continue;
    changed += (changed.empty() ? "" : ", ") + KeywordName(kv.first) + "=" +
               pyb::repr(JsonToPython(kv.second)).cast<std::string>();
  }
  return "EvalOptions(" + changed + ")" + (changed.empty() ? "  # the C++ defaults" : "") + "";
}

pyb::object MeasureByName(const SampleResult& r, const std::string& name) {
  for (const auto& m : r.measures) {
    if (m.measure == name) return pyb::cast(m);
  }
  throw pyb::key_error("no measure '" + name + "' in this result");
}

SampleResult EvaluateWithoutGil(Evaluator& evaluator, const SceneRecord& scene, const SampleRecord& sample) {
  pyb::gil_scoped_release release;  // lets Dask's heartbeats and other Python threads run
  return evaluator.Evaluate(scene, sample);
}

SampleResult EvaluateFromCatalogue(Evaluator& evaluator, const Catalogue& catalogue, const std::string& id) {
  const auto slash = id.find('/');
  if (slash == std::string::npos) throw Error("sample id '" + id + "' is not of the form scene/sample");
  SampleRecord sample = catalogue.LoadSample(id);
  SceneRecord scene = catalogue.LoadScene(sample.scene, SceneFrames::kA);  // the evaluator reads A only
  return EvaluateWithoutGil(evaluator, scene, sample);
}

// ResultRows from mdreg.Results' typed columns (python/mdreg/results.py): every 1-D column of
// `rows` as strings (numpy object/str arrays) or float64 numbers, the matrices (N, 4, 4) and
// (N, 3, 3) or None, each curve (N, K) with all-NaN rows meaning none, and the details dicts.
ResultRows RowsFromPython(const std::string& source, const pyb::dict& rows, pyb::handle T, pyb::handle H,
                          const pyb::dict& curves, pyb::handle details) {
  ResultRows out;
  out.source = source;
  bool first = true;
  auto count = [&](std::size_t n, const std::string& what) {
    if (first)
      out.n = n, first = false;
    else if (n != out.n)
      throw Error(source + ": " + what + " has " + std::to_string(n) + " rows, expected " + std::to_string(out.n));
  };
  const pyb::object numpy = pyb::module_::import("numpy");
  for (const auto& [key, value] : rows) {
    const std::string name = pyb::str(key);
    const std::string kind = pyb::str(numpy.attr("asarray")(value).attr("dtype").attr("kind"));
    if (kind == "O" || kind == "U" || kind == "S") {
      std::vector<std::string> v;
      for (pyb::handle x : value) {
        if (!pyb::isinstance<pyb::str>(x))
          throw Error(source + ": /rows/" + name + " holds " + std::string(pyb::repr(x)) + ", expected strings");
        v.push_back(x.cast<std::string>());
      }
      count(v.size(), "/rows/" + name);
      out.strings[name] = std::move(v);
    } else {
      pyb::buffer_info info;
      const pyb::object keep = ContiguousArray(value, "float64", {-1}, source + ": /rows/" + name, &info);
      const auto* p = static_cast<const double*>(info.ptr);
      count(static_cast<std::size_t>(info.shape[0]), "/rows/" + name);
      out.numbers[name].assign(p, p + info.shape[0]);
    }
  }
  auto matrices = [&](pyb::handle obj, int r, int c, const std::string& name, auto* to) {
    if (obj.is_none()) return;
    pyb::buffer_info info;
    const pyb::object keep = ContiguousArray(obj, "float64", {-1, r, c}, source + ": /rows/" + name, &info);
    count(static_cast<std::size_t>(info.shape[0]), "/rows/" + name);
    const auto* p = static_cast<const double*>(info.ptr);
    for (pyb::ssize_t i = 0; i < info.shape[0]; ++i) {
      typename std::remove_pointer_t<decltype(to)>::value_type m;
      for (int a = 0; a < r; ++a)
        for (int b = 0; b < c; ++b) m(a, b) = p[(i * r + a) * c + b];
      to->push_back(m);
    }
  };
  matrices(T, 4, 4, "T_sample_from_a", &out.T_sample_from_a);
  matrices(H, 3, 3, "H_sample_from_a", &out.H_sample_from_a);
  for (const auto& [key, value] : curves) {
    const std::string name = pyb::str(key);
    pyb::buffer_info info;
    const pyb::object keep = ContiguousArray(value, "float64", {-1, -1}, source + ": /rows/" + name, &info);
    count(static_cast<std::size_t>(info.shape[0]), "/rows/" + name);
    const auto* p = static_cast<const double*>(info.ptr);
    const pyb::ssize_t k = info.shape[1];
    std::vector<std::vector<double>>& c = out.curves[name];
    for (pyb::ssize_t i = 0; i < info.shape[0]; ++i) {
      std::vector<double> row(p + i * k, p + (i + 1) * k);
      bool none = true;
      for (double v : row) none &= std::isnan(v);
      c.push_back(none ? std::vector<double>{} : std::move(row));
    }
  }
  if (!details.is_none()) {
    for (pyb::handle d : details) {
      try {
        out.details.push_back(JsonFromPython(d));
      } catch (const std::exception& e) {  // NaN or inf, which JSON has not (Python's json reads them)
        throw Error(source + ": /rows/details_json row " + std::to_string(out.details.size()) +
                    ": not JSON that can be written again (" + e.what() + ")");
      }
    }
    count(out.details.size(), "/rows/details_json");
  }
  return out;
}

}  // namespace

void DefineEval(pyb::module_& m) {
  SetLibraryLogs(false);  // OpenCV's and PCL's info lines never on a batch's or a notebook's stdout
  using pyb::arg;

  pyb::class_<EvalConfig>(m, "EvalOptions",
                          "The evaluator's configuration. Keyword arguments name fields as "
                          "'section_field' (or pass a dict per section, or use set('section.field', v)); "
                          "defaults are the C++ option structs'. Raises mdreg.Error on an unknown key "
                          "or a bad value.")
      .def(pyb::init(&FromKwargs))
      .def_static("defaults", &EvalConfig::Defaults)
      .def_static("from_file", &EvalConfig::FromFile, arg("path"), "A TOML (.toml) or JSON (.json) file.")
      .def_static(
          "from_dict", [](pyb::dict d) { return FromJson(JsonFromPython(d)); }, arg("config"),
          "Nested {'section': {'field': value}} as to_dict() returns.")
      .def_static(
          "from_json", [](const std::string& text) { return FromJson(Json::parse(text)); }, arg("text"))
      .def(
          "set", [](EvalConfig& c, const std::string& key, pyb::object value) { SetOne(c, key, value); }, arg("key"),
          arg("value"))
      .def("__getitem__",
           [](const EvalConfig& c, const std::string& key) {
             std::map<std::string, Json> now;
             Flatten(c.ToJson(), "", &now);
             return JsonToPython(now.at(ResolveKey(key)));
           })
      .def("__setitem__", [](EvalConfig& c, const std::string& key, pyb::object value) { SetOne(c, key, value); })
      .def_static(
          "keys",
          [] {
            std::vector<std::string> keys;
            for (const auto& kv : FlatDefaults()) keys.push_back(kv.first);
            return keys;
          },
          "Every option as 'section.field'.")
      .def("to_dict", [](const EvalConfig& c) { return JsonToPython(c.ToJson()); })
      .def("to_json", [](const EvalConfig& c) { return c.ToJson().dump(); })
      .def("to_toml", &EvalConfig::ToToml)
      .def("check", &EvalConfig::Check)
      .def("__eq__", [](const EvalConfig& a, const EvalConfig& b) { return a.ToJson() == b.ToJson(); })
      .def("__repr__", &Repr)
      .def("__str__", &EvalConfig::ToToml)
      .def(pyb::pickle([](const EvalConfig& c) { return c.ToJson().dump(); },
                       [](const std::string& text) { return FromJson(Json::parse(text)); }));

  pyb::class_<MeasureResult>(m, "MeasureResult", "One measure's estimate on one sample.")
      .def_readonly("measure_id", &MeasureResult::measure_id)
      .def_readonly("measure", &MeasureResult::measure)
      .def_readonly("ok", &MeasureResult::ok)
      .def_property_readonly("status", [](const MeasureResult& r) { return r.ok ? "ok" : "failed"; })
      .def_readonly("reason", &MeasureResult::reason)
      .def_readonly("computed_rotation_deg", &MeasureResult::computed_rotation_deg)
      .def_readonly("error_deg", &MeasureResult::error_deg, "signed, wrapped to (-180, 180]")
      .def_readonly("abs_error_deg", &MeasureResult::abs_error_deg)
      .def_readonly("correspondences", &MeasureResult::correspondences)
      .def_readonly("inliers", &MeasureResult::inliers)
      .def_readonly("inlier_rate", &MeasureResult::inlier_rate)
      .def_readonly("iterations", &MeasureResult::iterations)
      .def_readonly("seconds", &MeasureResult::seconds)
      .def_readonly("rre_deg", &MeasureResult::rre_deg, "geodesic rotation error (eval/METRICS.md), NaN without a pose")
      .def_readonly("rte_m", &MeasureResult::rte_m, "translation error (m)")
      .def_readonly("rmse_m", &MeasureResult::rmse_m, "true RMSE of A's valid points under the estimate (m)")
      .def_readonly("ir_gt", &MeasureResult::ir_gt,
                    "fraction of the measure's correspondences right under the ground truth")
      .def_readonly("superglue_error_deg", &MeasureResult::superglue_error_deg, "auc protocol's pose error (deg)")
      .def_readonly("imc_error_deg", &MeasureResult::imc_error_deg, "imc protocol's pose error (deg)")
      .def_readonly("info_error_m2", &MeasureResult::info_error_m2, "3dmatch protocol's information-matrix error (m^2)")
      .def_readonly("ir_mutual", &MeasureResult::ir_mutual, "3dmatch protocol's IR over all mutual matches (3D)")
      .def_readonly("mma_mutual_px", &MeasureResult::mma_mutual_px,
                    "hpatches protocol: the fraction of all mutual nearest neighbours within 1..10 px (2D descriptors)")
      .def_readonly("ir_mutual_tau1", &MeasureResult::ir_mutual_tau1,
                    "3dmatch protocol: IR over all mutual matches at tau1 = 1..20 cm (3D descriptors)")
      .def_readonly("bestk_fraction_px", &MeasureResult::bestk_fraction_px,
                    "2D: fraction of the best-K matches within 1, 3, 5, 10 px of the ground truth")
      .def_property_readonly("T_sample_from_a", [](const MeasureResult& r) { return MatrixToNumpy(r.T_sample_from_a); })
      .def_property_readonly("H_sample_from_a", [](const MeasureResult& r) { return MatrixToNumpy(r.H_sample_from_a); })
      .def_property_readonly(
          "details", [](const MeasureResult& r) { return JsonToPython(r.details); },
          "Derived parameters, MDv clusters, MDv+ weights and refinement (a dict).")
      .def_property_readonly("details_json", [](const MeasureResult& r) { return r.details.dump(); })
      .def("__repr__", [](const MeasureResult& r) {
        char text[256];
        if (r.ok) {
          std::snprintf(text, sizeof(text), "MeasureResult(%s, rotation %.4f deg, error %+.4f deg, %zu/%zu inliers)",
                        r.measure.c_str(), r.computed_rotation_deg, r.error_deg, r.inliers, r.correspondences);
        } else {
          std::snprintf(text, sizeof(text), "MeasureResult(%s, failed: %s)", r.measure.c_str(), r.reason.c_str());
        }
        return std::string(text);
      });

  pyb::class_<SampleResult>(m, "SampleResult", "Every selected measure on one sample, in id order.")
      .def_readonly("scene", &SampleResult::scene)
      .def_readonly("sample", &SampleResult::sample)
      .def_property_readonly("id", [](const SampleResult& r) { return r.scene + "/" + r.sample; })
      .def_property_readonly("gt", [](const SampleResult& r) { return std::string(ToString(r.gt)); })
      .def_readonly("rotation_deg", &SampleResult::rotation_deg)
      .def_readonly("reference_angle_deg", &SampleResult::reference_angle_deg)
      .def_property_readonly("kind", [](const SampleResult& r) { return std::string(ToString(r.kind)); })
      .def_readonly("overlap", &SampleResult::overlap)
      .def_readonly("view_angle_deg", &SampleResult::view_angle_deg, "geodesic angle of the ground-truth rotation")
      .def_readonly("gt_translation_m", &SampleResult::gt_translation_m)
      .def_readonly("measures", &SampleResult::measures)
      .def_readonly("seconds", &SampleResult::seconds, "wall time of the whole sample")
      .def("measure", &MeasureByName, arg("name"), "The result of one measure by name ('SIFT' ... 'MDv+').")
      .def_property_readonly(
          "mdv_clusters",
          [](const SampleResult& r) -> pyb::object {
            for (const auto& mr : r.measures) {
              if (mr.measure == "MDv" && mr.details.contains("clusters")) return JsonToPython(mr.details["clusters"]);
            }
            return pyb::none();
          },
          "MDv's vote clusters (from its details), or None when MDv was not evaluated.")
      .def(
          "to_json", [](const SampleResult& r) { return SampleResultToJson(r).dump(); },
          "Lossless JSON (NaN as null); SampleResult.from_json reads it back.")
      .def_static(
          "from_json", [](const std::string& text) { return SampleResultFromJson(Json::parse(text)); }, arg("text"))
      .def(pyb::pickle([](const SampleResult& r) { return SampleResultToJson(r).dump(); },
                       [](const std::string& text) { return SampleResultFromJson(Json::parse(text)); }))
      .def("__repr__", [](const SampleResult& r) {
        return "SampleResult('" + r.scene + "/" + r.sample + "', " + std::to_string(r.measures.size()) + " measures, " +
               std::to_string(r.seconds) + " s)";
      });

  pyb::class_<Evaluator>(m, "Evaluator",
                         "Evaluates samples; the model side (scene A) is cached per scene name, so use "
                         "one Evaluator per catalogue.")
      .def(pyb::init([](pyb::object options, int threads) {
             auto evaluator = std::make_unique<Evaluator>(
                 options.is_none() ? EvalConfig::Defaults() : options.cast<EvalConfig>(), threads);
             SetLibraryThreads(threads);  // OpenCV's threads too, as mdreg-eval: no oversubscribed cores
             return evaluator;
           }),
           arg("options") = pyb::none(), arg("threads") = 1)
      .def("evaluate", &EvaluateWithoutGil, arg("scene"), arg("sample"))
      .def("evaluate_sample", &EvaluateFromCatalogue, arg("catalogue"), arg("sample_id"))
      .def("clear_cache", &Evaluator::ClearCache);

  m.def(
      "write_results",
      [](const std::string& dir, const std::vector<SampleResult>& results, const std::string& catalogue,
         const std::string& catalogue_id, const EvalConfig& options, int threads, const std::string& command_line,
         pyb::object plugins, bool force, bool shared, const std::vector<std::string>& protocols) {
        RunInfo info;
        info.protocols = SelectProtocols(protocols);
        info.catalogue = catalogue;
        info.catalogue_id = catalogue_id;
        info.force = force;
        info.config = options.ToJson();
        info.config_toml = options.ToToml();  // config.toml with the results, as mdreg-eval writes it
        info.config["threads"] = threads;     // as mdreg-eval records it
        info.config["plugins"] = plugins.is_none() ? PluginProvenance() : JsonFromPython(plugins);
        info.threads = threads;
        info.command_line = command_line;
        pyb::gil_scoped_release release;
        WriteResults(dir, info, results, shared);
      },
      arg("dir"), arg("results"), arg("catalogue"), arg("catalogue_id"), arg("options"), arg("threads") = 1,
      arg("command_line") = "", arg("plugins") = pyb::none(), arg("force") = false, arg("shared") = true,
      arg("protocols") = std::vector<std::string>{},
      "Writes results.csv, summary.csv, results.h5 and config.toml into dir exactly as mdreg-eval does "
      "(atomically). "
      "plugins: what the config records of the plugins (default: this process's registered ones). "
      "force: replace another catalogue's results. shared: dir also holds a batch's files (each results "
      "file renamed into place); otherwise mdreg-eval's rule (a directory of its files only, exchanged whole). "
      "protocols: the metrics protocols of the summary (eval/METRICS.md; empty: all).");
  m.def(
      "sample_results_from_rows",
      [](const std::string& source, const pyb::dict& rows, pyb::handle T, pyb::handle H, const pyb::dict& curves,
         pyb::handle details) { return SampleResultsFromRows(RowsFromPython(source, rows, T, H, curves, details)); },
      arg("source"), arg("rows"), arg("T_sample_from_a") = pyb::none(), arg("H_sample_from_a") = pyb::none(),
      arg("curves") = pyb::dict(), arg("details") = pyb::none(),
      "The SampleResults of results rows (mdreg.Results' columns: rows, the matrices, the curves and the "
      "details), typed as the writer stored them; mdreg.Error naming `source` and the row otherwise.");
  m.def(
      "merge_sample_results",
      [](std::vector<SampleResult> base, const std::vector<SampleResult>& added, const std::vector<std::string>& drop) {
        for (SampleResult& s : base) {
          auto& ms = s.measures;
          ms.erase(std::remove_if(ms.begin(), ms.end(),
                                  [&](const MeasureResult& m) {
                                    return std::find(drop.begin(), drop.end(), m.measure) != drop.end();
                                  }),
                   ms.end());
        }
        base.erase(std::remove_if(base.begin(), base.end(), [](const SampleResult& s) { return s.measures.empty(); }),
                   base.end());
        std::map<std::pair<std::string, std::string>, std::size_t> at;
        for (std::size_t i = 0; i < base.size(); ++i) at[{base[i].scene, base[i].sample}] = i;
        for (const SampleResult& a : added) {
          const auto [it, fresh] = at.emplace(std::make_pair(a.scene, a.sample), base.size());
          if (fresh)
            base.push_back(a);
          else
            base[it->second].measures.insert(base[it->second].measures.end(), a.measures.begin(), a.measures.end());
        }
        for (SampleResult& s : base)  // stable: rows of one id keep their order
          std::stable_sort(s.measures.begin(), s.measures.end(),
                           [](const MeasureResult& x, const MeasureResult& y) { return x.measure_id < y.measure_id; });
        return base;
      },
      arg("base"), arg("added"), arg("drop") = std::vector<std::string>{},
      "base without the measures named in drop (and samples left without a measure), with added's measures "
      "joined to their samples (new samples after), each sample's measures in id order.");
  m.def(
      "summarize_results",
      [](const std::vector<SampleResult>& results, const std::vector<std::string>& protocols) {
        const std::vector<SummaryRow> rows = Summarize(results, protocols);  // SelectProtocols checks the names
        pyb::list gt, measure_id, measure, samples, failures, mean_abs, median_abs, p90_abs, max_abs, rate, secs, kind;
        std::map<std::string, pyb::list> metric;
        for (const std::string& c : ProtocolColumns(protocols)) metric[c] = pyb::list();
        for (const SummaryRow& r : rows) {
          gt.append(r.gt);
          measure_id.append(r.measure_id);
          measure.append(r.measure);
          samples.append(r.samples);
          failures.append(r.failures);
          mean_abs.append(r.mean_abs);
          median_abs.append(r.median_abs);
          p90_abs.append(r.p90_abs);
          max_abs.append(r.max_abs);
          rate.append(r.mean_inlier_rate);
          secs.append(r.median_seconds);
          kind.append(r.kind);
          for (auto& [name, column] : metric) column.append(r.Metric(name));
        }
        pyb::dict out;
        out["gt"] = gt;
        out["measure_id"] = measure_id;
        out["measure"] = measure;
        out["samples"] = samples;
        out["failures"] = failures;
        out["mean_abs_error_deg"] = mean_abs;
        out["median_abs_error_deg"] = median_abs;
        out["p90_abs_error_deg"] = p90_abs;
        out["max_abs_error_deg"] = max_abs;
        out["mean_inlier_rate"] = rate;
        out["median_seconds"] = secs;
        out["kind"] = kind;
        for (const std::string& c : ProtocolColumns(protocols)) out[c.c_str()] = metric[c];
        return out;
      },
      arg("results"), arg("protocols") = std::vector<std::string>{},
      "summary.csv's columns ({name: list}, in its row order) of SampleResults, computed by mdreg-eval's own "
      "Summarize with the protocols given (eval/METRICS.md; empty: all).");
  m.def(
      "evaluate_sample",
      [](pyb::object catalogue, const std::string& sample_id, pyb::object options, int threads) {
        EvalConfig config = options.is_none() ? EvalConfig::Defaults() : options.cast<EvalConfig>();
        Evaluator evaluator(config, threads);
        if (pyb::isinstance<Catalogue>(catalogue)) {
          return EvaluateFromCatalogue(evaluator, catalogue.cast<const Catalogue&>(), sample_id);
        }
        Catalogue opened = Catalogue::Open(pyb::str(catalogue).cast<std::string>());
        return EvaluateFromCatalogue(evaluator, opened, sample_id);
      },
      arg("catalogue"), arg("sample_id"), arg("options") = pyb::none(), arg("threads") = 1,
      "Evaluates one sample ('scene/sample') of a catalogue (a path or a Catalogue) with every selected "
      "measure. Raises mdreg.Error naming the file or option.");
}

}  // namespace mdreg::py
