#pragma once
// Shared by the fuzz targets: every reader of outside data takes a path, so each input is written
// to a file in a folder of this process, then read. The oracle: bad input may only raise
// mabdi::Error (IoError, ConfigError) with a message; any other exception escapes and aborts
// (a finding), as do crashes, leaks and undefined behaviour under the sanitizers.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

namespace mabdi::fuzz {

inline const std::filesystem::path& workDir() {
  static const std::filesystem::path dir = [] {
    const auto d = std::filesystem::temp_directory_path() / ("mabdi_fuzz_" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

inline std::string writeInput(const std::string& name, const std::uint8_t* data, std::size_t size) {
  const std::string path = (workDir() / name).string();
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path;
}

}  // namespace mabdi::fuzz
