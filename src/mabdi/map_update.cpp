// Step 4 of a MABDI frame: the map update (OpenMesh plus the Embree patches: add, remove, hide).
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

float MeshMap::effectiveDepth(const Frame& frame, std::size_t px, bool miss_is_free_space) {
  const float z = frame.depth.depth_m[px];
  if (isValidDepth(z) || !miss_is_free_space) return z;
  return static_cast<float>(frame.K.max_depth_m);
}

std::vector<std::vector<std::uint8_t>> MeshMap::facesToRemove(const Frame& frame, const AdaptiveClassification& ac,
                                                              const std::vector<std::uint32_t>& objs,
                                                              const std::vector<std::vector<Hit>>& hit,
                                                              const PixelMask& remembered, bool inside_region_too,
                                                              const RemovalParams& p) const {
  const int W = frame.K.width_px, H = frame.K.height_px;
  const double zn = frame.K.min_depth_m, zf = frame.K.max_depth_m, t = p.classify_zbuf;
  const Isometry3d T_C_W = frame.T_W_C.inverse();
  std::vector<std::vector<std::uint8_t>> gone_of(objs.size());
  // In parallel over the patches hit: reads only.
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, objs.size(), 1), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t j = rg.begin(); j < rg.end(); ++j) {
      const std::uint32_t obj = objs[j];
      const auto& faces = patch_faces_[obj];  // per primitive; invalid once removed
      const RayScene::MeshView mv = rays_->meshView(obj);
      auto& gone = gone_of[j];
      gone.assign(faces.size(), 0);
      for (const Hit& h : hit[obj]) gone[h.prim] = std::max<std::uint8_t>(gone[h.prim], h.confirmed ? 2 : 1);
      if (!inside_region_too) continue;
      // Inside the D_r region and in front of the measured depth: stale as well.
      for (std::size_t prim = 0; prim < faces.size() && prim < mv.num_triangles; ++prim) {
        if (gone[prim] || !faces[prim].is_valid()) continue;
        Vec3d c = Vec3d::Zero();
        for (int k = 0; k < 3; ++k) {
          const float* v = mv.vertices_xyz + 3 * static_cast<std::size_t>(mv.triangles[3 * prim + k]);
          c += Vec3d(v[0], v[1], v[2]) / 3.0;
        }
        const Vec3d c_C = T_C_W * c;
        if (c_C.z() <= 1e-6) continue;
        const int col = static_cast<int>(std::floor(frame.K.fx * c_C.x() / c_C.z() + frame.K.cx + 0.5));
        const int row = static_cast<int>(std::floor(frame.K.fy * c_C.y() / c_C.z() + frame.K.cy + 0.5));
        if (col < 0 || row < 0 || col >= W || row >= H) continue;
        const std::size_t px = static_cast<std::size_t>(row) * W + col;
        const float z = effectiveDepth(frame, px, p.miss_is_free_space);
        if (ac.set[px] == PixelSet::kRemoved && isValidDepth(z) &&
            zbufferFromMetric(c_C.z(), zn, zf) < zbufferFromMetric(z, zn, zf) - t)
          gone[prim] = remembered.empty() || !remembered[px] ? 2 : 1;
      }
    }
  });
  return gone_of;
}

