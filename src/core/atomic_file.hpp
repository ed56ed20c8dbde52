#pragma once
// Atomic file writes: every result file goes to a temporary of this process's own first and is renamed into place, so
// that a file that exists is complete, and a failed write leaves the old file as it was.
#include <filesystem>
#include <functional>
#include <ostream>
#include <string>

namespace mabdi {

/// The temporary a write of `path` goes through: "<path>.<pid>.tmp", this process's own, so that
/// two processes writing one file never share one (the last rename wins, whole).
std::string temporaryPath(const std::string& path);

/// Fills "<path>.<pid>.tmp" through `fill`, flushes and checks the stream, then renames it onto `path`.
/// On any failure (open, write, flush, rename) the temporary is removed, the old `path` is left
/// untouched, and IoError names the file and the reason.
void writeFileAtomic(const std::string& path, const std::function<void(std::ostream&)>& fill, bool binary = false);

/// Renames a finished temporary onto `path`; IoError (and the temporary removed) on failure.
void renameIntoPlace(const std::string& tmp, const std::string& path);

/// std::filesystem::exists that never throws: a path that cannot be examined (a name too long, a
/// component that is not a folder, no permission) counts as missing.
bool pathExists(const std::filesystem::path& p) noexcept;
/// std::filesystem::is_directory that never throws (false where the path cannot be examined).
bool isDirectory(const std::filesystem::path& p) noexcept;

/// Throws IoError unless `path` names a regular file: "<path>: <noun> not found", "<path>: not a
/// regular file (expected <expected>)" or "<path>: cannot be examined (<reason>; expected
/// <expected>)". Readers call it first: a device or a fifo could be read forever.
void requireRegularFile(const std::string& path, const std::string& noun, const std::string& expected);

}  // namespace mabdi
