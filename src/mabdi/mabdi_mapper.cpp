#include "mabdi/mabdi_mapper.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>

#include "core/errors.hpp"
#include "core/timing.hpp"
#include "sensor/noise.hpp"

namespace mabdi {

void MabdiParams::validate() const {
  auto bad = [](const char* field, double v, const char* expected) {
    throw ConfigError("mabdi params", field, std::to_string(v), expected);
  };
  if (mode != "reference" && mode != "metric" && mode != "adaptive")
    throw ConfigError("mabdi params", "mode", "\"" + mode + "\"", "one of: reference, metric, adaptive");
  if (min_blob_px < 1) bad("min_blob_px", min_blob_px, "a blob size >= 1 pixel");
  if (removal_erode_px < 0 || removal_erode_px > 8) bad("removal_erode_px", removal_erode_px, "an integer in [0, 8]");
  if (removal_edge_guard_px < 0 || removal_edge_guard_px > 32)
    bad("removal_edge_guard_px", removal_edge_guard_px, "an integer in [0, 32]");
  if (removal_memory_frames < 0 || removal_memory_frames > 1000)
    bad("removal_memory_frames", removal_memory_frames, "a number of frames in [0, 1000]");
  if (!(gc_fraction > 0 && gc_fraction <= 1)) bad("gc_fraction", gc_fraction, "a fraction in (0, 1]");
  if (!(classify_zbuf > 0 && classify_zbuf < 1)) bad("classify_zbuf", classify_zbuf, "a z-buffer threshold in (0, 1)");
  if (!(discontinuity_zbuf > 0 && discontinuity_zbuf < 1))
    bad("discontinuity_zbuf", discontinuity_zbuf, "a z-buffer threshold in (0, 1)");
  if (!(far_plane_zbuf > 0 && far_plane_zbuf <= 1)) bad("far_plane_zbuf", far_plane_zbuf, "a z-buffer value in (0, 1]");
  if (!(classify_m > 0)) bad("classify_m", classify_m, "a positive threshold (m, or m per m^2 when scale_by_z2)");
  if (bvh_quality != "low" && bvh_quality != "medium" && bvh_quality != "high")
    throw ConfigError("mabdi params", "bvh_quality", "\"" + bvh_quality + "\"", "one of: low, medium, high");
  if (patch_px < 2 || patch_px > 4096) bad("patch_px", patch_px, "an image tile size in [2, 4096] pixels");
  if (!(discontinuity_m > 0)) bad("discontinuity_m", discontinuity_m, "a positive threshold (m, or m per m^2 when scale_by_z2)");
}

ClassifyParams MabdiParams::classifyParams() const {
  ClassifyParams c;
  c.mode = mode == "adaptive" ? "reference" : mode;
  c.classify_zbuf = classify_zbuf;
  c.discontinuity_zbuf = discontinuity_zbuf;
  c.far_plane_zbuf = far_plane_zbuf;
  c.classify_m = classify_m;
  c.discontinuity_m = discontinuity_m;
  c.scale_by_z2 = scale_by_z2;
  return c;
}

AdaptiveParams MabdiParams::adaptiveParams() const {
  AdaptiveParams a;
  a.classify_zbuf = classify_zbuf;
  a.min_blob_px = min_blob_px;
  a.removal_erode_px = removal_erode_px;
  a.removal_edge_guard_px = removal_edge_guard_px;
  a.miss_is_free_space = miss_is_free_space;
  return a;
}

MabdiMapper::MabdiMapper(const MabdiParams& params) : params_(params) {
  params_.validate();
  reset();
}

MabdiMapper::~MabdiMapper() = default;

void MabdiMapper::reset() {
  mesh_ = OmMesh();
  const auto quality = params_.bvh_quality == "high"     ? RayScene::BuildQuality::kHigh
                       : params_.bvh_quality == "medium" ? RayScene::BuildQuality::kMedium
                                                         : RayScene::BuildQuality::kLow;
  // Adaptive mode hides removed triangles from the rays instead of rebuilding their patches.
  map_rays_ = std::make_unique<RayScene>(RayScene::Layout::kInstanced, quality, params_.mode == "adaptive");
  map_rays_->commit();
  patch_faces_.clear();
  deleted_faces_ = deleted_vertices_ = 0;
  removed_at_.clear();
  frame_counter_ = 0;
}

std::size_t MabdiMapper::addSurface(const TriangleMesh& S, int width_px) {
  if (S.empty()) return 0;
  std::vector<OmMesh::FaceHandle> handles;
  const std::size_t added = appendSurface(mesh_, S, params_.mode == "adaptive" ? &handles : nullptr);
  // Each patch is its own small Embree scene (a BVH over its triangles only) instanced in the
  // top-level scene: compact boxes keep rays from wading through overlapping surfaces.
  // Only the adaptive mode removes faces, so only it keeps each patch's face handles.
  const bool track = params_.mode == "adaptive";
  for (SurfacePatch& patch : splitByImageTiles(S, tri_pixel_, width_px, params_.patch_px)) {
    const std::uint32_t id = map_rays_->addMesh(patch.mesh);
    if (!track) continue;
    if (patch_faces_.size() <= id) patch_faces_.resize(id + 1);
    auto& pf = patch_faces_[id];
    pf.reserve(patch.source_face.size());
    for (std::uint32_t f : patch.source_face) pf.push_back(handles[f]);
  }
  map_rays_->commit();
  return added;
}

float MabdiMapper::effectiveDepth(const Frame& frame, std::size_t px) const {
  const float z = frame.depth.depth_m[px];
  if (isValidDepth(z) || !params_.miss_is_free_space) return z;
  return static_cast<float>(frame.K.max_depth_m);
}

std::size_t MabdiMapper::removeHitFaces(const Frame& frame, AdaptiveClassification& ac, RayHits& E,
                                        const PixelMask& remembered, bool have_ids) {
  const std::size_t n_px = ac.set.size();
  const int W = frame.K.width_px, H = frame.K.height_px;
  const double zn = frame.K.min_depth_m, zf = frame.K.max_depth_m;
  const double t = params_.classify_zbuf;
  const Isometry3d T_C_W = frame.T_W_C.inverse();
  if (!mesh_.has_face_status()) {
    // Deleting faces needs status flags on faces, edges and vertices (OpenMesh's delete_face and
    // garbage_collection; halfedges need none). They are added at the first removal: until then
    // every append would carry them for nothing.
    mesh_.request_face_status();
    mesh_.request_edge_status();
    mesh_.request_vertex_status();
  }
  // The D_r pixels in raster order; the later passes re-cast only these.
  std::vector<std::uint32_t> dr;
  for (std::size_t i = 0; i < n_px; ++i)
    if (ac.set[i] == PixelSet::kRemoved) dr.push_back(static_cast<std::uint32_t>(i));
  // The end of a D_r ray: its band, or the free-space limit for a pixel without a measurement.
  auto rayEnds = [&](const std::vector<std::uint32_t>& pixels) {
    std::vector<float> t_far(pixels.size());
    for (std::size_t j = 0; j < pixels.size(); ++j) {
      const float z = frame.depth.depth_m[pixels[j]];
      t_far[j] = isValidDepth(z) ? detail::bandEndMetric(z, zn, zf, t) : detail::freeSpaceEndMetric(zn, zf, t);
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
    map_rays_->castPixels(frame.K, frame.T_W_C, dr, {}, rayEnds(dr), hits);
    for (std::size_t j = 0; j < dr.size(); ++j) {
      E.depth.depth_m[dr[j]] = hits.depth_m[j];
      E.object_id[dr[j]] = hits.object_id[j];
      E.prim_id[dr[j]] = hits.prim_id[j];
    }
  }
  std::size_t removed = 0;
  // A few passes: each removes what the D_r rays hit now (and every triangle of the patches they
  // hit that lies inside the D_r region, in front of the measurement), then casts those rays again,
  // so stale layers behind the first one (the far side of a vanished object) go too.
  for (int pass = 0; pass < 4 && !dr.empty(); ++pass) {
    // Per patch: the primitives the D_r rays hit, and whether the pixel was blob-confirmed.
    std::vector<std::vector<std::pair<std::uint32_t, bool>>> hit(patch_faces_.size());
    std::vector<std::uint32_t> objs;  // the patches hit
    for (std::uint32_t i : dr) {
      const std::uint32_t obj = E.object_id[i], prim = E.prim_id[i];
      if (obj >= hit.size() || prim >= patch_faces_[obj].size()) continue;
      if (hit[obj].empty()) objs.push_back(obj);
      hit[obj].emplace_back(prim, remembered.empty() || !remembered[i]);
    }
    // What goes, per patch (in parallel: reads only): 1 gone, 2 gone to a confirmed pixel.
    std::vector<std::vector<std::uint8_t>> gone_of(objs.size());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, objs.size(), 1), [&](const tbb::blocked_range<std::size_t>& rg) {
      for (std::size_t j = rg.begin(); j < rg.end(); ++j) {
        const std::uint32_t obj = objs[j];
        const auto& faces = patch_faces_[obj];  // per primitive; invalid once removed
        const RayScene::MeshView mv = map_rays_->meshView(obj);
        auto& gone = gone_of[j];
        gone.assign(faces.size(), 0);
        for (const auto& [prim, confirmed] : hit[obj]) gone[prim] = std::max<std::uint8_t>(gone[prim], confirmed ? 2 : 1);
        if (pass > 0) continue;
        // Inside the D_r region and in front of the measured depth: stale as well (tested once per
        // frame; the later passes follow the re-cast rays only).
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
          const float z = effectiveDepth(frame, px);
          if (ac.set[px] == PixelSet::kRemoved && isValidDepth(z) &&
              zbufferFromMetric(c_C.z(), zn, zf) < zbufferFromMetric(z, zn, zf) - t)
            gone[prim] = remembered.empty() || !remembered[px] ? 2 : 1;
        }
      }
    });
    std::size_t removed_pass = 0;
    for (std::size_t j = 0; j < objs.size(); ++j) {
      const std::uint32_t obj = objs[j];
      auto& faces = patch_faces_[obj];
      const auto& gone = gone_of[j];
      const RayScene::MeshView mv = map_rays_->meshView(obj);
      std::size_t confirmed_gone = 0;
      std::vector<std::uint32_t> hide;
      for (std::size_t prim = 0; prim < faces.size(); ++prim) {
        if (!gone[prim] || !faces[prim].is_valid()) continue;
        confirmed_gone += gone[prim] == 2;
        const OmMesh::FaceHandle fh = faces[prim];
        OmMesh::VertexHandle vs[3];
        int k = 0;
        for (const auto vh : mesh_.fv_range(fh))
          if (k < 3) vs[k++] = vh;
        mesh_.delete_face(fh, true);
        ++removed_pass;
        ++deleted_faces_;
        for (int m = 0; m < k; ++m)
          if (mesh_.status(vs[m]).deleted() && !mesh_.status(vs[m]).tagged()) {
            mesh_.status(vs[m]).set_tagged(true);  // counted once
            ++deleted_vertices_;
          }
        faces[prim] = OmMesh::FaceHandle();
        hide.push_back(static_cast<std::uint32_t>(prim));
      }
      if (hide.empty()) continue;
      // Removed triangles are hidden from the rays at once (no rebuild); a patch is rebuilt over its
      // remaining triangles only once half of it is hidden (amortised), never the whole map.
      map_rays_->hideTriangles(obj, hide);
      if (2 * map_rays_->numHidden(obj) > mv.num_triangles) {
        TriangleMesh rebuilt;
        std::vector<OmMesh::FaceHandle> kept;
        for (std::size_t prim = 0; prim < faces.size() && prim < mv.num_triangles; ++prim) {
          if (!faces[prim].is_valid()) continue;
          kept.push_back(faces[prim]);
          const auto base = static_cast<std::uint32_t>(rebuilt.vertices_W.size());
          for (int m = 0; m < 3; ++m) {
            const float* v = mv.vertices_xyz + 3 * static_cast<std::size_t>(mv.triangles[3 * prim + m]);
            rebuilt.vertices_W.emplace_back(v[0], v[1], v[2]);
          }
          rebuilt.triangles.push_back({base, base + 1, base + 2});
        }
        map_rays_->replaceMesh(obj, rebuilt);
        faces = std::move(kept);
      }
      // A real removal takes a blob's worth of faces from a patch; silhouette noise takes a few.
      if (confirmed_gone >= static_cast<std::size_t>(params_.min_blob_px)) {
        if (removed_at_.size() <= obj) removed_at_.resize(obj + 1, -1);
        removed_at_[obj] = frame_counter_;
      }
    }
    removed += removed_pass;
    if (removed_pass == 0) break;
    map_rays_->commit();  // only rebuilt patches need it
    // Cast the D_r rays again against the updated map, to the end of their band (a surface beyond
    // it, or none, leaves the pixel novel all the same), and classify them anew.
    RayScene::PixelHits again;
    map_rays_->castPixels(frame.K, frame.T_W_C, dr, {}, rayEnds(dr), again);
    std::vector<std::uint32_t> still;  // behind another stale layer: the next pass removes it
    for (std::size_t j = 0; j < dr.size(); ++j) {
      const std::uint32_t i = dr[j];
      const float e = again.depth_m[j], z = effectiveDepth(frame, i);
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
    dr = std::move(still);
  }
  // Pixels still behind a stale layer after the last pass wait for the next frame.
  for (std::uint32_t i : dr)
    ac.set[i] = isValidDepth(frame.depth.depth_m[i]) ? PixelSet::kSupporting : PixelSet::kInvalid;
  return removed;
}

