// The process-wide registry of measures: the built-ins (builtins.cpp), then descriptors added at
// run time from id 100. Plugins are shared libraries loaded with dlopen.
#include <dlfcn.h>

#include <algorithm>
#include <cctype>
#include <deque>
#include <filesystem>
#include <mutex>

#include "estimate.hpp"
#include "measures/builtin.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"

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
  info.kind = MeasureKind::kDescriptor;
  r.measures.push_back(std::move(info));
  return r.measures.back().id;
}

// What a plugin's registration function is handed: it collects, and nothing is registered
// unless the whole registration succeeds.
class Collector final : public DescriptorRegistrar {
 public:
  void Add2D(const std::string& name, std::shared_ptr<const Descriptor2D> d) override {
    if (!d) throw Error("plugin descriptor " + name + " is null");
    MeasureInfo m;
    m.name = name;
    m.modality = Modality::k2D;
    m.make2d = [d](const EvalConfig&) { return d; };
    added.push_back(std::move(m));
  }
  void Add3D(const std::string& name, std::shared_ptr<const Descriptor3D> d) override {
    if (!d) throw Error("plugin descriptor " + name + " is null");
    MeasureInfo m;
    m.name = name;
    m.modality = Modality::k3D;
    m.make3d = [d](const EvalConfig&) { return d; };
    added.push_back(std::move(m));
  }
  std::vector<MeasureInfo> added;
};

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

std::vector<int> LoadDescriptorPlugin(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw Error(path + ": plugin not found (expected a shared library, e.g. libfoo.so)");
  // RTLD_LOCAL: two plugins may define the same internal symbols. The handle is never closed:
  // registered descriptors live in it.
  void* handle = ::dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!handle) throw Error(path + ": cannot load plugin: " + ::dlerror());
  using VersionFn = int (*)();
  using RegisterFn = void (*)(DescriptorRegistrar*);
  auto version = reinterpret_cast<VersionFn>(::dlsym(handle, "mdreg_descriptor_api_version"));
  auto reg = reinterpret_cast<RegisterFn>(::dlsym(handle, "mdreg_register_descriptors"));
  if (!version || !reg)
    throw Error(path +
                ": not an mdreg descriptor plugin (no mdreg_descriptor_api_version / "
                "mdreg_register_descriptors: define it with MDREG_DESCRIPTOR_PLUGIN, see eval/PLUGINS.md)");
  const int v = version();
  if (v != kDescriptorApiVersion)
    throw Error(path + ": plugin built against descriptor interface version " + std::to_string(v) +
                "; this mdreg speaks version " + std::to_string(kDescriptorApiVersion) +
                " (rebuild the plugin against this mdreg's mdreg/descriptor.hpp)");
  Collector collector;
  try {
    reg(&collector);
  } catch (const std::exception& e) {
    throw Error(path + ": plugin registration failed: " + e.what());
  }
  if (collector.added.empty()) throw Error(path + ": plugin registered no descriptor");
  const Json provenance = {{"plugin", path}, {"sha256", Sha256File(path)}, {"api_version", v}};
  std::vector<int> ids;
  for (MeasureInfo& m : collector.added) {
    m.provenance = provenance;
    try {
      ids.push_back(Register(std::move(m)));
    } catch (const Error& e) {
      throw Error(path + ": " + e.what());
    }
  }
  return ids;
}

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
