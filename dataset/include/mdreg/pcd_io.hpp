// Organized PCD I/O through PCL. Reads ascii, binary and binary_compressed files with x y z and
// rgb or rgba fields (other fields, such as label, are ignored); writes XYZRGBA.
#pragma once
#include <string>

#include "mdreg/frame.hpp"

namespace mdreg {

enum class PcdFormat { kBinaryCompressed, kBinary, kAscii };

// Throws mdreg::Error naming the file: missing, unreadable, corrupt or truncated, not organized,
// no x y z fields, no valid point. The intrinsics are not in a PCD: they are set to `intrinsics`.
Frame LoadPcd(const std::string& path, const Intrinsics& intrinsics = {});

// Writes to a temporary name in the same directory, fsyncs and renames into place.
void SavePcd(const Frame& frame, const std::string& path,
             PcdFormat format = PcdFormat::kBinaryCompressed);

PcdFormat ParsePcdFormat(const std::string& name);  // "binary_compressed" | "binary" | "ascii"

}  // namespace mdreg
