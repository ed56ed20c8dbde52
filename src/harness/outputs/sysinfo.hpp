#pragma once
#include <cstddef>
#include <string>

namespace mabdi {
std::size_t currentRssBytes();
std::size_t totalMemoryBytes();
std::string cpuModel();
/// The kernel's transparent huge page mode: "always", "madvise", "never" (or "unknown").
std::string transparentHugePages();
std::string compilerVersion();
/// `mabdi-bench --version`: the version, the commit and build type, the compiler, and the
/// libraries' versions (each from the folder that holds it).
std::string versionText();
}  // namespace mabdi
