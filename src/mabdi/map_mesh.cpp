// MABDI's map, its OpenMesh side: surfaces appended to the global mesh M (a face OpenMesh cannot
// link non-manifoldly on its own vertex copies), the status flags removal needs, and the amortised
// garbage collection that keeps the ray-cast side's handles valid. The ray-cast side:
// map_rays.cpp; what changes both (add, move, remove): map_update.cpp and map_remove.cpp.
#include <OpenMesh/Core/System/omstream.hh>

#include "mabdi/map_update.hpp"

namespace mabdi {

namespace {
// Appends S's vertices and faces to M; a face OpenMesh cannot link non-manifoldly is added on its
// own copies of its vertices, listed in `fallbacks` (face index, the copies).
struct Fallback {
  std::uint32_t face;
  OmMesh::VertexHandle copies[3];
};
std::size_t appendFaces(OmMesh& M, const TriangleMesh& S, std::vector<OmMesh::FaceHandle>* faces,
                        std::vector<OmMesh::VertexHandle>& vh, std::vector<Fallback>* fallbacks) {
  if (faces) faces->clear();
  vh.resize(S.vertices_W.size());
  if (S.empty()) return 0;
  // OpenMesh prints every refused add_face; the fallback below handles them, so keep it quiet.
  static const bool quiet = [] {
    omerr().disable();
    return true;
  }();
  (void)quiet;
  for (std::size_t i = 0; i < S.vertices_W.size(); ++i) {
    const Vec3f& v = S.vertices_W[i];
    vh[i] = M.add_vertex(OmMesh::Point(v.x(), v.y(), v.z()));
  }
  std::size_t added = 0;
  for (std::size_t fi = 0; fi < S.triangles.size(); ++fi) {
    const auto& t = S.triangles[fi];
    auto f = M.add_face(vh[t[0]], vh[t[1]], vh[t[2]]);
    if (!f.is_valid()) {
      // Non-manifold configuration for OpenMesh: give this face its own vertices.
      Fallback fb;
      fb.face = static_cast<std::uint32_t>(fi);
      for (int k = 0; k < 3; ++k) fb.copies[k] = M.add_vertex(M.point(vh[t[k]]));
      f = M.add_face(fb.copies[0], fb.copies[1], fb.copies[2]);
      if (fallbacks) fallbacks->push_back(fb);
    }
    added += f.is_valid() ? 1 : 0;
    if (faces) faces->push_back(f);
  }
  return added;
}
}  // namespace

std::size_t appendSurface(OmMesh& M, const TriangleMesh& S, std::vector<OmMesh::FaceHandle>* faces) {
  std::vector<OmMesh::VertexHandle> vh;
  return appendFaces(M, S, faces, vh, nullptr);
}

std::size_t appendSurfaceMirrored(OmMesh& M, TriangleMesh& S, std::vector<OmMesh::FaceHandle>& faces,
                                  std::vector<OmMesh::VertexHandle>& verts, std::vector<std::uint32_t>& copy_of) {
  std::vector<Fallback> fallbacks;
  const std::size_t added = appendFaces(M, S, &faces, verts, &fallbacks);
  copy_of.clear();
  for (const Fallback& fb : fallbacks)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t original = S.triangles[fb.face][k];
      copy_of.push_back(original);
      S.triangles[fb.face][k] = static_cast<std::uint32_t>(S.vertices_W.size());
      S.vertices_W.push_back(S.vertices_W[original]);
      verts.push_back(fb.copies[k]);
    }
  return added;
}

void MeshMap::requestStatus() {
  if (mesh_.has_face_status()) return;
  // Deleting faces needs status flags on faces, edges and vertices (OpenMesh's delete_face and
  // garbage_collection; halfedges need none). They are added at the first removal: until then
  // every append would carry them for nothing.
  mesh_.request_face_status();
  mesh_.request_edge_status();
  mesh_.request_vertex_status();
}

void MeshMap::collectGarbageIfDue() {
  if (deleted_faces_ == 0 || static_cast<double>(deleted_faces_) < params_.gc_fraction * mesh_.n_faces()) return;
  // Amortised: the handles the patches hold are updated in place.
  std::vector<OmMesh::VertexHandle*> vh;
  std::vector<OmMesh::HalfedgeHandle*> hh;
  std::vector<OmMesh::FaceHandle*> fh;
  for (auto& pf : patch_faces_)
    for (auto& f : pf)
      if (f.is_valid()) fh.push_back(&f);  // removed faces keep their invalid handle
  for (auto& ov : obj_verts_)
    for (auto& v : ov)
      if (v.is_valid()) vh.push_back(&v);  // deleted vertices become invalid
  mesh_.garbage_collection(vh, hh, fh, true, true, true);
  deleted_faces_ = deleted_vertices_ = 0;
}

}  // namespace mabdi
