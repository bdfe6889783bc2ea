// The metrics inside eval: the public module (mdreg/metrics.hpp) under the names eval uses.
#pragma once
#include "mdreg/metrics.hpp"

namespace mdreg::eval {
using metrics::FractionBelow;
using metrics::FractionWithin;
using metrics::PointRmseM;
using metrics::RegistrationRecall;
using metrics::RotationErrorDeg;
using metrics::TranslationErrorM;
}  // namespace mdreg::eval
