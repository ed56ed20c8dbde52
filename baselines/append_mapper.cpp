#include "baselines/append_mapper.hpp"

#include <chrono>

#include "core/errors.hpp"
#include "core/timing.hpp"

namespace mabdi {

void AppendParams::validate() const {
  if (!(discontinuity_m > 0))
    throw ConfigError("append params", "discontinuity_m", std::to_string(discontinuity_m),
                      "a positive threshold (m, or m per m^2 when scale_by_z2)");
}

AppendMapper::AppendMapper(const AppendParams& params) : params_(params) { params_.validate(); }

void AppendMapper::reset() {
  mesh_.clear();
  mesh_.garbage_collection();
  rays_.reset();
}

bool AppendMapper::renderExpected(const Intrinsics& K, const Isometry3d& T_W_C, DepthImage& out) {
  if (!rays_) {
    rays_ = std::make_unique<RayScene>(RayScene::Layout::kInstanced, RayScene::BuildQuality::kMedium);
    if (mesh_.n_faces() > 0) rays_->addMesh(toTriangleMesh(mesh_));
    rays_->commit();
  }
  RayHits hits;
  rays_->render(K, T_W_C, hits, false, true);
  out = std::move(hits.depth);
  return true;
}

FrameResult AppendMapper::integrate(const Frame& frame) {
  FrameResult r;
  auto t0 = Clock::now();
  std::size_t usable = 0;
  const PixelMask mask = validNonDiscontinuous(frame.depth, params_.discontinuity_m, params_.scale_by_z2, &usable);
  const TriangleMesh S = triangulateGrid(frame.depth, mask, frame.K, frame.T_W_C);
  r.stage("triangulate", msSince(t0));
  t0 = Clock::now();
  const std::size_t added = appendSurface(mesh_, S);
  r.stage("append", msSince(t0));
  if (rays_ && !S.empty()) {
    t0 = Clock::now();
    rays_->addMesh(S);
    rays_->commit();
    r.stage("rays", msSince(t0));
  }
  r.counter("usable_pixels", static_cast<double>(usable));
  r.counter("faces_added", static_cast<double>(added));
  r.counter("vertices_added", static_cast<double>(S.numVertices()));
  return r;
}

MapStats AppendMapper::stats() const {
  MapStats s;
  s.vertices = mesh_.n_vertices();
  s.faces = mesh_.n_faces();
  s.map_bytes = omMeshBytes(mesh_);
  return s;
}

TriangleMesh AppendMapper::extractMesh() { return toTriangleMesh(mesh_); }

}  // namespace mabdi