std::pair<std::size_t, std::size_t> MeshMap::deleteFaces(std::uint32_t obj, const std::vector<std::uint8_t>& gone) {
  auto& faces = patch_faces_[obj];
  const RayScene::MeshView mv = rays_->meshView(obj);
  std::size_t removed = 0, confirmed = 0;
  std::vector<std::uint32_t> hide;
  for (std::size_t prim = 0; prim < faces.size(); ++prim) {
    if (!gone[prim] || !faces[prim].is_valid()) continue;
    confirmed += gone[prim] == 2;
    const OmMesh::FaceHandle fh = faces[prim];
    OmMesh::VertexHandle vs[3];
    int k = 0;
    for (const auto vh : mesh_.fv_range(fh))
      if (k < 3) vs[k++] = vh;
    mesh_.delete_face(fh, true);
    ++removed;
    ++deleted_faces_;
    for (int m = 0; m < k; ++m)
      if (mesh_.status(vs[m]).deleted() && !mesh_.status(vs[m]).tagged()) {
        mesh_.status(vs[m]).set_tagged(true);  // counted once
        ++deleted_vertices_;
      }
    faces[prim] = OmMesh::FaceHandle();
    hide.push_back(static_cast<std::uint32_t>(prim));
  }
  if (hide.empty()) return {0, 0};
  // Removed triangles are hidden from the rays at once (no rebuild); a patch is rebuilt over its
  // remaining triangles only once half of it is hidden (amortised), never the whole map.
  rays_->hideTriangles(obj, hide);
  if (2 * rays_->numHidden(obj) > mv.num_triangles) {
    TriangleMesh rebuilt;
    std::vector<OmMesh::FaceHandle> kept;
    std::vector<FaceEvidence> kept_evidence;
    std::vector<OmMesh::VertexHandle> kept_verts;  // vertex state: the rebuilt patch's vertices
    for (std::size_t prim = 0; prim < faces.size() && prim < mv.num_triangles; ++prim) {
      if (!faces[prim].is_valid()) continue;
      kept.push_back(faces[prim]);
      if (params_.evidence) kept_evidence.push_back(patch_evidence_[obj][prim]);
      const auto base = static_cast<std::uint32_t>(rebuilt.vertices_W.size());
      for (int m = 0; m < 3; ++m) {
        const std::uint32_t l = mv.triangles[3 * prim + m];
        const float* v = mv.vertices_xyz + 3 * static_cast<std::size_t>(l);
        rebuilt.vertices_W.emplace_back(v[0], v[1], v[2]);
        if (params_.vertex_state) kept_verts.push_back(obj_verts_[obj][l]);
      }
      rebuilt.triangles.push_back({base, base + 1, base + 2});
    }
    rays_->replaceMesh(obj, rebuilt);
    ++rebuilds_;
    faces = std::move(kept);
    if (params_.evidence) patch_evidence_[obj] = std::move(kept_evidence);
    if (params_.vertex_state) {
      obj_verts_[obj] = std::move(kept_verts);
      obj_direct_[obj] = 0;  // a vertex per triangle corner now: scanned
    }
  }
  return {removed, confirmed};
}

std::vector<std::uint32_t> MeshMap::reclassifyRecast(const Frame& frame, AdaptiveClassification& ac, RayHits& E,
                                                      const std::vector<std::uint32_t>& dr, const RayScene::PixelHits& again,
                                                      const RemovalParams& p) const {
  const double zn = frame.K.min_depth_m, zf = frame.K.max_depth_m, t = p.classify_zbuf;
  std::vector<std::uint32_t> still;  // behind another stale layer: the next pass removes it
  for (std::size_t j = 0; j < dr.size(); ++j) {
    const std::uint32_t i = dr[j];
    const float e = again.depth_m[j], z = effectiveDepth(frame, i, p.miss_is_free_space);
    E.depth.depth_m[i] = e;
    E.object_id[i] = again.object_id[j];
    E.prim_id[i] = again.prim_id[j];
    const bool measured = isValidDepth(frame.depth.depth_m[i]);
    auto becomeNovel = [&](PixelSet v) {  // the corners' input and the counts follow
      ac.set[i] = v;
      ac.novel_zbuf[i] = detail::zbufferFloat(z, zn, zf);
      (v == PixelSet::kUnseen ? ac.unseen : ac.new_object) += 1;
    };
    if (!isValidDepth(e)) {
      // Nothing known up to the end of the band: novel (D_u or D_n alike), or free space.
      if (measured)
        becomeNovel(PixelSet::kUnseen);
      else
        ac.set[i] = PixelSet::kInvalid;
      continue;
    }
    const double ch = zbufferFromMetric(e, zn, zf) - zbufferFromMetric(z, zn, zf);
    if (ch < -t) {
      still.push_back(i);
    } else if (!measured) {
      ac.set[i] = PixelSet::kInvalid;
    } else if (ch > t) {
      becomeNovel(PixelSet::kNew);
    } else {
      ac.set[i] = PixelSet::kSupporting;
    }
  }
  return still;
}

