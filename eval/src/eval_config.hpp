// The evaluator's configuration (EvalConfig::Impl): every component's options struct, the
// measures' own sections, and run-level settings. Descriptors, combinations and votes read their
// sections from it; reading, checking and printing it are the driver's (driver/config_internal.hpp,
// config.cpp). Field names are listed once, in each struct's VisitFields; values and defaults live
// in the structs.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <type_traits>
#include <typeinfo>
#include <variant>
#include <vector>

#include "features2d/features2d.hpp"
#include "features2d/pose2d.hpp"
#include "features3d/features3d.hpp"
#include "fusion/fusion.hpp"
#include "mdreg/eval.hpp"

namespace mdreg {

// default, or report: the 2014 run's fixed parameters (ApplyProfile).
enum class RunProfile { kDefault, kReport };
// The 2D model of MDv+'s 2D votes; same: ransac2d.model.
enum class PlusModel2D { kSame, kHomography, kSimilarity, kAffine };

}  // namespace mdreg

namespace mdreg::eval {
template <>
struct EnumNames<RunProfile> {
  static constexpr const char* kNames[] = {"default", "report"};
};
template <>
struct EnumNames<PlusModel2D> {
  static constexpr const char* kNames[] = {"same", "homography", "similarity", "affine"};
};
}  // namespace mdreg::eval

namespace mdreg {

inline constexpr double kMaxPluginTimeoutS = 86400;  // run.plugin_timeout_s: at most a day

struct RunOptions {
  RunProfile profile = RunProfile::kDefault;
  std::string measures = "all";   // comma list of names or ids, or "all"
  std::uint64_t random_seed = 1;  // base seed; each sample and measure derives its own
  // Measures whose estimates do not vote in MDv and MDv+ (comma list of names or ids; "" none).
  std::string fusion_exclude = "";
  // The time limit of one plugin Compute call (s); beyond it the worker is killed and that
  // measure's row fails (eval/PLUGINS.md). Starting a worker may take max(this, 60 s).
  double plugin_timeout_s = 300;
  void Check() const;
  template <class Self, class Visitor>  // each field once (eval/src/options.hpp)
  static void VisitFields(Self& s, Visitor&& v) {
    v("profile", s.profile);
    v("measures", s.measures);
    v("random_seed", s.random_seed);
    v("fusion_exclude", s.fusion_exclude);
    v("plugin_timeout_s", s.plugin_timeout_s);
  }
};

// std::uint64_t is std::size_t here (LP64), so one alternative serves both.
static_assert(std::is_same_v<std::uint64_t, std::size_t>);
// Every field type of the options structs; enums are named at this boundary only.
using FieldPtr =
    std::variant<int*, double*, float*, bool*, std::string*, std::size_t*, eval::Model2D*, eval::Method2D*,
                 eval::AngleReading*, eval::Pose2D*, eval::Profile3D*, eval::Keypoints3D*, RunProfile*, PlusModel2D*>;
struct Field {
  std::string key;  // section.field or section.sub.field
  FieldPtr ptr;
};

// The fields of one options struct under `prefix`; a nested options struct is a sub-section.
template <class T>
void AddFields(std::vector<Field>& out, const std::string& prefix, T& options) {
  T::VisitFields(options, [&](const char* name, auto& value) {
    using V = std::decay_t<decltype(value)>;
    if constexpr (eval::HasFields<V>::value)
      AddFields(out, prefix + name + ".", value);
    else
      out.push_back({prefix + name, FieldPtr(&value)});
  });
}

// A measure's own options section (SIFT's features2d.sift, ...): its struct is declared beside
// the measure, in the measure's file, and its registry entry carries the defaults
// (OptionsSection::Of); every EvalConfig holds a copy of each built-in entry's section under its
// key. T is an options struct with VisitFields and Check() (throwing mdreg::Error naming the field).
class OptionsSection {
 public:
  virtual ~OptionsSection() = default;
  virtual std::unique_ptr<OptionsSection> Clone() const = 0;
  virtual void AddFields(std::vector<Field>* out) = 0;
  virtual void Check() const = 0;
  const std::string& key() const { return key_; }
  template <class T>
  static std::shared_ptr<const OptionsSection> Of(std::string key, T defaults = {});
  // The section's struct; throws mdreg::Error if it holds another type.
  template <class T>
  const T& As() const;
  template <class T>
  T& As();

 protected:
  explicit OptionsSection(std::string key) : key_(std::move(key)) {}

 private:
  std::string key_;
};

template <class T>
class OptionsSectionOf final : public OptionsSection {
 public:
  OptionsSectionOf(std::string key, T value) : OptionsSection(std::move(key)), value(std::move(value)) {}
  std::unique_ptr<OptionsSection> Clone() const override { return std::make_unique<OptionsSectionOf>(*this); }
  void AddFields(std::vector<Field>* out) override { mdreg::AddFields(*out, key() + ".", value); }
  void Check() const override { value.Check(); }
  T value;
};

template <class T>
std::shared_ptr<const OptionsSection> OptionsSection::Of(std::string key, T defaults) {
  return std::make_shared<OptionsSectionOf<T>>(std::move(key), std::move(defaults));
}
void ThrowSectionType(const std::string& key, const char* wanted);  // config_object.cpp
template <class T>
const T& OptionsSection::As() const {
  const auto* s = dynamic_cast<const OptionsSectionOf<T>*>(this);
  if (!s) ThrowSectionType(key_, typeid(T).name());
  return s->value;
}
template <class T>
T& OptionsSection::As() {
  auto* s = dynamic_cast<OptionsSectionOf<T>*>(this);
  if (!s) ThrowSectionType(key_, typeid(T).name());
  return s->value;
}

// Every built-in measure's section, in id order, copied deeply with the configuration.
class MeasureSections {
 public:
  MeasureSections();  // the built-in entries' defaults (config_object.cpp)
  MeasureSections(const MeasureSections& o);
  MeasureSections& operator=(const MeasureSections& o);
  // Throws mdreg::Error for a key no built-in measure declares.
  OptionsSection& at(const std::string& key);
  const OptionsSection& at(const std::string& key) const;
  const std::vector<std::unique_ptr<OptionsSection>>& all() const { return sections_; }

 private:
  std::vector<std::unique_ptr<OptionsSection>> sections_;
};

struct EvalConfig::Impl {
  RunOptions run;
  eval::Features2DOptions features2d;  // what every 2D descriptor shares (the image mask)
  MeasureSections sections;            // the measures' own (features2d.sift, ..., vote, mdv_plus)
  eval::Match2DOptions match2d;
  eval::Ransac2DOptions ransac2d;
  eval::Pose2DOptions pose2d;
  eval::Features3DOptions features3d;
  eval::Match3DOptions match3d;
  eval::Ransac3DOptions ransac3d;
};

}  // namespace mdreg
