// The subcommands of mdreg-dataset: parse, call the library (mdreg/commands.hpp), print. Each
// throws mdreg::Error on bad input; main() turns that into a message and a non-zero exit.
#pragma once
#include <atomic>
#include <optional>
#include <string>
#include <vector>

#include "mdreg/catalogue.hpp"
#include "mdreg/commands.hpp"
#include "mdreg/frame.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/synth.hpp"
#include "mdreg/tum.hpp"
#include "mdreg/view.hpp"

namespace mdreg {

extern std::atomic<bool> g_interrupted;  // set by SIGINT/SIGTERM; long loops stop after the current item
bool ProgressLineOpen();                 // a progress line was left without its newline

struct IngestArgs {
  std::string catalogue, scene, a, b, meta, capture_dir;
  IngestOptions options;
};
int RunIngest(const IngestArgs& args);

struct RotateArgs {
  std::string catalogue, scene;
  RotateOptions options;
  bool quiet = false;
};
int RunRotate(const RotateArgs& args);

int RunPairSamples(const std::string& catalogue, const std::string& scene, const PairSamplesOptions& options);

struct ViewArgs {
  std::string catalogue, scene;
  ViewOptions options;
  bool quiet = false;
};
int RunView(const ViewArgs& args);

template <>
struct FieldList<SynthOptions> {
  template <class Self, class Visitor>
  static void Visit(Self& s, Visitor&& v) {
    v("width", s.width);
    v("height", s.height);
    v("min_depth_m", s.min_depth_m);
    v("max_depth_m", s.max_depth_m);
    v("boxes", s.boxes);
    v("invalid_fraction", s.invalid_fraction);
    v("random_seed", s.random_seed);
  }
};

struct SynthArgs {
  std::string out;
  SynthOptions synth;
  KinectNoiseOptions noise;
};
int RunSynth(const SynthArgs& args);

int RunImportTum(const TumImportOptions& options, bool quiet);

int RunInfo(const std::string& catalogue, bool json);
int RunVerify(const std::string& catalogue, bool quiet);
int RunExport(const std::string& catalogue, const std::string& sample, const std::string& out);

}  // namespace mdreg
