// The versioned JSON metadata sidecar that travels with a PCD pair (capture/META.md).
#pragma once
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "mdreg/frame.hpp"

namespace mdreg {

inline constexpr const char* kMetaSchema = "mdreg.meta";
inline constexpr int kMetaVersion = 1;

using Json = nlohmann::json;

// Reads and validates a sidecar (schema name, version <= kMetaVersion); throws mdreg::Error
// naming the file and the problem.
Json LoadMeta(const std::string& path);
// Adds schema and version if missing and writes atomically.
void SaveMeta(const Json& meta, const std::string& path);

// meta["intrinsics"] = {"fx":..,"fy":..,"cx":..,"cy":..} (colour camera, depth registered to it).
std::optional<Intrinsics> IntrinsicsFromMeta(const Json& meta);
Json IntrinsicsToJson(const Intrinsics& intrinsics);
Intrinsics IntrinsicsFromJson(const Json& j);

}  // namespace mdreg
