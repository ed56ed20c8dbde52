#include "core/atomic_file.hpp"

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>

#include <unistd.h>

#include "core/errors.hpp"

namespace mabdi {

void renameIntoPlace(const std::string& tmp, const std::string& path) {
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    throw IoError(path + ": cannot rename into place: " + ec.message());
  }
}

std::string temporaryPath(const std::string& path) { return path + "." + std::to_string(getpid()) + ".tmp"; }

void writeFileAtomic(const std::string& path, const std::function<void(std::ostream&)>& fill, bool binary) {
  const std::string tmp = temporaryPath(path);
  auto fail = [&](const std::string& why) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    throw IoError(path + ": " + why);
  };
  {
    std::ofstream out(tmp, binary ? std::ios::binary | std::ios::trunc : std::ios::trunc);
    if (!out) fail("cannot be written (" + tmp + ": " + std::strerror(errno) + ")");
    try {
      fill(out);
    } catch (...) {
      out.close();
      std::error_code ignored;
      std::filesystem::remove(tmp, ignored);
      throw;
    }
    out.flush();
    if (!out) fail("write failed (" + tmp + ": " + std::strerror(errno) + ")");
    out.close();
    if (out.fail()) fail("write failed on close (" + tmp + ")");
  }
  renameIntoPlace(tmp, path);
}

bool pathExists(const std::filesystem::path& p) noexcept {
  std::error_code ec;
  return std::filesystem::exists(p, ec) && !ec;
}

bool isDirectory(const std::filesystem::path& p) noexcept {
  std::error_code ec;
  return std::filesystem::is_directory(p, ec) && !ec;
}

void requireRegularFile(const std::string& path, const std::string& noun, const std::string& expected) {
  std::error_code ec;
  const std::filesystem::file_status st = std::filesystem::status(path, ec);
  if (st.type() == std::filesystem::file_type::not_found) throw IoError(path + ": " + noun + " not found");
  if (ec) throw IoError(path + ": cannot be examined (" + ec.message() + "; expected " + expected + ")");
  if (st.type() != std::filesystem::file_type::regular) throw IoError(path + ": not a regular file (expected " + expected + ")");
}

}  // namespace mabdi
