// PNG with libpng (see png.hpp for why not OpenCV). libpng reports errors by longjmp: the
// functions that call it (Decode, Encode) create no object with a destructor after their setjmp,
// and everything they fill was allocated by their callers before.
#include "png.hpp"

#include <png.h>
#include <zlib.h>  // Z_RLE

#include <csetjmp>
#include <cstdio>
#include <cstring>

#include "mdreg/error.hpp"

namespace mdreg {
namespace {

constexpr std::size_t kMessageBytes = 256;

void OnError(png_structp png, png_const_charp message) {
  std::snprintf(static_cast<char*>(png_get_error_ptr(png)), kMessageBytes, "%s", message);
  png_longjmp(png, 1);
}
void OnWarning(png_structp, png_const_charp) {}  // ancillary-chunk trouble: the pixels are still read

struct Source {
  const unsigned char* data;
  std::size_t size, at;
};
void ReadBytes(png_structp png, png_bytep out, png_size_t n) {
  Source* s = static_cast<Source*>(png_get_io_ptr(png));
  if (n > s->size - s->at) png_error(png, "the file ends inside the image data (truncated)");
  std::memcpy(out, s->data + s->at, n);
  s->at += n;
}

bool HostIsLittleEndian() {
  const std::uint16_t one = 1;
  unsigned char first = 0;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

// Decodes into rows[0..height) (each width * channels * bytes); false with `message` set on error.
bool Decode(const std::string& bytes, bool gray16, png_uint_32 width, png_uint_32 height, png_bytep* rows,
            char* message) {
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, message, OnError, OnWarning);
  if (!png) {
    std::snprintf(message, kMessageBytes, "libpng cannot start (out of memory)");
    return false;
  }
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_read_struct(&png, nullptr, nullptr);
    std::snprintf(message, kMessageBytes, "libpng cannot start (out of memory)");
    return false;
  }
  Source source{reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(), 0};
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  png_set_read_fn(png, &source, ReadBytes);
  png_read_info(png, info);
  const int depth = png_get_bit_depth(png, info), type = png_get_color_type(png, info);
  if (png_get_image_width(png, info) != width || png_get_image_height(png, info) != height)
    png_error(png, "the image is not of the size its header was checked for");
  if (gray16) {
    if (depth != 16 || type != PNG_COLOR_TYPE_GRAY) png_error(png, "not a 16-bit grayscale image");
    if (HostIsLittleEndian()) png_set_swap(png);  // PNG stores 16-bit samples big-endian
  } else {
    if (depth != 8 || (type != PNG_COLOR_TYPE_RGB && type != PNG_COLOR_TYPE_RGB_ALPHA))
      png_error(png, "not an 8-bit RGB image");
    png_set_strip_alpha(png);
  }
  png_set_interlace_handling(png);
  png_read_update_info(png, info);
  if (png_get_rowbytes(png, info) != static_cast<png_size_t>(width) * (gray16 ? 2 : 3))
    png_error(png, "rows of an unexpected size after decoding");
  png_read_image(png, rows);
  png_read_end(png, nullptr);  // the rest of the file, CRCs included
  png_destroy_read_struct(&png, &info, nullptr);
  return true;
}

template <class Pixel>
std::vector<Pixel> DecodeAs(const std::string& bytes, int width, int height, int channels, const std::string& where,
                            const char* form) {
  if (width <= 0 || height <= 0) throw Error(where + ": PNG of no pixels, expected " + form);
  const std::size_t row = static_cast<std::size_t>(width) * channels;
  std::vector<Pixel> pixels(row * static_cast<std::size_t>(height));
  std::vector<png_bytep> rows(static_cast<std::size_t>(height));
  for (std::size_t v = 0; v < rows.size(); ++v) rows[v] = reinterpret_cast<png_bytep>(pixels.data() + v * row);
  char message[kMessageBytes] = {0};
  if (!Decode(bytes, sizeof(Pixel) == 2, static_cast<png_uint_32>(width), static_cast<png_uint_32>(height), rows.data(),
              message))
    throw Error(where + ": cannot be decoded (" + std::string(message) + "); expected " + form);
  return pixels;
}

}  // namespace

std::vector<std::uint16_t> DecodeGray16Png(const std::string& bytes, int width, int height, const std::string& where) {
  return DecodeAs<std::uint16_t>(bytes, width, height, 1, where, "a 16-bit grayscale PNG");
}
std::vector<std::uint8_t> DecodeRgb8Png(const std::string& bytes, int width, int height, const std::string& where) {
  return DecodeAs<std::uint8_t>(bytes, width, height, 3, where, "an 8-bit RGB PNG");
}

namespace {
void WriteBytes(png_structp png, png_bytep data, png_size_t n) {
  bool appended = true;
  try {
    static_cast<std::string*>(png_get_io_ptr(png))->append(reinterpret_cast<const char*>(data), n);
  } catch (...) {  // nothing may unwind through libpng's C frames
    appended = false;
  }
  if (!appended) png_error(png, "out of memory");
}
void Flush(png_structp) {}

bool Encode(const std::uint8_t* rgb, png_uint_32 width, png_uint_32 height, png_bytep* rows, std::string* out,
            char* message) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, message, OnError, OnWarning);
  if (!png) return false;
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_write_struct(&png, nullptr);
    return false;
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_set_write_fn(png, out, WriteBytes, Flush);
  png_set_IHDR(png, info, width, height, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_SUB);  // OpenCV's defaults: one filter,
  png_set_compression_level(png, 1);                          // fast deflate, run-length strategy
  png_set_compression_strategy(png, Z_RLE);
  png_write_info(png, info);
  for (png_uint_32 v = 0; v < height; ++v) rows[v] = const_cast<png_bytep>(rgb + std::size_t(v) * width * 3);
  png_write_image(png, rows);
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}
}  // namespace

std::string EncodeRgb8Png(const std::vector<std::uint8_t>& rgb, int width, int height) {
  if (width <= 0 || height <= 0) throw Error("PNG encoding: an image of no pixels");
  if (rgb.size() != static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * 3)
    throw Error("PNG encoding: " + std::to_string(rgb.size()) + " bytes for a " + std::to_string(width) + "x" +
                std::to_string(height) + " RGB image");
  std::string out;
  std::vector<png_bytep> rows(static_cast<std::size_t>(height));
  char message[kMessageBytes] = {0};
  if (!Encode(rgb.data(), static_cast<png_uint_32>(width), static_cast<png_uint_32>(height), rows.data(), &out,
              message))
    throw Error("PNG encoding failed (" + std::string(message[0] ? message : "libpng cannot start") + ")");
  return out;
}

}  // namespace mdreg
