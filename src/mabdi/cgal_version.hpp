#pragma once
// The CGAL this build uses (defined in triangulate_sampled.cpp, the only includer of CGAL).
#include <string>

namespace mabdi {
std::string cgalVersion();
}  // namespace mabdi
