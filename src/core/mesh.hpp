#pragma once
// Mesh containers.
//   * TriangleMesh: plain indexed triangles, the currency between steps (triangulation output,
//     scene geometry, extracted maps).
//   * OmMesh: the OpenMesh half-edge mesh that the mesh mappers keep as their global map.
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/types.hpp"

namespace mabdi {

struct TriangleMesh {
  std::vector<Vec3f> vertices_W;
  std::vector<std::array<std::uint32_t, 3>> triangles;

  std::size_t numVertices() const { return vertices_W.size(); }
  std::size_t numFaces() const { return triangles.size(); }
  bool empty() const { return triangles.empty(); }
  void clear() {
    vertices_W.clear();
    triangles.clear();
  }
  /// Append another mesh (indices shifted).
  void append(const TriangleMesh& other);
  /// Apply a rigid-plus-scale transform to every vertex.
  void transform(const Eigen::Affine3d& T);
  Aabb bounds() const;
  double area() const;
  std::size_t bytes() const {
    return vertices_W.capacity() * sizeof(Vec3f) + triangles.capacity() * sizeof(triangles[0]);
  }
};

struct OmTraits : public OpenMesh::DefaultTraits {
  // Points only: no normals, colours or texture coordinates, so memory is connectivity + points.
  VertexAttributes(OpenMesh::Attributes::None);
  FaceAttributes(OpenMesh::Attributes::None);
  EdgeAttributes(OpenMesh::Attributes::None);
  HalfedgeAttributes(OpenMesh::Attributes::PrevHalfedge);
};
using OmMesh = OpenMesh::TriMesh_ArrayKernelT<OmTraits>;

/// Bytes held by an OpenMesh mesh: connectivity items plus every property's storage.
std::size_t omMeshBytes(const OmMesh& mesh);
TriangleMesh toTriangleMesh(const OmMesh& mesh);

/// Write binary little-endian PLY (float x,y,z; uchar-count int indices), atomically.
void writePlyBinary(const TriangleMesh& mesh, const std::string& path);
/// Read PLY, OBJ, STL or OFF through OpenMesh IO; throws IoError naming the file.
TriangleMesh readMeshFile(const std::string& path);

}  // namespace mabdi
