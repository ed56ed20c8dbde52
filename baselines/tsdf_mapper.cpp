// The TSDF's calls as a Mapper: parameters, reset, rendering and layers from its last mesh, the
// extraction's dispatch (full or incremental), stats. The stages are in tsdf_integrate.cpp,
// tsdf_mesh_full.cpp and tsdf_mesh_incremental.cpp (tsdf_vdb.hpp).
#include <cmath>
#include "baselines/openvdb_version.hpp"
#include <cstring>

#include "baselines/tsdf_vdb.hpp"
#include "core/errors.hpp"

namespace mabdi {
using namespace tsdf_detail;

void TsdfParams::validate() const {
  auto bad = [](const char* field, const std::string& v, const char* expected) {
    throw ConfigError("tsdf params", field, v, expected);
  };
  if (!(voxel_size_m > 0) || !std::isfinite(voxel_size_m))
    bad("voxel_size_m", std::to_string(voxel_size_m), "a positive voxel edge length in metres (e.g. 0.01)");
  if (!(truncation_vox >= 1)) bad("truncation_vox", std::to_string(truncation_vox), "a truncation of at least 1 voxel");
  if (weighting != "constant" && weighting != "depth" && weighting != "per_ray")
    bad("weighting", "\"" + weighting + "\"", "one of: constant, depth, per_ray");
  if (!(weight_ref_depth_m > 0)) bad("weight_ref_depth_m", std::to_string(weight_ref_depth_m), "a positive depth in metres");
  if (!(max_weight > 0)) bad("max_weight", std::to_string(max_weight), "a positive weight");
  if (!(min_weight >= 0)) bad("min_weight", std::to_string(min_weight), "a weight >= 0");
  if (extract_every < 0) bad("extract_every", std::to_string(extract_every), "a frame count >= 0 (0: only at the end)");
  if (mesh_update != "incremental" && mesh_update != "full")
    bad("mesh_update", "\"" + mesh_update + "\"", "one of: incremental, full");
  if (alloc_stride_px < 1 || alloc_stride_px > 16) bad("alloc_stride_px", std::to_string(alloc_stride_px), "an integer in [1, 16]");
}

TsdfMapper::TsdfMapper(const TsdfParams& params) : params_(params), impl_(std::make_unique<Impl>()) {
  params_.validate();
  initOpenVdb();
  impl_->reset(params_);
}

TsdfMapper::~TsdfMapper() = default;

void TsdfMapper::reset() { impl_->reset(params_); }

bool TsdfMapper::renderExpected(const Intrinsics& K, const Isometry3d& T_W_C, DepthImage& out) {
  // The current surface: the mesh is extracted now unless the last extraction is current (with
  // extract_every 1 it always is), and its BVH is rebuilt only when the mesh changed. A ray march
  // through the volume would cross the truncation band at every pixel.
  if (!impl_->mesh_current) extractMesh();
  if (!impl_->mesh_rays || impl_->rays_version != impl_->mesh_version) {
    impl_->mesh_rays = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kLow);
    impl_->mesh_rays->addMesh(impl_->last_mesh);
    impl_->mesh_rays->commit();
    impl_->rays_version = impl_->mesh_version;
  }
  RayHits hits;
  impl_->mesh_rays->render(K, T_W_C, hits, false, true);
  out = std::move(hits.depth);
  return true;
}

std::optional<double> TsdfMapper::layersAt(const Intrinsics& K, const Isometry3d& T_W_C, int stride_px, double window_m) {
  if (!impl_->mesh_faces) return std::nullopt;  // nothing extracted yet
  // The surface the method reports now: its last extraction (assembled from the leaf meshes when
  // incremental), in a BVH of the measurement's own, rebuilt only when that surface changed.
  if (!impl_->measure_rays || impl_->measure_version != impl_->surface_version) {
    impl_->measure_rays = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kLow);
    impl_->measure_rays->addMesh(impl_->mesh_current || params_.mesh_update != "incremental" ? impl_->last_mesh : assembleLeafMeshes());
    impl_->measure_rays->commit();
    impl_->measure_version = impl_->surface_version;
  }
  return impl_->measure_rays->layers(K, T_W_C, stride_px, static_cast<float>(window_m));
}

TriangleMesh TsdfMapper::extractMesh() {
  if (impl_->mesh_current) return impl_->last_mesh;
  TriangleMesh out;
  if (params_.mesh_update == "incremental") {
    updateLeafMeshes();
    out = assembleLeafMeshes();
  } else {
    out = meshOfGrid();
  }
  impl_->last_mesh = out;
  ++impl_->mesh_version;
  ++impl_->surface_version;
  impl_->mesh_vertices = out.numVertices();
  impl_->mesh_faces = out.numFaces();
  impl_->mesh_current = true;
  return out;
}

TriangleMesh TsdfMapper::snapshotMesh() {
  if (impl_->mesh_current) return impl_->last_mesh;
  if (params_.mesh_update == "incremental" && impl_->dirty.empty()) return assembleLeafMeshes();
  return meshOfGrid();
}

void TsdfMapper::finish() { extractMesh(); }

MapStats TsdfMapper::stats() const {
  MapStats s;
  s.vertices = impl_->mesh_vertices;
  s.faces = impl_->mesh_faces;
  s.voxels = static_cast<std::size_t>(impl_->tsdf->activeVoxelCount());
  s.map_bytes = static_cast<std::size_t>(impl_->tsdf->memUsage() + impl_->weight->memUsage());
  // The leaves' hash map: a node per leaf (the pair, the next pointer and the cached hash) and the
  // bucket array.
  const auto& lm = impl_->leaf_meshes;
  const std::size_t leaf_map_bytes = lm.size() * (sizeof(std::pair<const std::uint64_t, LeafMesh>) + 2 * sizeof(void*)) +
                                     lm.bucket_count() * sizeof(void*);
  s.index_bytes = impl_->last_mesh.bytes() + (impl_->mesh_rays ? impl_->mesh_rays->embreeBytes() : 0) + impl_->leaf_bytes +
                  impl_->point_uses.bytes() + leaf_map_bytes;
  return s;
}

bool TsdfMapper::voxel(int i, int j, int k, float* tsdf_m, float* weight) const {
  const Coord c(i, j, k);
  const auto ta = impl_->tsdf->getConstAccessor();
  const auto wa = impl_->weight->getConstAccessor();
  if (!ta.isValueOn(c)) return false;
  if (tsdf_m) *tsdf_m = ta.getValue(c);
  if (weight) *weight = wa.getValue(c);
  return true;
}

std::uint64_t TsdfMapper::gridDigest() const {
  std::uint64_t h = 1469598103934665603ull;
  auto mix = [&h](std::uint64_t v) {
    h ^= v;
    h *= 1099511628211ull;
  };
  const auto wa = impl_->weight->getConstAccessor();
  for (auto it = impl_->tsdf->cbeginValueOn(); it; ++it) {
    const Coord c = it.getCoord();
    float t = *it, w = wa.getValue(c);
    std::uint32_t tb, wb;
    std::memcpy(&tb, &t, 4);
    std::memcpy(&wb, &w, 4);
    mix(static_cast<std::uint32_t>(c.x()));
    mix(static_cast<std::uint32_t>(c.y()));
    mix(static_cast<std::uint32_t>(c.z()));
    mix(tb);
    mix(wb);
  }
  return h;
}


std::string openVdbVersion() { return OPENVDB_LIBRARY_VERSION_STRING; }
}  // namespace mabdi
