// The process-wide registry of measures: the built-ins (builtins.cpp), then descriptors added at
// run time from id 100. C++ plugins are shared libraries, each loaded in worker processes of its
// own (plugin_host/supervisor.hpp), never in mdreg's.
#include <algorithm>
#include <cctype>
#include <deque>
#include <filesystem>
#include <mutex>

#include "eval_config.hpp"
#include "estimate.hpp"
#include "measures/builtin.hpp"
#include "measures/vote.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "plugin_host/supervisor.hpp"

namespace mdreg {

namespace {

struct Registry {
  std::mutex mutex;
  // A deque: FindMeasure hands out pointers, and entries are only ever appended.
  std::deque<MeasureInfo> measures{eval::BuiltinMeasures().begin(), eval::BuiltinMeasures().end()};
  int next_id = kFirstPluginMeasureId;
};

Registry& TheRegistry() {
  static Registry r;
  return r;
}

bool SameIgnoringCase(const std::string& a, const std::string& b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(static_cast<unsigned char>(x)) == std::tolower(static_cast<unsigned char>(y));
         });
}

void CheckName(const std::string& name) {
  const bool ok_chars = !name.empty() && name.size() <= 64 && std::all_of(name.begin(), name.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '+' || c == '.';
  });
  const bool all_digits =
      std::all_of(name.begin(), name.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); });
  if (!ok_chars || all_digits)
    throw Error("measure name '" + name +
                "' is not valid: 1 to 64 letters, digits, '_', '-', '+' or '.', and not all digits");
}

int Register(MeasureInfo info, int id = -1) {
  CheckName(info.name);
  if (id != -1 && id < kFirstPluginMeasureId)
    throw Error("measure " + info.name + ": id " + std::to_string(id) + " is below " +
                std::to_string(kFirstPluginMeasureId) + " (ids 0..99 are the built-ins')");
  Registry& r = TheRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  for (MeasureInfo& m : r.measures) {
    if (!SameIgnoringCase(m.name, info.name)) continue;
    if (!m.builtin && m.name == info.name && m.modality == info.modality && m.provenance == info.provenance &&
        (id == -1 || id == m.id)) {
      m.make2d = std::move(info.make2d);
      m.make3d = std::move(info.make3d);
      m.vote = std::move(info.vote);
      return m.id;
    }
    throw Error("measure name '" + info.name + "' is taken by " + (m.builtin ? "a built-in measure" : "a plugin") +
                " (id " + std::to_string(m.id) + (m.builtin ? "" : ", " + m.provenance.dump()) + ")");
  }
  for (const MeasureInfo& m : r.measures)
    if (m.id == id) throw Error("measure " + info.name + ": id " + std::to_string(id) + " is taken by " + m.name);
  info.id = id == -1 ? r.next_id : id;
  r.next_id = std::max(r.next_id, info.id + 1);
  info.builtin = false;
  info.kind = info.vote ? MeasureKind::kFusion : MeasureKind::kDescriptor;
  r.measures.push_back(std::move(info));
  return r.measures.back().id;
}

// A descriptor measure whose Compute runs in `workers`, as their descriptor `index`; the time
// limit per call is the configuration's run.plugin_timeout_s.
MeasureInfo RemoteMeasure(const std::string& name, Modality modality, std::shared_ptr<plugin::Workers> workers,
                          int index) {
  MeasureInfo m;
  m.name = name;
  m.modality = modality;
  if (modality == Modality::k2D)
    m.make2d = [workers, index, name](const EvalConfig& c) {
      return plugin::RemoteDescriptor2D(workers, index, name, c.impl().run.plugin_timeout_s);
    };
  else
    m.make3d = [workers, index, name](const EvalConfig& c) {
      return plugin::RemoteDescriptor3D(workers, index, name, c.impl().run.plugin_timeout_s);
    };
  return m;
}

}  // namespace

const char* ToString(Modality modality) {
  switch (modality) {
    case Modality::k2D:
      return "2D";
    case Modality::k3D:
      return "3D";
    case Modality::kFused:
      return "fused";
  }
  return "?";
}

std::vector<MeasureInfo> RegisteredMeasures() {
  Registry& r = TheRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  return {r.measures.begin(), r.measures.end()};  // built-ins, then in registration order: id order
}

const MeasureInfo* FindMeasure(int id) {
  Registry& r = TheRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  for (const MeasureInfo& m : r.measures)
    if (m.id == id) return &m;
  return nullptr;
}