std::size_t MeshMap::removeHitFaces(const Frame& frame, AdaptiveClassification& ac, RayHits& E, const PixelMask& remembered,
                                    bool have_ids, const RemovalParams& p, int frame_index) {
  const std::size_t n_px = ac.set.size();
  const double zn = frame.K.min_depth_m, zf = frame.K.max_depth_m;
  const double t = p.classify_zbuf;
  requestStatus();
  // The D_r pixels in raster order; the later passes re-cast only these.
  std::vector<std::uint32_t> dr;
  for (std::size_t i = 0; i < n_px; ++i)
    if (ac.set[i] == PixelSet::kRemoved) dr.push_back(static_cast<std::uint32_t>(i));
  // The end of a D_r ray: its band, or the free-space limit for a pixel without a measurement.
  const detail::BandEnd band(zn, zf, t);
  const float free_end = detail::freeSpaceEndMetric(zn, zf, t);
  auto rayEnds = [&](const std::vector<std::uint32_t>& pixels) {
    std::vector<float> t_far(pixels.size());
    for (std::size_t j = 0; j < pixels.size(); ++j) {
      const float z = frame.depth.depth_m[pixels[j]];
      t_far[j] = isValidDepth(z) ? band(z) : free_end;
    }
    return t_far;
  };
  if (!have_ids) {
    // The expected image was rendered without ids: cast the D_r rays once more (the same rays,
    // bit for bit, so the same hits) for the triangles they hit.
    if (E.object_id.size() != n_px) {
      E.object_id.resize(n_px);
      E.prim_id.resize(n_px);
    }
    RayScene::PixelHits hits;
    rays_->castPixels(frame.K, frame.T_W_C, dr, {}, rayEnds(dr), hits);
    for (std::size_t j = 0; j < dr.size(); ++j) {
      E.depth.depth_m[dr[j]] = hits.depth_m[j];
      E.object_id[dr[j]] = hits.object_id[j];
      E.prim_id[dr[j]] = hits.prim_id[j];
    }
  }
  std::size_t removed = 0;
  // A few passes: each removes what the D_r rays hit now (and, in the first, every triangle of the
  // patches they hit that lies inside the D_r region, in front of the measurement), then casts
  // those rays again, so stale layers behind the first one (the far side of a vanished object) go
  // too.
  for (int pass = 0; pass < 4 && !dr.empty(); ++pass) {
    // Per patch: the primitives the D_r rays hit, and whether the pixel was blob-confirmed.
    std::vector<std::vector<Hit>> hit(patch_faces_.size());
    std::vector<std::uint32_t> objs;  // the patches hit
    for (std::uint32_t i : dr) {
      const std::uint32_t obj = E.object_id[i], prim = E.prim_id[i];
      if (obj >= hit.size() || prim >= patch_faces_[obj].size()) continue;
      if (hit[obj].empty()) objs.push_back(obj);
      hit[obj].push_back({prim, remembered.empty() || !remembered[i]});
    }
    const auto gone_of = facesToRemove(frame, ac, objs, hit, remembered, pass == 0, p);
    std::size_t removed_pass = 0;
    for (std::size_t j = 0; j < objs.size(); ++j) {
      const auto [n_removed, n_confirmed] = deleteFaces(objs[j], gone_of[j]);
      removed_pass += n_removed;
      // A real removal takes a blob's worth of faces from a patch; silhouette noise takes a few.
      if (n_confirmed >= static_cast<std::size_t>(p.min_blob_px)) {
        if (removed_at_.size() <= objs[j]) removed_at_.resize(objs[j] + 1, -1);
        removed_at_[objs[j]] = frame_index;
      }
    }
    removed += removed_pass;
    if (removed_pass == 0) break;
    rays_->commit();  // only rebuilt patches need it
    // Cast the D_r rays again against the updated map, to the end of their band (a surface beyond
    // it, or none, leaves the pixel novel all the same), and classify them anew.
    RayScene::PixelHits again;
    rays_->castPixels(frame.K, frame.T_W_C, dr, {}, rayEnds(dr), again);
    dr = reclassifyRecast(frame, ac, E, dr, again, p);
  }
  // Pixels still behind a stale layer after the last pass wait for the next frame.
  for (std::uint32_t i : dr)
    ac.set[i] = isValidDepth(frame.depth.depth_m[i]) ? PixelSet::kSupporting : PixelSet::kInvalid;
  return removed;
}

