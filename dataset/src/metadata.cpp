#include "mdreg/metadata.hpp"

#include "mdreg/error.hpp"
#include "mdreg/files.hpp"

namespace mdreg {

Json LoadMeta(const std::string& path) {
  std::string text = ReadText(path);
  Json meta;
  try {
    meta = Json::parse(text);
  } catch (const std::exception& e) {
    throw Error(path + ": not valid JSON: " + e.what());
  }
  if (!meta.is_object()) throw Error(path + ": metadata must be a JSON object");
  if (meta.value("schema", std::string()) != kMetaSchema)
    throw Error(path + ": \"schema\" must be \"" + std::string(kMetaSchema) + "\"");
  if (!meta.contains("version") || !meta["version"].is_number_integer())
    throw Error(path + ": \"version\" is missing or not an integer");
  int version = meta["version"].get<int>();
  if (version < 1 || version > kMetaVersion)
    throw Error(path + ": metadata version " + std::to_string(version) + " is not supported (this mdreg reads up to " +
                std::to_string(kMetaVersion) + ")");
  if (meta.contains("intrinsics")) {
    try {
      IntrinsicsFromJson(meta["intrinsics"]).Check();
    } catch (const std::exception& e) {
      throw Error(path + ": \"intrinsics\": " + e.what());
    }
  }
  return meta;
}

void SaveMeta(const Json& meta, const std::string& path) {
  Json out = meta;
  if (!out.contains("schema")) out["schema"] = kMetaSchema;
  if (!out.contains("version")) out["version"] = kMetaVersion;
  AtomicWriteText(path, out.dump(2) + "\n");
}

Json IntrinsicsToJson(const Intrinsics& k) { return Json{{"fx", k.fx}, {"fy", k.fy}, {"cx", k.cx}, {"cy", k.cy}}; }

Intrinsics IntrinsicsFromJson(const Json& j) {
  if (!j.is_object()) throw Error("intrinsics must be an object with fx, fy, cx, cy");
  Intrinsics k;
  for (const char* f : {"fx", "fy", "cx", "cy"})
    if (!j.contains(f) || !j[f].is_number())
      throw Error(std::string("intrinsics field '") + f + "' is missing or not a number");
  k.fx = j["fx"].get<double>();
  k.fy = j["fy"].get<double>();
  k.cx = j["cx"].get<double>();
  k.cy = j["cy"].get<double>();
  k.Check();
  return k;
}

std::optional<Intrinsics> IntrinsicsFromMeta(const Json& meta) {
  if (!meta.is_object() || !meta.contains("intrinsics")) return std::nullopt;
  return IntrinsicsFromJson(meta["intrinsics"]);
}

}  // namespace mdreg
