#pragma once
// The OpenVDB this build uses (defined in tsdf_mapper.cpp, an includer of openvdb/).
#include <string>

namespace mabdi {
std::string openVdbVersion();
}  // namespace mabdi
