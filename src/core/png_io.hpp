#pragma once
// 16-bit grey depth PNGs (TUM RGB-D layout) and 8-bit RGB previews, through libpng.
#include <cstdint>
#include <string>
#include <vector>

namespace mabdi {

struct Gray16Image {
  int width_px = 0;
  int height_px = 0;
  std::vector<std::uint16_t> pixels;
};

/// Atomic write (temp file + rename).
void writePng16(const std::string& path, const Gray16Image& img);
/// Throws IoError naming the file unless it is a 16-bit single-channel PNG.
Gray16Image readPng16(const std::string& path);
void writePngRgb8(const std::string& path, int width_px, int height_px,
                  const std::vector<std::uint8_t>& rgb);

}  // namespace mabdi
