// Step 4 of a MABDI frame, removal from the map: the faces that measurements show to be gone (rays
// that pass through them to a surface behind, free space in front of a measurement), deleted from
// the OpenMesh map and hidden or removed in its Embree patches.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "mabdi/expected_depth.hpp"
#include "mabdi/map_update.hpp"
#include "sensor/noise.hpp"

namespace mabdi {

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

}  // namespace mabdi
