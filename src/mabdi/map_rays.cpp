// MABDI's map, its ray-cast side: a surface split into image-tile patches (each its own small BVH
// under the top-level scene), the patches merged into one BVH when due, and the patches a removal
// touched, remembered for a few frames. The OpenMesh side: map_mesh.cpp.
#include <algorithm>
#include <array>

#include "mabdi/map_update.hpp"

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
  if (params_.removable) detail::setAt(patch_faces_, id, std::move(handles));
  if (params_.evidence) detail::setAt(patch_evidence_, id, std::move(evidence));
  if (params_.vertex_state) {
    // Each vertex once now.
    for (std::size_t l = 0; l < verts.size(); ++l) {
      if (!verts[l].is_valid()) continue;
      VertexLink& st = link(verts[l]);
      st.home = id;
      st.home_local = static_cast<std::uint32_t>(l);
    }
    detail::setAt(obj_verts_, id, std::move(verts));
    detail::setAt(siblings_, id, std::vector<std::uint32_t>());
    detail::setAt(obj_direct_, id, std::uint8_t{1});
  }
  rays_->commit();
  merged_tris_ = all.numFaces();
  recent_tris_ = 0;
  ++merges_;
  return true;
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

}  // namespace mabdi
