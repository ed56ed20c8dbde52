// Fuzz target: readPng16 (16-bit single-channel depth PNGs).
#include "core/errors.hpp"
#include "core/png_io.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = mabdi::fuzz::writeInput("input.png", data, size);
  try {
    const mabdi::Gray16Image img = mabdi::readPng16(path);
    if (img.pixels.size() != static_cast<std::size_t>(img.width_px) * img.height_px) __builtin_trap();
  } catch (const mabdi::Error&) {
  }
  return 0;
}