std::size_t MabdiMapper::promoteRemembered(AdaptiveClassification& ac, const RayHits& E,
                                           const std::vector<std::uint8_t>& remembered, PixelMask& promoted) const {
  promoted.clear();
  if (remembered.empty()) return 0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < ac.set.size(); ++i) {
    const std::uint32_t obj = E.object_id[i];
    if (!ac.removal_candidates[i] || ac.set[i] == PixelSet::kRemoved || obj >= remembered.size() || !remembered[obj])
      continue;
    if (promoted.empty()) promoted.assign(ac.set.size(), 0);
    ac.supporting -= ac.set[i] == PixelSet::kSupporting;  // else unmeasured (free space)
    ++ac.removed;
    ac.set[i] = PixelSet::kRemoved;
    promoted[i] = 1;
    ++n;
  }
  return n;
}

std::vector<std::uint8_t> MabdiMapper::rememberedPatches() const {
  std::vector<std::uint8_t> remembered;
  if (params_.removal_memory_frames <= 0) return remembered;
  for (std::size_t o = 0; o < removed_at_.size(); ++o) {
    if (removed_at_[o] < 0 || frame_counter_ - removed_at_[o] > params_.removal_memory_frames) continue;
    if (remembered.empty()) remembered.assign(removed_at_.size(), 0);
    remembered[o] = 1;
  }
  return remembered;  // empty: none
}

