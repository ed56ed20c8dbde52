// Step 4 of a MABDI frame, the map update, where it changes both sides of the map at once: a
// surface added to OpenMesh and to its Embree patches with the links between them, vertices moved
// in both, the map's bytes. The OpenMesh side alone: map_mesh.cpp; the ray-cast side alone:
// map_rays.cpp; removal: map_remove.cpp.
#include "mabdi/map_update.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "mabdi/expected_depth.hpp"
#include "sensor/noise.hpp"

namespace mabdi {

MeshMap::MeshMap(const MeshMapParams& params) : params_(params) { clear(); }

MeshMap::~MeshMap() = default;

void MeshMap::clear() {
  mesh_ = OmMesh();
  if (params_.vertex_state) mesh_.add_property(vlink_);
  if (params_.quadrics) mesh_.add_property(vstate_);
  if (params_.filters) mesh_.add_property(vfilter_);
  // A removable map hides removed triangles from the rays instead of rebuilding their patches.
  rays_ = std::make_unique<RayScene>(RayScene::Layout::kInstanced, params_.quality, params_.removable);
  rays_->setCompact(params_.compact);
  rays_->commit();
  patch_faces_.clear();
  patch_evidence_.clear();
  obj_verts_.clear();
  siblings_.clear();
  obj_stamp_.clear();
  obj_direct_.clear();
  deleted_faces_ = deleted_vertices_ = 0;
  removed_at_.clear();
  merged_tris_ = recent_tris_ = merges_ = rebuilds_ = 0;
}


// Stays whole: one loop over the patches keeps OpenMesh's faces, the Embree patches and the vertex
// state in step (each patch's handles are written as it is added).
std::size_t MeshMap::add(const TriangleMesh& S_in, const std::vector<std::uint32_t>& tri_pixel, int width_px,
                         const std::vector<FirstObservation>* first) {
  if (S_in.empty()) return 0;
  std::vector<OmMesh::FaceHandle> handles;
  std::vector<OmMesh::VertexHandle> verts;
  std::vector<std::uint32_t> copy_of;
  const bool track = params_.removable;  // a removable map keeps each patch's face handles
  const bool vstate = params_.vertex_state;
  // With vertex state, S mirrors OpenMesh's vertices one to one (copies for faces it could not link).
  TriangleMesh S_mirrored;
  if (vstate) S_mirrored = S_in;
  const TriangleMesh& S = vstate ? S_mirrored : S_in;
  const std::size_t added = vstate ? appendSurfaceMirrored(mesh_, S_mirrored, handles, verts, copy_of)
                                   : appendSurface(mesh_, S_in, track ? &handles : nullptr);
  // Each patch is its own small Embree scene (a BVH over its triangles only) instanced in the
  // top-level scene: compact boxes keep rays from wading through overlapping surfaces.
  std::vector<std::uint32_t> home, home_local;  // per vertex of S: its first patch, and its index there
  if (vstate) {
    home.assign(S.vertices_W.size(), RayHits::kNoHit);
    home_local.assign(S.vertices_W.size(), 0);
  }
  for (SurfacePatch& patch : splitByImageTiles(S, tri_pixel, width_px, params_.patch_px)) {
    const std::uint32_t id = rays_->addMesh(patch.mesh);
    if (track) {
      std::vector<OmMesh::FaceHandle> pf;
      pf.reserve(patch.source_face.size());
      for (std::uint32_t f : patch.source_face) pf.push_back(handles[f]);
      detail::setAt(patch_faces_, id, std::move(pf));
      if (params_.evidence) {
        // New faces are provisional, with the measurement that made them as their first support.
        FaceEvidence fresh;
        fresh.support = 1;
        detail::setAt(patch_evidence_, id, std::vector<FaceEvidence>(patch.source_face.size(), fresh));
      }
    }
    if (!vstate) continue;
    std::vector<OmMesh::VertexHandle> ov;
    std::vector<std::uint32_t> sib;
    ov.reserve(patch.source_vertex.size());
    for (std::uint32_t v : patch.source_vertex) {
      ov.push_back(verts[v]);
      if (home[v] == RayHits::kNoHit) {
        home[v] = id;
        home_local[v] = static_cast<std::uint32_t>(ov.size() - 1);
      } else if (home[v] != id && std::find(sib.begin(), sib.end(), home[v]) == sib.end()) {
        sib.push_back(home[v]);  // a border vertex shared with an earlier patch
        siblings_[home[v]].push_back(id);
      }
    }
    detail::setAt(obj_verts_, id, std::move(ov));
    detail::setAt(siblings_, id, std::move(sib));
    detail::setAt(obj_direct_, id, std::uint8_t{1});
  }
  if (vstate) {
    const std::size_t n_orig = S_in.vertices_W.size();
    for (std::size_t v = 0; v < S.vertices_W.size(); ++v) {
      VertexLink& ln = link(verts[v]);
      ln = VertexLink{};
      ln.home = home[v];
      ln.home_local = home_local[v];
      const std::size_t src = v < n_orig ? v : copy_of[v - n_orig];
      const FirstObservation* fo_p = first && src < first->size() ? &(*first)[src] : nullptr;
      if (params_.filters) {
        VertexFilter& vf = filter(verts[v]);
        vf = VertexFilter{};
        if (fo_p) {
          vf.sigma0_m = fo_p->sigma_z_m;
          vf.var_m2 = fo_p->sigma_z_m * fo_p->sigma_z_m;
        }
      }
      if (!params_.quadrics) continue;
      VertexState& st = state(verts[v]);
      st = VertexState{};
      for (int k = 0; k < 3; ++k) st.x0[k] = S.vertices_W[v][k];
      if (!fo_p) continue;
      const FirstObservation& fo = *fo_p;
      st.sigma0_m = fo.sigma_z_m;
      // The first observation: the plane through the vertex with its normal. It adds to A only:
      // its anchor is x0 itself, so g stays 0 and the minimiser of the first quadric is x0.
      if (fo.weight > 0 && fo.n_W.squaredNorm() > 0) addPlaneMatrix(st.A, fo.n_W.cast<double>(), fo.sigma_n2, fo.weight);
    }
  }
  rays_->commit();
  recent_tris_ += S.numFaces();
  return added;
}

std::size_t MeshMap::bytes() const {
  std::size_t b = omMeshBytes(mesh_);
  for (const auto& pf : patch_faces_) b += pf.capacity() * sizeof(OmMesh::FaceHandle);
  for (const auto& pe : patch_evidence_) b += pe.capacity() * sizeof(FaceEvidence);
  if (!params_.vertex_state) return b;
  // OpenMesh cannot size a custom property.
  b += mesh_.n_vertices() * (sizeof(VertexLink) + (params_.quadrics ? sizeof(VertexState) : 0) +
                             (params_.filters ? sizeof(VertexFilter) : 0));
  for (const auto& ov : obj_verts_) b += ov.capacity() * sizeof(OmMesh::VertexHandle);
  for (const auto& s : siblings_) b += s.capacity() * sizeof(std::uint32_t);
  return b;
}

std::array<OmMesh::VertexHandle, 3> MeshMap::corners(std::uint32_t object_id, std::uint32_t prim,
                                                     const std::vector<RayScene::MeshView>& views) const {
  const std::array<OmMesh::VertexHandle, 3> none{OmMesh::VertexHandle(), OmMesh::VertexHandle(), OmMesh::VertexHandle()};
  if (object_id >= obj_verts_.size() || object_id >= views.size()) return none;
  const RayScene::MeshView& mv = views[object_id];
  const auto& ov = obj_verts_[object_id];
  if (prim >= mv.num_triangles) return none;
  const std::uint32_t* t = mv.triangles + 3 * static_cast<std::size_t>(prim);
  if (t[0] >= ov.size() || t[1] >= ov.size() || t[2] >= ov.size()) return none;
  return {ov[t[0]], ov[t[1]], ov[t[2]]};
}

std::size_t MeshMap::moveVertices(const std::vector<Move>& moves, int frame_index) {
  if (moves.empty()) return 0;
  // OpenMesh first; then every Embree copy. A vertex's home copy is written straight at its index
  // when the home object holds each vertex once; its siblings (recent patches sharing border
  // vertices) and rebuilt objects are scanned for moved vertices. A frame pays for its moves and
  // for refitting the objects they touch.
  if (obj_stamp_.size() < rays_->numObjects()) obj_stamp_.resize(rays_->numObjects(), -1);
  struct Write {
    std::uint32_t obj, local;
    Vec3f pos;
  };
  std::vector<Write> writes;
  std::vector<std::uint32_t> scan;  // objects whose copies are found by scanning
  auto visit = [&](std::uint32_t obj) {
    if (obj >= obj_stamp_.size() || obj_stamp_[obj] == frame_index) return;
    obj_stamp_[obj] = frame_index;
    scan.push_back(obj);
  };
  for (const Move& m : moves) {
    mesh_.set_point(m.vh, OmMesh::Point(m.to_W.x(), m.to_W.y(), m.to_W.z()));
    VertexLink& st = link(m.vh);
    st.moved = frame_index;
    if (params_.quadrics) {
      VertexState& q = state(m.vh);
      for (int k = 0; k < 3; ++k) q.offset[k] = m.to_W[k] - q.x0[k];
    }
    if (st.home < obj_direct_.size() && obj_direct_[st.home])
      writes.push_back({st.home, st.home_local, m.to_W});
    else
      visit(st.home);
    if (st.home < siblings_.size())
      for (std::uint32_t s : siblings_[st.home]) visit(s);
  }
  for (std::uint32_t obj : scan) {
    const auto& ov = obj_verts_[obj];
    for (std::size_t l = 0; l < ov.size(); ++l) {
      const OmMesh::VertexHandle vh = ov[l];
      if (vh.is_valid() && !isDeleted(vh) && link(vh).moved == frame_index)
        writes.push_back({obj, static_cast<std::uint32_t>(l), point(vh)});
    }
  }
  // One update per object (a stable sort keeps each object's writes in their order).
  std::stable_sort(writes.begin(), writes.end(), [](const Write& a, const Write& b) { return a.obj < b.obj; });
  std::size_t updated = 0;
  std::vector<std::uint32_t> local;
  std::vector<Vec3f> pos;
  for (std::size_t i = 0; i < writes.size();) {
    const std::uint32_t obj = writes[i].obj;
    local.clear();
    pos.clear();
    for (; i < writes.size() && writes[i].obj == obj; ++i) {
      local.push_back(writes[i].local);
      pos.push_back(writes[i].pos);
    }
    rays_->updateVertices(obj, local, pos);
    ++updated;
  }
  rays_->commit();
  return updated;
}

}  // namespace mabdi
