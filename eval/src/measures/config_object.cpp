// The configuration object's life cycle. It lives in mdreg_measures, the library every evaluator
// component links, because descriptor factories take the configuration; reading, checking and
// printing it are the driver's (driver/config.cpp).
#include "eval_config.hpp"
#include "mdreg/error.hpp"
#include "measures/builtin.hpp"

namespace mdreg {

EvalConfig::EvalConfig() : impl_(std::make_unique<Impl>()) {}
EvalConfig::~EvalConfig() = default;
EvalConfig::EvalConfig(const EvalConfig& o) : impl_(std::make_unique<Impl>(*o.impl_)) {}
EvalConfig& EvalConfig::operator=(const EvalConfig& o) {
  *impl_ = *o.impl_;
  return *this;
}

MeasureSections::MeasureSections() {
  for (const MeasureInfo& m : eval::BuiltinMeasures())
    if (m.options) sections_.push_back(m.options->Clone());
}
MeasureSections::MeasureSections(const MeasureSections& o) {
  for (const auto& s : o.sections_) sections_.push_back(s->Clone());
}
MeasureSections& MeasureSections::operator=(const MeasureSections& o) {
  MeasureSections copy(o);
  sections_.swap(copy.sections_);
  return *this;
}
OptionsSection& MeasureSections::at(const std::string& key) {
  for (const auto& s : sections_)
    if (s->key() == key) return *s;
  throw Error("configuration: no measure declares the options section '" + key + "'");
}
const OptionsSection& MeasureSections::at(const std::string& key) const {
  return const_cast<MeasureSections*>(this)->at(key);
}
void ThrowSectionType(const std::string& key, const char* wanted) {
  throw Error("configuration: options section '" + key + "' is not of type " + wanted);
}

}  // namespace mdreg
