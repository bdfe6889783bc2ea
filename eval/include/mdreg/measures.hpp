// The measures the evaluator reports, keyed by name: the 2014 report's ids 0..10 plus MDv+ (11),
// and descriptors added at run time (C++ plugins, Python functions) from id 100 in order of
// registration. One registry per process; an Evaluator takes a snapshot of it when it is made.
#pragma once
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "mdreg/descriptor.hpp"
#include "mdreg/metadata.hpp"

namespace mdreg {

class EvalConfig;
struct VoteBehaviour;         // a vote's function (eval/src/measures/vote.hpp), opaque here
struct CombinationBehaviour;  // a combination's inputs and function (eval/src/measures/combination.hpp)
class OptionsSection;         // a measure's options section (eval/src/eval_config.hpp)

enum class Modality { k2D, k3D, kFused };
const char* ToString(Modality modality);  // "2D", "3D", "fused"

// descriptor: its own features, matched and fitted alone; combination: one fit over several
// descriptors' matches (MD2dR, MD3dR, MD3dUR); fusion: a vote over estimates (MDv, MDv+).
enum class MeasureKind { kDescriptor, kCombination, kFusion };

inline constexpr int kFirstPluginMeasureId = 100;

using Descriptor2DFactory = std::function<std::shared_ptr<const Descriptor2D>(const EvalConfig&)>;
using Descriptor3DFactory = std::function<std::shared_ptr<const Descriptor3D>(const EvalConfig&)>;

struct MeasureInfo {
  int id = -1;
  std::string name;
  Modality modality = Modality::k2D;
  MeasureKind kind = MeasureKind::kDescriptor;
  bool builtin = true;
  // Where a plugin came from (path, sha256, function, ...), stored with the results.
  Json provenance = Json::object();
  Descriptor2DFactory make2d;                               // descriptors of modality 2D
  Descriptor3DFactory make3d;                               // descriptors of modality 3D
  std::shared_ptr<const VoteBehaviour> vote;                // votes (kind fusion) the evaluator runs as entries
  std::shared_ptr<const CombinationBehaviour> combination;  // combinations run as entries
  // A built-in's own options section and its defaults (features2d.sift, ...), or null.
  std::shared_ptr<const OptionsSection> options;
};

// Every registered measure, in id order.
std::vector<MeasureInfo> RegisteredMeasures();
// nullptr if unknown. By name: exact first, then ignoring case ("sift", "mdv+").
const MeasureInfo* FindMeasure(int id);
const MeasureInfo* FindMeasure(const std::string& name);

// Adds a descriptor measure and returns its id. Throws mdreg::Error for a bad or taken name.
// Registering a name again with the same provenance returns the existing id and replaces the
// factory (a re-imported Python module); evaluators made before keep the old one.
// id: -1 for the next free id (>= 100), or a given id >= 100 (a batch worker registers each plugin
// with the id the client assigned, whatever it registered before); taken by another measure: error.
int RegisterDescriptor2D(const std::string& name, Descriptor2DFactory factory, Json provenance, int id = -1);
int RegisterDescriptor3D(const std::string& name, Descriptor3DFactory factory, Json provenance, int id = -1);

// Loads a shared library that defines MDREG_DESCRIPTOR_PLUGIN, checks its interface version and
// registers what it adds. Returns the new ids. Throws mdreg::Error naming the file: not loadable,
// no registration function, another interface version, a bad or taken name, crashed or timed out
// while loading. The library is loaded in worker processes (mdreg-plugin-worker), never in this
// one: a Compute that crashes, exits or hangs fails its own call (eval/PLUGINS.md).
std::vector<int> LoadDescriptorPlugin(const std::string& path);

// Adds a descriptor measure computed by worker processes started with `command` (argv), which
// speak eval/src/plugin_host/protocol.hpp and serve this one descriptor (the Python plugins of a
// batch). Workers start at the first call. As RegisterDescriptor2D/3D otherwise.
int RegisterIsolatedDescriptor(const std::string& name, Modality modality, std::vector<std::string> command,
                               Json provenance, int id = -1);

// For a SIGTERM/SIGINT handler (async-signal-safe): plugin calls in progress end within 50 ms,
// their workers killed, and later calls fail at once, for the rest of the process.
void InterruptPluginCalls() noexcept;
// How many plugin calls the interruption ended or refused: a sample during which this grew is
// incomplete.
std::uint64_t InterruptedPluginCalls();

// Every measure added at run time, as stored with the results: [{id, name, modality, provenance}].
Json PluginProvenance();

}  // namespace mdreg
