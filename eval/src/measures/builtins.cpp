// The built-in measures, one line each: ids and names as in the 2014 report's tables (0..10),
// plus MDv+ (11). A built-in descriptor, combination or vote is its own file
// (eval/src/measures/NAME.cpp, built by the directory's glob) and its lines here: its functions'
// declarations and its entry.
#include "measures/builtin.hpp"
#include "measures/combination.hpp"
#include "measures/vote.hpp"

#include "eval_config.hpp"
#include "mdreg/error.hpp"

namespace mdreg::eval {

// The descriptor factories and the descriptors' options sections, each defined in its own file.
std::shared_ptr<const Descriptor2D> MakeSift(const EvalConfig& config);
std::shared_ptr<const Descriptor2D> MakeSurf(const EvalConfig& config);
std::shared_ptr<const Descriptor2D> MakeOrb(const EvalConfig& config);
std::shared_ptr<const Descriptor2D> MakeBrisk(const EvalConfig& config);
std::shared_ptr<const OptionsSection> SiftSection();
std::shared_ptr<const OptionsSection> SurfSection();
std::shared_ptr<const OptionsSection> OrbSection();
std::shared_ptr<const OptionsSection> BriskSection();
std::shared_ptr<const Descriptor3D> MakeFpfh(const EvalConfig& config);
std::shared_ptr<const OptionsSection> FpfhSection();
std::shared_ptr<const Descriptor3D> MakeShot352(const EvalConfig& config);
std::shared_ptr<const Descriptor3D> MakeShot1344(const EvalConfig& config);
// The 3D combinations and the votes, each defined in its own file.
std::vector<Correspondence> Md3dR(const Combination3DInput& input);
std::vector<Correspondence> Md3dUR(const Combination3DInput& input);
std::shared_ptr<const OptionsSection> Md3dURSection();
std::vector<PointPair2D> Md2dRPairs(const Combination2DInput& input);
Estimate Md2dRFit(const Combination2DInput& input, const Ransac2DOptions& options);
Estimate MdvVote(const VoteInput& input);
std::shared_ptr<const OptionsSection> MdvSection();
std::shared_ptr<const OptionsSection> MdvPlusOptionsSection();
Estimate MdvPlusVote(const VoteInput& input);
VoteState MdvPlusPrepareModel(const VoteModelInput& input);
VoteState MdvPlusPreparePair(const VotePairInput& input);
Model2D MdvPlusRefitModel2D(const EvalConfig& config);
bool MdvPlusWantsEvidence(const EvalConfig& config);

namespace {

MeasureInfo Entry(int id, const char* name, Modality modality, MeasureKind kind) {
  MeasureInfo m;
  m.id = id;
  m.name = name;
  m.modality = modality;
  m.kind = kind;
  return m;
}
MeasureInfo Descriptor2DEntry(int id, const char* name, Descriptor2DFactory make,
                              std::shared_ptr<const OptionsSection> options) {
  MeasureInfo m = Entry(id, name, Modality::k2D, MeasureKind::kDescriptor);
  m.make2d = std::move(make);
  m.options = std::move(options);
  return m;
}
MeasureInfo Descriptor3DEntry(int id, const char* name, Descriptor3DFactory make,
                              std::shared_ptr<const OptionsSection> options = nullptr) {
  MeasureInfo m = Entry(id, name, Modality::k3D, MeasureKind::kDescriptor);
  m.make3d = std::move(make);
  m.options = std::move(options);
  return m;
}
MeasureInfo Combination3DEntry(int id, const char* name, std::vector<int> inputs, Combine3DFn combine,
                               std::shared_ptr<const OptionsSection> options = nullptr) {
  MeasureInfo m = Entry(id, name, Modality::k3D, MeasureKind::kCombination);
  m.options = std::move(options);
  m.combination = std::make_shared<const CombinationBehaviour>(
      CombinationBehaviour{std::move(inputs), std::move(combine), nullptr, nullptr});
  return m;
}
MeasureInfo Combination2DEntry(int id, const char* name, std::vector<int> inputs, Pairs2DFn pairs, Fit2DFn fit) {
  if (!pairs || !fit) throw Error(std::string("combination ") + name + ": needs both its point pairs and its fit");
  MeasureInfo m = Entry(id, name, Modality::k2D, MeasureKind::kCombination);
  m.combination = std::make_shared<const CombinationBehaviour>(
      CombinationBehaviour{std::move(inputs), nullptr, std::move(pairs), std::move(fit)});
  return m;
}
MeasureInfo VoteEntry(int id, const char* name, VoteFn vote, std::shared_ptr<const OptionsSection> options,
                      VoteHooks hooks = {}) {
  MeasureInfo m = Entry(id, name, Modality::kFused, MeasureKind::kFusion);
  m.vote = std::make_shared<const VoteBehaviour>(VoteBehaviour{std::move(vote), std::move(hooks)});
  m.options = std::move(options);
  return m;
}

}  // namespace

const std::vector<MeasureInfo>& BuiltinMeasures() {
  static const std::vector<MeasureInfo> table = {
      Descriptor2DEntry(kSift, "SIFT", MakeSift, SiftSection()),
      Descriptor2DEntry(kSurf, "SURF", MakeSurf, SurfSection()),
      Descriptor2DEntry(kOrb, "ORB", MakeOrb, OrbSection()),
      Descriptor2DEntry(kBrisk, "BRISK", MakeBrisk, BriskSection()),
      Descriptor3DEntry(kFpfh, "FPFH", MakeFpfh, FpfhSection()),
      Descriptor3DEntry(kShot352, "SHOT352", MakeShot352),
      Descriptor3DEntry(kShot1344, "SHOT1344", MakeShot1344),
      Combination2DEntry(kMd2dR, "MD2dR", {kSift, kSurf, kOrb, kBrisk}, Md2dRPairs, Md2dRFit),
      Combination3DEntry(kMd3dR, "MD3dR", {kFpfh, kShot352, kShot1344}, Md3dR),
      Combination3DEntry(kMd3dUR, "MD3dUR", {kFpfh, kShot352, kShot1344}, Md3dUR, Md3dURSection()),
      VoteEntry(kMdv, "MDv", MdvVote, MdvSection()),
      VoteEntry(kMdvPlus, "MDv+", MdvPlusVote, MdvPlusOptionsSection(),
                VoteHooks{MdvPlusPrepareModel, MdvPlusPreparePair, MdvPlusRefitModel2D, MdvPlusWantsEvidence,
                          /*default_pose=*/true}),
  };
  return table;
}

namespace {

EvalConfig ConfigWith(const Features2DOptions& f2d) {
  EvalConfig config;
  config.impl().features2d = f2d;
  return config;
}

}  // namespace

Features2D ComputeFeatures2D(int measure_id, const cv::Mat& rgb, const cv::Mat& mask,
                             const Features2DOptions& options) {
  const MeasureInfo* m = FindMeasure(measure_id);
  if (!m || !m->builtin || !m->make2d)
    throw Error("ComputeFeatures2D: measure id " + std::to_string(measure_id) +
                " is not a built-in 2D descriptor (SIFT 0, SURF 1, ORB 2, BRISK 3)");
  return ComputeFeatures2D(*m->make2d(ConfigWith(options)), rgb, mask, options);
}

Descriptor3DSlot Slot3D(const MeasureInfo& info, const EvalConfig& config) {
  if (!info.make3d) throw Error("measure " + info.name + " is not a 3D descriptor");
  return {info.id, info.name, info.make3d(config)};
}

std::shared_ptr<const Prepared3D> Prepare3D(const Frame& frame, const Features3DOptions& options,
                                            const Derived3D& derived, const std::vector<int>& measure_ids) {
  std::vector<Descriptor3DSlot> slots;
  EvalConfig config;  // the defaults, with these 3D options (the FPFH radius follows their profile)
  config.impl().features3d = options;
  for (int id : measure_ids) {
    const MeasureInfo* m = FindMeasure(id);
    if (!m || !m->builtin || !m->make3d)
      throw Error("Prepare3D: measure id " + std::to_string(id) +
                  " is not a built-in 3D descriptor (FPFH 4, SHOT352 5, SHOT1344 6)");
    slots.push_back(Slot3D(*m, config));
  }
  return Prepare3D(frame, options, derived, slots);
}

}  // namespace mdreg::eval
