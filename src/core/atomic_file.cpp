#include "core/atomic_file.hpp"

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>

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

void writeFileAtomic(const std::string& path, const std::function<void(std::ostream&)>& fill, bool binary) {
  const std::string tmp = path + ".tmp";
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

}  // namespace mabdi