const MeasureInfo* FindMeasure(const std::string& name) {
  Registry& r = TheRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  for (const MeasureInfo& m : r.measures)
    if (m.name == name) return &m;
  for (const MeasureInfo& m : r.measures)
    if (SameIgnoringCase(m.name, name)) return &m;
  return nullptr;
}

namespace {

template <class Factory>
int RegisterDescriptor(const std::string& name, Modality modality, Factory factory, Factory MeasureInfo::*slot,
                       Json provenance, int id) {
  if (!factory) throw Error("descriptor " + name + ": no factory");
  MeasureInfo m;
  m.name = name;
  m.modality = modality;
  m.*slot = std::move(factory);
  m.provenance = std::move(provenance);
  return Register(std::move(m), id);
}

}  // namespace

int RegisterDescriptor2D(const std::string& name, Descriptor2DFactory factory, Json provenance, int id) {
  return RegisterDescriptor(name, Modality::k2D, std::move(factory), &MeasureInfo::make2d, std::move(provenance), id);
}

int RegisterDescriptor3D(const std::string& name, Descriptor3DFactory factory, Json provenance, int id) {
  return RegisterDescriptor(name, Modality::k3D, std::move(factory), &MeasureInfo::make3d, std::move(provenance), id);
}

int eval::RegisterVote(const std::string& name, VoteFn vote, Json provenance, int id) {
  return RegisterVote(name, std::move(vote), VoteHooks{}, std::move(provenance), id);
}

int eval::RegisterVote(const std::string& name, VoteFn vote, VoteHooks hooks, Json provenance, int id) {
  if (!vote) throw Error("vote " + name + ": no function");
  MeasureInfo m;
  m.name = name;
  m.modality = Modality::kFused;
  m.vote = std::make_shared<const VoteBehaviour>(VoteBehaviour{std::move(vote), std::move(hooks)});
  m.provenance = std::move(provenance);
  return Register(std::move(m), id);
}

std::vector<int> LoadDescriptorPlugin(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw Error(path + ": plugin not found (expected a shared library, e.g. libfoo.so)");
  // The library is loaded, checked and registered in a worker, which says what it registered;
  // nothing of it runs in this process. Loading has the default time limit per call.
  auto workers = std::make_shared<plugin::Workers>(std::vector<std::string>{plugin::WorkerExecutable(), path}, path);
  plugin::Message announced;
  try {
    announced = workers->Start(RunOptions{}.plugin_timeout_s);
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
  const Json provenance = {{"plugin", path}, {"sha256", Sha256File(path)}, {"api_version", kDescriptorApiVersion}};
  std::vector<MeasureInfo> added;
  for (std::size_t i = 0; i < announced.size(); ++i) {
    const std::string name = announced[i].value("name", "");
    const Modality modality = announced[i].value("modality", "") == "3D" ? Modality::k3D : Modality::k2D;
    added.push_back(RemoteMeasure(name, modality, workers, static_cast<int>(i)));
    added.back().provenance = provenance;
  }
  std::vector<int> ids;
  for (MeasureInfo& m : added) {
    try {
      ids.push_back(Register(std::move(m)));
    } catch (const Error& e) {
      throw Error(path + ": " + e.what());
    }
  }
  return ids;
}

int RegisterIsolatedDescriptor(const std::string& name, Modality modality, std::vector<std::string> command,
                               Json provenance, int id) {
  if (modality == Modality::kFused) throw Error("descriptor " + name + ": modality must be 2D or 3D");
  MeasureInfo m = RemoteMeasure(name, modality, std::make_shared<plugin::Workers>(std::move(command), name), 0);
  m.provenance = std::move(provenance);
  return Register(std::move(m), id);
}

void InterruptPluginCalls() noexcept { plugin::Interrupt(); }

std::uint64_t InterruptedPluginCalls() { return plugin::InterruptedCalls(); }

Json PluginProvenance() {
  Json out = Json::array();
  for (const MeasureInfo& m : RegisteredMeasures())
    if (!m.builtin)
      out.push_back({{"id", m.id}, {"name", m.name}, {"modality", ToString(m.modality)}, {"provenance", m.provenance}});
  return out;
}

}  // namespace mdreg

namespace mdreg::eval {

const char* MeasureName(int id) {
  const MeasureInfo* m = FindMeasure(id);
  return m ? m->name.c_str() : "unknown";
}

int MeasureFromName(const std::string& name) {
  const MeasureInfo* m = FindMeasure(name);
  return m ? m->id : -1;
}

Modality MeasureModality(int id) {
  const MeasureInfo* m = FindMeasure(id);
  if (!m) throw Error("measure id " + std::to_string(id) + " is not registered");
  return m->modality;
}

}  // namespace mdreg::eval
