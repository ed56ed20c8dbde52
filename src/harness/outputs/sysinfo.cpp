#include "harness/outputs/sysinfo.hpp"

#include <tbb/version.h>

#include <Eigen/Core>
#include <sstream>

#include "baselines/openvdb_version.hpp"
#include "core/json_util.hpp"
#include "core/versions.hpp"
#include "mabdi/cgal_version.hpp"
#include "mabdi_bench/plugin.h"
#include "sensor/embree_version.hpp"

#include <unistd.h>

#include <fstream>
#include <sstream>

namespace mabdi {

std::size_t currentRssBytes() {
  std::ifstream in("/proc/self/statm");
  std::size_t size = 0, resident = 0;
  in >> size >> resident;
  return resident * static_cast<std::size_t>(sysconf(_SC_PAGESIZE));
}

std::size_t totalMemoryBytes() {
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGESIZE);
  return pages > 0 && page > 0 ? static_cast<std::size_t>(pages) * static_cast<std::size_t>(page) : 0;
}

std::string cpuModel() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) {
      const auto c = line.find(':');
      if (c != std::string::npos) return line.substr(c + 2);
    }
  return "unknown";
}

std::string transparentHugePages() {
  std::ifstream in("/sys/kernel/mm/transparent_hugepage/enabled");
  std::string line;
  if (!std::getline(in, line)) return "unknown";
  const auto a = line.find('['), b = line.find(']');
  return a != std::string::npos && b != std::string::npos && b > a ? line.substr(a + 1, b - a - 1) : "unknown";
}

std::string compilerVersion() {
#if defined(__clang__)
  return std::string("clang ") + __clang_version__;
#elif defined(__GNUC__)
  return std::string("gcc ") + __VERSION__;
#else
  return "unknown";
#endif
}

std::string versionText() {
  std::ostringstream o;
  o << "mabdi-bench " << MABDI_VERSION << " (commit " << MABDI_GIT_SHA << ", " << MABDI_BUILD_TYPE << ")\n"
    << "  compiler       " << compilerVersion() << "\n"
    << "  Embree         " << embreeVersion() << "\n"
    << "  OpenVDB        " << openVdbVersion() << "\n"
    << "  OpenMesh       " << openMeshVersion() << "\n"
    << "  CGAL           " << cgalVersion() << "\n"
    << "  Eigen          " << EIGEN_WORLD_VERSION << "." << EIGEN_MAJOR_VERSION << "." << EIGEN_MINOR_VERSION << "\n"
    << "  oneTBB         " << TBB_VERSION_STRING << "\n"
    << "  nlohmann_json  " << NLOHMANN_JSON_VERSION_MAJOR << "." << NLOHMANN_JSON_VERSION_MINOR << "." << NLOHMANN_JSON_VERSION_PATCH << "\n"
    << "  libpng         " << libpngVersion() << "\n"
    << "  plugin ABI     " << MABDI_PLUGIN_ABI_VERSION << "\n";
  return o.str();
}

}  // namespace mabdi