void MabdiMapper::collectGarbageIfDue() {
  if (deleted_faces_ == 0 || static_cast<double>(deleted_faces_) < params_.gc_fraction * mesh_.n_faces()) return;
  // Amortised: the handles the patches hold are updated in place.
  std::vector<OmMesh::VertexHandle*> vh;
  std::vector<OmMesh::HalfedgeHandle*> hh;
  std::vector<OmMesh::FaceHandle*> fh;
  for (auto& pf : patch_faces_)
    for (auto& f : pf)
      if (f.is_valid()) fh.push_back(&f);  // removed faces keep their invalid handle
  mesh_.garbage_collection(vh, hh, fh, true, true, true);
  deleted_faces_ = deleted_vertices_ = 0;
}

FrameResult MabdiMapper::integrateAdaptive(const Frame& frame) {
  FrameResult r;
  auto t0 = Clock::now();
  // Ids are rendered only while the removal memory needs them for every candidate; otherwise the
  // D_r rays are cast again for theirs (a static scene has few D_r pixels, often none).
  const std::vector<std::uint8_t> remembered = rememberedPatches();
  const bool want_ids = !remembered.empty();
  expectedDepthAdaptive(*map_rays_, frame, expected_, params_.classify_zbuf, params_.miss_is_free_space, want_ids);
  r.stage("expected", msSince(t0));

  t0 = Clock::now();
  AdaptiveClassification& ac = classification_;  // buffers reused from frame to frame
  classifyAdaptive(frame.depth, expected_.depth, frame.K, params_.adaptiveParams(), ac);
  PixelMask promoted;
  const std::size_t n_remembered_px = promoteRemembered(ac, expected_, remembered, promoted);
  const std::size_t n_removed_px = ac.removed, n_new_px = ac.new_object, n_unseen_px = ac.unseen,
                    n_support_px = ac.supporting;
  r.stage("classify", msSince(t0));

  t0 = Clock::now();
  std::size_t removed = 0;
  if (ac.removed > 0) removed = removeHitFaces(frame, ac, expected_, promoted, want_ids);
  collectGarbageIfDue();
  r.stage("remove", msSince(t0));

  t0 = Clock::now();
  const std::size_t n_novel = ac.unseen + ac.new_object;  // removals keep both in step
  novelUsable(ac, frame.K.width_px, frame.K.height_px, params_.classifyParams(), usable_);
  const TriangleMesh S = triangulateGrid(frame.depth, usable_, frame.K, frame.T_W_C, &tri_pixel_);
  r.stage("triangulate", msSince(t0));

  t0 = Clock::now();
  const std::size_t added = addSurface(S, frame.K.width_px);
  r.stage("append", msSince(t0));

  r.counter("valid_pixels", static_cast<double>(frame.depth.countValid()));
  r.counter("pixels_unseen", static_cast<double>(n_unseen_px));
  r.counter("pixels_supporting", static_cast<double>(n_support_px));
  r.counter("pixels_new", static_cast<double>(n_new_px));
  r.counter("pixels_removed", static_cast<double>(n_removed_px));
  r.counter("pixels_removed_remembered", static_cast<double>(n_remembered_px));
  r.counter("novel_pixels", static_cast<double>(n_novel));
  r.counter("faces_added", static_cast<double>(added));
  r.counter("faces_removed", static_cast<double>(removed));
  r.counter("vertices_added", static_cast<double>(S.numVertices()));
  r.counter("surfaces", static_cast<double>(map_rays_->numObjects()));
  ++frame_counter_;
  return r;
}

