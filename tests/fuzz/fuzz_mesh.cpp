// Fuzz target: readMeshFile on a PLY, OBJ, STL or OFF file (MABDI_FUZZ_EXT picks the extension,
// and so OpenMesh's reader).
#include "core/errors.hpp"
#include "core/mesh.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = mabdi::fuzz::writeInput(std::string("input") + MABDI_FUZZ_EXT, data, size);
  try {
    const mabdi::TriangleMesh m = mabdi::readMeshFile(path);
    for (const auto& t : m.triangles)
      for (auto v : t)
        if (v >= m.vertices_W.size()) __builtin_trap();  // a mesh read must index its own vertices
  } catch (const mabdi::Error&) {
  }
  return 0;
}
