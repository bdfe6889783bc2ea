// Names and modalities of the measures, as in the 2014 report's tables (ids 0..10) plus MDv+.
#include <cctype>
#include <string>

#include "estimate.hpp"
#include "mdreg/error.hpp"

namespace mdreg::eval {

namespace {
constexpr const char* kNames[kMeasureCount] = {"SIFT",   "SURF",     "ORB",   "BRISK",
                                               "FPFH",   "SHOT352",  "SHOT1344", "MD2dR",
                                               "MD3dR",  "MD3dUR",   "MDv",   "MDv+"};

bool SameIgnoringCase(const std::string& a, const char* b) {
  std::size_t i = 0;
  for (; i < a.size() && b[i] != '\0'; ++i) {
    if (std::tolower(static_cast<unsigned char>(a[i])) !=
        std::tolower(static_cast<unsigned char>(b[i])))
      return false;
  }
  return i == a.size() && b[i] == '\0';
}
}  // namespace

const char* MeasureName(int id) {
  return id >= 0 && id < kMeasureCount ? kNames[id] : "unknown";
}

// Exact names first; case-insensitive as a convenience for command lines ("sift", "mdv+").
int MeasureFromName(const std::string& name) {
  for (int id = 0; id < kMeasureCount; ++id) {
    if (name == kNames[id]) return id;
  }
  for (int id = 0; id < kMeasureCount; ++id) {
    if (SameIgnoringCase(name, kNames[id])) return id;
  }
  return -1;
}

Modality MeasureModality(int id) {
  switch (id) {
    case kSift: case kSurf: case kOrb: case kBrisk: case kMd2dR:
      return Modality::k2D;
    case kFpfh: case kShot352: case kShot1344: case kMd3dR: case kMd3dUR:
      return Modality::k3D;
    case kMdv: case kMdvPlus:
      return Modality::kFused;
    default:
      throw Error("measure id " + std::to_string(id) + " is out of range 0.." +
                  std::to_string(kMeasureCount - 1));
  }
}

}  // namespace mdreg::eval
