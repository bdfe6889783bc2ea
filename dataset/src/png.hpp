// PNG decoding and encoding of the two forms mdreg-dataset meets, with libpng: a TUM/ETH3D depth
// image (16-bit grayscale) and a colour image (8-bit RGB, or RGBA whose alpha is dropped), and the
// RGB PNGs `export` writes. libpng directly, not OpenCV's imgcodecs (which decodes PNG with libpng
// too): Debian's imgcodecs loads 139 shared libraries (GDAL, GDCM, OpenEXR, ...), 0.09 s at every
// start of mdreg-dataset, a tenth of `info` on a 3000-scene catalogue.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace mdreg {

// The pixels of `bytes` (a whole PNG file, `where` naming it in errors), which must be `width` x
// `height` and of the form named: row-major, host byte order. Throws mdreg::Error naming `where`
// for anything else (another size or form, truncated or corrupt data, a bad CRC). The caller has
// checked the size against its limits: the pixels (2 bytes a depth pixel, 3 a colour one) are
// allocated before the data is decoded.
std::vector<std::uint16_t> DecodeGray16Png(const std::string& bytes, int width, int height, const std::string& where);
// R, G, B per pixel; an alpha channel is dropped, not composed (as OpenCV's IMREAD_COLOR).
std::vector<std::uint8_t> DecodeRgb8Png(const std::string& bytes, int width, int height, const std::string& where);

// An 8-bit RGB PNG of `rgb` (width * height * 3 bytes, row-major; another size is refused), with
// OpenCV's imencode defaults (the Sub filter, deflate level 1, run-length strategy); its bytes may
// still differ from imencode's, its pixels do not.
std::string EncodeRgb8Png(const std::vector<std::uint8_t>& rgb, int width, int height);

}  // namespace mdreg
