#include "mabdi/mabdi_mapper.hpp"

#include <chrono>

#include "core/errors.hpp"

namespace mabdi {
namespace {
using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
}  // namespace

void MabdiParams::validate() const {
  auto bad = [](const char* field, double v, const char* expected) {
    throw ConfigError("mabdi params", field, std::to_string(v), expected);
  };
  if (mode != "reference" && mode != "metric")
    throw ConfigError("mabdi params", "mode", "\"" + mode + "\"", "one of: reference, metric");
  if (!(classify_zbuf > 0 && classify_zbuf < 1)) bad("classify_zbuf", classify_zbuf, "a z-buffer threshold in (0, 1)");
  if (!(discontinuity_zbuf > 0 && discontinuity_zbuf < 1))
    bad("discontinuity_zbuf", discontinuity_zbuf, "a z-buffer threshold in (0, 1)");
  if (!(far_plane_zbuf > 0 && far_plane_zbuf <= 1)) bad("far_plane_zbuf", far_plane_zbuf, "a z-buffer value in (0, 1]");
  if (!(classify_m > 0)) bad("classify_m", classify_m, "a positive threshold (m, or m per m^2 when scale_by_z2)");
  if (patch_px < 2 || patch_px > 4096) bad("patch_px", patch_px, "an image tile size in [2, 4096] pixels");
  if (!(discontinuity_m > 0)) bad("discontinuity_m", discontinuity_m, "a positive threshold (m, or m per m^2 when scale_by_z2)");
}

ClassifyParams MabdiParams::classifyParams() const {
  ClassifyParams c;
  c.mode = mode;
  c.classify_zbuf = classify_zbuf;
  c.discontinuity_zbuf = discontinuity_zbuf;
  c.far_plane_zbuf = far_plane_zbuf;
  c.classify_m = classify_m;
  c.discontinuity_m = discontinuity_m;
  c.scale_by_z2 = scale_by_z2;
  return c;
}

MabdiMapper::MabdiMapper(const MabdiParams& params) : params_(params) {
  params_.validate();
  reset();
}

MabdiMapper::~MabdiMapper() = default;

void MabdiMapper::reset() {
  mesh_.clear();
  mesh_.garbage_collection();
  map_rays_ = std::make_unique<RayScene>(RayScene::Layout::kInstanced, RayScene::BuildQuality::kLow);
  map_rays_->commit();
}

FrameResult MabdiMapper::integrate(const Frame& frame) {
  FrameResult r;
  auto t0 = Clock::now();
  const ClassifyParams cp = params_.classifyParams();
  expectedDepth(*map_rays_, frame, expected_, false, &cp);
  r.stage("expected", msSince(t0));

  t0 = Clock::now();
  const ClassifyResult c = classify(frame.depth, expected_.depth, frame.K, cp);
  r.stage("classify", msSince(t0));

  t0 = Clock::now();
  const TriangleMesh S = triangulateGrid(frame.depth, c.usable, frame.K, frame.T_W_C, &tri_pixel_);
  r.stage("triangulate", msSince(t0));

  t0 = Clock::now();
  const std::size_t added = appendSurface(mesh_, S);
  if (!S.empty()) {
    // Each patch is its own small Embree scene (a BVH over its triangles only) instanced in the
    // top-level scene: compact boxes keep rays from wading through overlapping surfaces.
    for (const SurfacePatch& patch : splitByImageTiles(S, tri_pixel_, frame.K.width_px, params_.patch_px))
      map_rays_->addMesh(patch.mesh);
    map_rays_->commit();
  }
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
  s.vertices = mesh_.n_vertices();
  s.faces = mesh_.n_faces();
  s.map_bytes = omMeshBytes(mesh_);
  return s;
}

TriangleMesh MabdiMapper::extractMesh() { return toTriangleMesh(mesh_); }

}  // namespace mabdi
