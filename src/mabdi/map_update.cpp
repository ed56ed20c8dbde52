// Step 4 of a MABDI frame, the map update: surfaces added to the OpenMesh map and to its Embree
// patches, vertices moved, patches merged, garbage collected. Removal is in map_remove.cpp.
#include "mabdi/map_update.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <OpenMesh/Core/System/omstream.hh>
#include <algorithm>
#include <cmath>

#include "mabdi/expected_depth.hpp"
#include "sensor/noise.hpp"

namespace mabdi {

std::vector<SurfacePatch> splitByImageTiles(const TriangleMesh& S, const std::vector<std::uint32_t>& tri_pixel,
                                            int width_px, int tile_px) {
  std::vector<SurfacePatch> out;
  if (S.empty()) return out;
  const int tiles_x = (width_px + tile_px - 1) / tile_px;
  std::vector<int> patch_of_tile;
  // Per vertex of S, its copies so far: (patch, local index), at most one per patch. Triangles come
  // in raster order, so a vertex on a tile border is used by a patch again after another one.
  struct Copies {
    int patch[4] = {-1, -1, -1, -1};
    std::uint32_t local[4] = {0, 0, 0, 0};
  };
  std::vector<Copies> copies(S.vertices_W.size());
  for (std::size_t f = 0; f < S.triangles.size(); ++f) {
    const std::uint32_t p = tri_pixel[f];
    const int tile = static_cast<int>((p / width_px) / tile_px) * tiles_x + static_cast<int>((p % width_px) / tile_px);
    if (tile >= static_cast<int>(patch_of_tile.size())) patch_of_tile.resize(tile + 1, -1);
    if (patch_of_tile[tile] < 0) {
      patch_of_tile[tile] = static_cast<int>(out.size());
      out.emplace_back();
    }
    const int pi = patch_of_tile[tile];
    SurfacePatch& patch = out[pi];
    std::array<std::uint32_t, 3> t{};
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t v = S.triangles[f][k];
      Copies& c = copies[v];
      int slot = 0;
      while (slot < 4 && c.patch[slot] != pi && c.patch[slot] >= 0) ++slot;
      if (slot < 4 && c.patch[slot] == pi) {
        t[k] = c.local[slot];
        continue;
      }
      // A new copy in this patch (a fifth patch, which pixel tiles never give, just copies again).
      const auto l = static_cast<std::uint32_t>(patch.mesh.vertices_W.size());
      patch.mesh.vertices_W.push_back(S.vertices_W[v]);
      patch.source_vertex.push_back(v);
      if (slot < 4) {
        c.patch[slot] = pi;
        c.local[slot] = l;
      }
      t[k] = l;
    }
    patch.mesh.triangles.push_back(t);
    patch.source_face.push_back(static_cast<std::uint32_t>(f));
  }
  return out;
}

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

namespace {
template <class T>
void setAt(std::vector<T>& v, std::size_t i, T value) {
  if (v.size() <= i) v.resize(i + 1);
  v[i] = std::move(value);
}
}  // namespace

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
      setAt(patch_faces_, id, std::move(pf));
      if (params_.evidence) {
        // New faces are provisional, with the measurement that made them as their first support.
        FaceEvidence fresh;
        fresh.support = 1;
        setAt(patch_evidence_, id, std::vector<FaceEvidence>(patch.source_face.size(), fresh));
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
    setAt(obj_verts_, id, std::move(ov));
    setAt(siblings_, id, std::move(sib));
    setAt(obj_direct_, id, std::uint8_t{1});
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

bool MeshMap::mergeIfDue(bool allowed) {
  if (!allowed || recent_tris_ == 0) return false;
  const bool by_ratio = params_.merge_ratio > 0 &&
                        static_cast<double>(recent_tris_) > params_.merge_ratio * static_cast<double>(merged_tris_);
  const bool by_count = params_.max_patches > 0 && rays_->numLiveObjects() > params_.max_patches;
  if (!by_ratio && !by_count) return false;
  // Every live object's vertices and remaining triangles (removed ones are left out) into one
  // mesh, with its faces' handles and its vertices' in the same order.
  TriangleMesh all;
  std::vector<OmMesh::FaceHandle> handles;
  std::vector<FaceEvidence> evidence;
  std::vector<OmMesh::VertexHandle> verts;
  std::vector<std::uint32_t> merged;
  // With vertex state, every map vertex enters once (border vertices had a copy in each patch):
  // merged_index[vertex] + 1, 0 while not yet entered.
  std::vector<std::uint32_t> merged_index(params_.vertex_state ? mesh_.n_vertices() : 0, 0);
  std::vector<std::uint32_t> remap;
  for (std::uint32_t obj = 0; obj < rays_->numObjects(); ++obj) {
    const RayScene::MeshView mv = rays_->meshView(obj);
    if (mv.num_triangles == 0) continue;
    merged.push_back(obj);
    remap.resize(mv.num_vertices);
    for (std::size_t v = 0; v < mv.num_vertices; ++v) {
      if (params_.vertex_state) {
        const OmMesh::VertexHandle vh = obj_verts_[obj][v];
        if (vh.is_valid() && merged_index[vh.idx()]) {
          remap[v] = merged_index[vh.idx()] - 1;
          continue;
        }
        if (vh.is_valid()) merged_index[vh.idx()] = static_cast<std::uint32_t>(all.vertices_W.size()) + 1;
        verts.push_back(vh);
      }
      remap[v] = static_cast<std::uint32_t>(all.vertices_W.size());
      all.vertices_W.emplace_back(mv.vertices_xyz[3 * v], mv.vertices_xyz[3 * v + 1], mv.vertices_xyz[3 * v + 2]);
    }
    for (std::size_t prim = 0; prim < mv.num_triangles; ++prim) {
      if (params_.removable) {
        const OmMesh::FaceHandle fh = prim < patch_faces_[obj].size() ? patch_faces_[obj][prim] : OmMesh::FaceHandle();
        if (!fh.is_valid()) continue;
        handles.push_back(fh);
        if (params_.evidence) evidence.push_back(patch_evidence_[obj][prim]);
      }
      const std::uint32_t* t = mv.triangles + 3 * prim;
      all.triangles.push_back({remap[t[0]], remap[t[1]], remap[t[2]]});
    }
  }
  for (std::uint32_t obj : merged) {
    rays_->clearObject(obj);
    if (params_.removable) patch_faces_[obj].clear();
    if (params_.evidence) std::vector<FaceEvidence>().swap(patch_evidence_[obj]);
    if (params_.vertex_state) {
      obj_verts_[obj].clear();
      siblings_[obj].clear();
    }
  }
  const std::uint32_t id = rays_->addMesh(all);
  if (params_.removable) setAt(patch_faces_, id, std::move(handles));
  if (params_.evidence) setAt(patch_evidence_, id, std::move(evidence));
  if (params_.vertex_state) {
    // Each vertex once now.
    for (std::size_t l = 0; l < verts.size(); ++l) {
      if (!verts[l].is_valid()) continue;
      VertexLink& st = link(verts[l]);
      st.home = id;
      st.home_local = static_cast<std::uint32_t>(l);
    }
    setAt(obj_verts_, id, std::move(verts));
    setAt(siblings_, id, std::vector<std::uint32_t>());
    setAt(obj_direct_, id, std::uint8_t{1});
  }
  rays_->commit();
  merged_tris_ = all.numFaces();
  recent_tris_ = 0;
  ++merges_;
  return true;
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
