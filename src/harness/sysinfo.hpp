#pragma once
#include <cstddef>
#include <string>

namespace mabdi {
std::size_t currentRssBytes();
std::size_t totalMemoryBytes();
std::string cpuModel();
std::string compilerVersion();
}  // namespace mabdi
