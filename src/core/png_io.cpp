#include "core/png_io.hpp"
#include "core/versions.hpp"

#include <png.h>

#include <cstdio>
#include <filesystem>
#include <memory>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"

namespace mabdi {
namespace {

struct FileCloser {
  void operator()(std::FILE* f) const {
    if (f) std::fclose(f);
  }
};
using FilePtr = std::unique_ptr<std::FILE, FileCloser>;

// libpng reports through this instead of printing to stderr; the message goes into the IoError.
void pngError(png_structp png, png_const_charp msg) {
  auto* why = static_cast<std::string*>(png_get_error_ptr(png));
  if (why) *why = msg ? msg : "unknown error";
  png_longjmp(png, 1);
}
void pngWarning(png_structp, png_const_charp) {}

void writePng(const std::string& path, int w, int h, int bit_depth, int color_type, int channels,
              const std::uint8_t* data, std::size_t row_bytes) {
  const std::string tmp = temporaryPath(path);
  std::string why;  // set before any throw below: the temporary is then removed
  {
    FilePtr f(std::fopen(tmp.c_str(), "wb"));
    if (!f) throw IoError(path + ": cannot be written (" + tmp + ")");
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &why, pngError, pngWarning);
    png_infop info = png ? png_create_info_struct(png) : nullptr;
    if (!png || !info) {
      png_destroy_write_struct(&png, &info);
      why = "libpng initialisation failed";
    } else if (setjmp(png_jmpbuf(png))) {
      png_destroy_write_struct(&png, &info);
      why = "PNG encoding failed: " + why;
    } else {
      png_init_io(png, f.get());
      png_set_IHDR(png, info, w, h, bit_depth, color_type, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
                   PNG_FILTER_TYPE_DEFAULT);
      png_set_compression_level(png, 3);
      png_write_info(png, info);
      if (bit_depth == 16) png_set_swap(png);  // our buffer is little-endian host order
      for (int r = 0; r < h; ++r) png_write_row(png, const_cast<png_bytep>(data + static_cast<std::size_t>(r) * row_bytes));
      png_write_end(png, nullptr);
      png_destroy_write_struct(&png, &info);
      (void)channels;
      const bool write_error = std::ferror(f.get()) != 0;
      if (std::fclose(f.release()) != 0 || write_error) why = "write failed (" + tmp + ")";
    }
  }
  if (!why.empty()) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    throw IoError(path + ": " + why);
  }
  renameIntoPlace(tmp, path);
}

}  // namespace

void writePng16(const std::string& path, const Gray16Image& img) {
  writePng(path, img.width_px, img.height_px, 16, PNG_COLOR_TYPE_GRAY, 1,
           reinterpret_cast<const std::uint8_t*>(img.pixels.data()),
           static_cast<std::size_t>(img.width_px) * 2);
}

void writePngRgb8(const std::string& path, int width_px, int height_px,
                  const std::vector<std::uint8_t>& rgb) {
  writePng(path, width_px, height_px, 8, PNG_COLOR_TYPE_RGB, 3, rgb.data(),
           static_cast<std::size_t>(width_px) * 3);
}

Gray16Image readPng16(const std::string& path) {
  requireRegularFile(path, "depth image", "a 16-bit PNG depth image");
  FilePtr f(std::fopen(path.c_str(), "rb"));
  if (!f) throw IoError(path + ": depth image cannot be read");
  unsigned char sig[8] = {0};
  if (std::fread(sig, 1, 8, f.get()) != 8 || png_sig_cmp(sig, 0, 8) != 0)
    throw IoError(path + ": not a PNG file (expected a 16-bit grey PNG depth image)");
  std::string error;  // libpng's own message, from pngError
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &error, pngError, pngWarning);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw IoError(path + ": libpng initialisation failed");
  }
  Gray16Image img;
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw IoError(path + ": corrupt PNG (" + (error.empty() ? std::string("unknown error") : error) +
                  "; expected a 16-bit grey PNG depth image)");
  }
  png_init_io(png, f.get());
  png_set_sig_bytes(png, 8);
  png_read_info(png, info);
  const int bit_depth = png_get_bit_depth(png, info);
  const int color_type = png_get_color_type(png, info);
  if (bit_depth != 16 || color_type != PNG_COLOR_TYPE_GRAY) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw IoError(path + ": PNG is " + std::to_string(bit_depth) + "-bit with colour type " +
                  std::to_string(color_type) +
                  "; expected a 16-bit single-channel (grey) PNG depth image");
  }
  img.width_px = static_cast<int>(png_get_image_width(png, info));
  img.height_px = static_cast<int>(png_get_image_height(png, info));
  img.pixels.resize(static_cast<std::size_t>(img.width_px) * img.height_px);
  png_set_swap(png);
  for (int r = 0; r < img.height_px; ++r)
    png_read_row(png, reinterpret_cast<png_bytep>(img.pixels.data() +
                                                  static_cast<std::size_t>(r) * img.width_px),
                 nullptr);
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  return img;
}

std::string libpngVersion() { return PNG_LIBPNG_VER_STRING; }
}  // namespace mabdi
