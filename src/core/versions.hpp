#pragma once
// The versions of the libraries this folder holds (core/mesh.cpp: OpenMesh, core/png_io.cpp:
// libpng), for `mabdi-bench --version`.
#include <string>

namespace mabdi {
std::string openMeshVersion();
std::string libpngVersion();
}  // namespace mabdi
