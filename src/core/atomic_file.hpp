#pragma once
// Atomic file writes: every result file goes to "<path>.tmp" first and is renamed into place, so
// that a file that exists is complete, and a failed write leaves the old file as it was.
#include <functional>
#include <ostream>
#include <string>

namespace mabdi {

/// Fills "<path>.tmp" through `fill`, flushes and checks the stream, then renames it onto `path`.
/// On any failure (open, write, flush, rename) the temporary is removed, the old `path` is left
/// untouched, and IoError names the file and the reason.
void writeFileAtomic(const std::string& path, const std::function<void(std::ostream&)>& fill, bool binary = false);

/// Renames a finished temporary onto `path`; IoError (and the temporary removed) on failure.
void renameIntoPlace(const std::string& tmp, const std::string& path);

}  // namespace mabdi
