// Organized PCD I/O through PCL. Reads ascii, binary and binary_compressed files with x y z and
// rgb or rgba fields (other fields, such as label, are ignored); writes XYZRGBA.
#pragma once
#include <cstddef>
#include <string>

#include "mdreg/frame.hpp"

namespace mdreg {

enum class PcdFormat { kBinaryCompressed, kBinary, kAscii };

// The largest point data a PCD may claim (points x bytes per point), checked before anything is
// read: a 4096 x 4096 frame of x y z rgb is 256 MiB.
inline constexpr std::size_t kMaxPcdDataBytes = std::size_t(1) << 30;

// Throws mdreg::Error naming the file: missing, unreadable, corrupt or truncated, not organized,
// no x y z fields, no valid point. The header's claimed sizes are checked against the file's size
// and the maximum frame (kMaxFrameWidth x kMaxFrameHeight, frame.hpp) before anything is
// allocated; ascii values are parsed whole (an error names the file, line, point and field). The
// header is read as PCL's reader reads it, and refused where PCL would read it otherwise (a line
// that is not a comment or a key, keys repeated or out of order, keys in the data). x, y and z are
// F 4, rgb F 4 or U 4, rgba U 4, each COUNT 1 and named once.
// The intrinsics are not in a PCD: they are set to `intrinsics`.
Frame LoadPcd(const std::string& path, const Intrinsics& intrinsics = {});

// Encodes the file in memory and writes it with WriteFileChecked to a temporary name beside the
// target (links followed), then fsyncs and renames it into place: a full disk is an error in every
// format, and the previous file stays.
void SavePcd(const Frame& frame, const std::string& path, PcdFormat format = PcdFormat::kBinaryCompressed);

PcdFormat ParsePcdFormat(const std::string& name);  // "binary_compressed" | "binary" | "ascii"

}  // namespace mdreg