FrameResult MabdiMapper::integrate(const Frame& frame) {
  if (params_.mode == "adaptive") return integrateAdaptive(frame);
  FrameResult r;
  auto t0 = Clock::now();
  const ClassifyParams cp = params_.classifyParams();
  expectedDepth(*map_rays_, frame, expected_, false, &cp);
  r.stage("expected", msSince(t0));

  t0 = Clock::now();
  ClassifyResult& c = classified_;  // buffers reused from frame to frame
  classify(frame.depth, expected_.depth, frame.K, cp, c);
  r.stage("classify", msSince(t0));

  t0 = Clock::now();
  const TriangleMesh S = triangulateGrid(frame.depth, c.usable, frame.K, frame.T_W_C, &tri_pixel_);
  r.stage("triangulate", msSince(t0));

  t0 = Clock::now();
  const std::size_t added = addSurface(S, frame.K.width_px);
  r.stage("append", msSince(t0));

  r.counter("valid_pixels", static_cast<double>(c.valid_pixels));
  r.counter("novel_pixels", static_cast<double>(c.novel_pixels));
  r.counter("usable_pixels", static_cast<double>(c.usable_pixels));
  r.counter("faces_added", static_cast<double>(added));
  r.counter("vertices_added", static_cast<double>(S.numVertices()));
  r.counter("surfaces", static_cast<double>(map_rays_->numObjects()));
  return r;
}

MapStats MabdiMapper::stats() const {
  MapStats s;
  s.vertices = mesh_.n_vertices() - deleted_vertices_;
  s.faces = mesh_.n_faces() - deleted_faces_;
  s.map_bytes = omMeshBytes(mesh_);
  return s;
}

TriangleMesh MabdiMapper::extractMesh() { return toTriangleMesh(mesh_); }

}  // namespace mabdi
