#pragma once
// The Embree this build uses (defined in ray_scene.cpp, an includer of embree3/).
#include <string>

namespace mabdi {
std::string embreeVersion();
}  // namespace mabdi