std::size_t MeshMap::removeMarked(const std::vector<std::vector<std::uint8_t>>& gone) {
  std::size_t removed = 0;
  for (std::size_t obj = 0; obj < gone.size() && obj < patch_faces_.size(); ++obj) {
    if (gone[obj].empty()) continue;
    requestStatus();
    removed += deleteFaces(static_cast<std::uint32_t>(obj), gone[obj]).first;
  }
  if (removed > 0) rays_->commit();
  return removed;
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

std::size_t MeshMap::removeFreeSpaceFaces(const Frame& frame, const RemovalParams& p, int frame_index) {
  const int W = frame.K.width_px, H = frame.K.height_px;
  const double zn = frame.K.min_depth_m, zf = frame.K.max_depth_m, t = p.classify_zbuf;
  const Eigen::Matrix4f T_C_W = frame.T_W_C.inverse().matrix().cast<float>();
  const float fx = static_cast<float>(frame.K.fx), fy = static_cast<float>(frame.K.fy);
  const float cx = static_cast<float>(frame.K.cx), cy = static_cast<float>(frame.K.cy);
  // In free space: in front of the camera, inside the image, and in front of the measurement there.
  auto freeVertex = [&](const float* v) {
    const Eigen::Vector4f c = T_C_W * Eigen::Vector4f(v[0], v[1], v[2], 1.0f);
    if (!(c.z() > zn * 0.5f)) return false;
    const int col = static_cast<int>(std::floor(fx * c.x() / c.z() + cx + 0.5f));
    const int row = static_cast<int>(std::floor(fy * c.y() / c.z() + cy + 0.5f));
    if (col < 0 || row < 0 || col >= W || row >= H) return false;
    const float z = effectiveDepth(frame, static_cast<std::size_t>(row) * W + col, p.miss_is_free_space);
    return isValidDepth(z) && zbufferFromMetric(c.z(), zn, zf) < zbufferFromMetric(z, zn, zf) - t;
  };
  const std::size_t n_obj = patch_faces_.size();
  std::vector<std::vector<std::uint8_t>> gone_of(n_obj);
  std::vector<std::uint8_t> any(n_obj, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n_obj, 1), [&](const tbb::blocked_range<std::size_t>& rg) {
    std::vector<std::uint8_t> free_v;  // per vertex of the patch: once, not once per face
    for (std::size_t obj = rg.begin(); obj < rg.end(); ++obj) {
      const auto& faces = patch_faces_[obj];
      if (faces.empty()) continue;
      const RayScene::MeshView mv = rays_->meshView(static_cast<std::uint32_t>(obj));
      free_v.resize(mv.num_vertices);
      bool some = false;
      for (std::size_t v = 0; v < mv.num_vertices; ++v) some |= (free_v[v] = freeVertex(mv.vertices_xyz + 3 * v)) != 0;
      if (!some) continue;
      for (std::size_t prim = 0; prim < faces.size() && prim < mv.num_triangles; ++prim) {
        const std::uint32_t* tri = mv.triangles + 3 * prim;
        if (!free_v[tri[0]] || !free_v[tri[1]] || !free_v[tri[2]] || !faces[prim].is_valid()) continue;
        if (gone_of[obj].empty()) gone_of[obj].assign(faces.size(), 0);
        gone_of[obj][prim] = 2;
        any[obj] = 1;
      }
    }
  });
  std::size_t removed = 0;
  if (std::find(any.begin(), any.end(), std::uint8_t{1}) != any.end()) requestStatus();
  for (std::size_t obj = 0; obj < n_obj; ++obj) {
    if (!any[obj]) continue;
    const auto [n_removed, n_confirmed] = deleteFaces(static_cast<std::uint32_t>(obj), gone_of[obj]);
    removed += n_removed;
    if (n_confirmed >= static_cast<std::size_t>(p.min_blob_px)) {
      if (removed_at_.size() <= obj) removed_at_.resize(obj + 1, -1);
      removed_at_[obj] = frame_index;
    }
  }
  if (removed > 0) rays_->commit();
  return removed;
}

std::vector<std::uint8_t> MeshMap::rememberedPatches(int frame_index, int memory_frames) const {
  std::vector<std::uint8_t> remembered;
  if (memory_frames <= 0) return remembered;
  for (std::size_t o = 0; o < removed_at_.size(); ++o) {
    if (removed_at_[o] < 0 || frame_index - removed_at_[o] > memory_frames) continue;
    if (remembered.empty()) remembered.assign(removed_at_.size(), 0);
    remembered[o] = 1;
  }
  return remembered;  // empty: none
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
