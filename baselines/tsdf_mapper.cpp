// The only translation unit that includes OpenVDB.
#include "baselines/tsdf_mapper.hpp"

#include <openvdb/openvdb.h>
#include <openvdb/tools/VolumeToMesh.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>
#include <unordered_map>

#include "baselines/leaf_mesh_store.hpp"
#include "core/errors.hpp"
#include "core/timing.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {
namespace {


using FloatGrid = openvdb::FloatGrid;
using FloatTree = openvdb::FloatTree;
using FloatLeaf = FloatTree::LeafNodeType;
using BoolGrid = openvdb::BoolGrid;
using openvdb::Coord;

constexpr int kLeafDim = FloatLeaf::DIM;       // 8
constexpr int kLeafLog2 = FloatLeaf::LOG2DIM;  // 3

void initOpenVdb() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

// A leaf node's key: its origin's leaf coordinates, 21 bits each.
std::uint64_t leafKeyOfVoxel(int x, int y, int z) {
  return (static_cast<std::uint64_t>(static_cast<std::uint32_t>(x >> kLeafLog2) & 0x1FFFFFu) << 42) |
         (static_cast<std::uint64_t>(static_cast<std::uint32_t>(y >> kLeafLog2) & 0x1FFFFFu) << 21) |
         (static_cast<std::uint64_t>(static_cast<std::uint32_t>(z >> kLeafLog2) & 0x1FFFFFu));
}
Coord leafOrigin(std::uint64_t k) {
  auto sext = [](std::uint64_t v) { return static_cast<int>(static_cast<std::int32_t>(static_cast<std::uint32_t>(v << 11)) >> 11); };
  return Coord(sext((k >> 42) & 0x1FFFFFu) * kLeafDim, sext((k >> 21) & 0x1FFFFFu) * kLeafDim, sext(k & 0x1FFFFFu) * kLeafDim);
}

using VoxelMask = openvdb::util::NodeMask<kLeafLog2>;

// The surface mask of one weight leaf: voxels whose whole marching-cubes cell (v .. v + (1,1,1))
// has been observed with at least min_w, so nothing is meshed between observed and never-observed
// voxels.
template <class Accessor>
VoxelMask surfaceMaskOfLeaf(const FloatLeaf& wl, Accessor& acc, float min_w) {
  VoxelMask m;
  const Coord o = wl.origin();
  for (auto it = wl.cbeginValueOn(); it; ++it) {
    if (*it < min_w) continue;
    const Coord c = it.getCoord();
    bool ok = true;
    for (int n = 1; n < 8 && ok; ++n) {
      const Coord q(c.x() + (n & 1), c.y() + ((n >> 1) & 1), c.z() + ((n >> 2) & 1));
      const bool inside = (q.x() - o.x()) < kLeafDim && (q.y() - o.y()) < kLeafDim && (q.z() - o.z()) < kLeafDim;
      const float w = inside ? wl.getValue(q) : acc.getValue(q);
      ok = w >= min_w && w > 0.f;
    }
    if (ok) m.setOn(it.pos());
  }
  return m;
}

// volumeToMesh (isovalue 0, no adaptivity) of `grid` under `mask`; quads are split into two
// triangles (a0 a1 a2, a0 a2 a3). `emit(corners, n)` gets each polygon's n = 3 or 4 corner indices
// into `points`, in the mesher's order.
template <class Emit>
void meshUnderMask(const FloatGrid& grid, const BoolGrid::Ptr& mask, std::vector<Vec3f>& points, Emit&& emit) {
  points.clear();
  if (mask->tree().empty()) return;
  openvdb::tools::VolumeToMesh mesher(0.0, 0.0);
  mesher.setSurfaceMask(mask);
  mesher(grid);
  points.resize(mesher.pointListSize());
  const auto& pts = mesher.pointList();
  for (std::size_t i = 0; i < mesher.pointListSize(); ++i) points[i] = Vec3f(pts[i].x(), pts[i].y(), pts[i].z());
  auto& pools = mesher.polygonPoolList();
  for (std::size_t n = 0; n < mesher.polygonPoolListSize(); ++n) {
    const auto& pool = pools[n];
    for (std::size_t q = 0; q < pool.numQuads(); ++q) {
      const auto& a = pool.quad(q);
      const std::uint32_t c[4] = {a[0], a[1], a[2], a[3]};
      emit(c, 4);
    }
    for (std::size_t t = 0; t < pool.numTriangles(); ++t) {
      const auto& a = pool.triangle(t);
      const std::uint32_t c[4] = {a[0], a[1], a[2], 0};
      emit(c, 3);
    }
  }
}



}  // namespace

struct TsdfMapper::Impl {
  FloatGrid::Ptr tsdf;
  FloatGrid::Ptr weight;
  std::optional<std::size_t> mesh_vertices, mesh_faces;
  TriangleMesh last_mesh;
  bool mesh_current = false;
  std::uint64_t mesh_version = 0;       // bumped at every extraction
  std::unique_ptr<RayScene> mesh_rays;  // renderExpected: a BVH of last_mesh, rebuilt when it changed
  std::uint64_t rays_version = 0;
  std::unique_ptr<RayScene> measure_rays;  // layersAt: a BVH of the surface, for the measurement only
  std::uint64_t surface_version = 0;       // bumped whenever the reported surface changes
  std::uint64_t measure_version = 0;       // the surface_version measure_rays holds
  int frames = 0;
  std::vector<float> ray_len;
  Intrinsics ray_len_K;  // the camera ray_len was computed for
  // Incremental meshing (mesh_update "incremental"): each leaf node's triangles, the leaves
  // changed since they were last meshed, and how many leaves use each of the mesher's points (by
  // its cell and edge group: their number is the vertex count, the full extraction's).
  std::unordered_map<std::uint64_t, LeafMesh> leaf_meshes;
  std::vector<std::uint64_t> dirty;
  PointCounts point_uses;
  std::size_t leaf_faces = 0, leaf_bytes = 0;

  void reset(const TsdfParams& p) {
    const double trunc_m = p.truncation_vox * p.voxel_size_m;
    auto xform = openvdb::math::Transform::createLinearTransform(p.voxel_size_m);
    tsdf = FloatGrid::create(static_cast<float>(trunc_m));
    tsdf->setTransform(xform);
    tsdf->setGridClass(openvdb::GRID_LEVEL_SET);
    tsdf->setName("tsdf");
    weight = FloatGrid::create(0.0f);
    weight->setTransform(xform->copy());
    weight->setName("weight");
    mesh_vertices.reset();
    mesh_faces.reset();
    last_mesh.clear();
    mesh_current = false;
    ++mesh_version;
    mesh_rays.reset();
    measure_rays.reset();
    ++surface_version;
    frames = 0;
    leaf_meshes.clear();
    dirty.clear();
    point_uses.clear();
    leaf_faces = leaf_bytes = 0;
  }
};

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

FrameResult TsdfMapper::integrate(const Frame& frame) {
  FrameResult r;
  const Intrinsics& K = frame.K;
  const int W = K.width_px, H = K.height_px;
  const double vs = params_.voxel_size_m;
  const double trunc = params_.truncation_vox * vs;
  const float trunc_f = static_cast<float>(trunc);
  const DepthImage& D = frame.depth;

  // ---- 1. Blocks (leaf nodes) that the truncation band of the frame touches ----------------
  auto t0 = Clock::now();
  const Eigen::Matrix3d R_WC = frame.T_W_C.linear();
  const Vec3d o_W = frame.T_W_C.translation();
  const double inv_vs = 1.0 / vs;
  const int stride = params_.alloc_stride_px;
  // Samples along [d - trunc, d + trunc] no farther apart than half a block.
  const int n_samples = std::max(2, static_cast<int>(std::ceil(2.0 * trunc / (0.5 * kLeafDim * vs))) + 1);
  tbb::enumerable_thread_specific<std::vector<std::uint64_t>> tl_keys;
  tbb::parallel_for(tbb::blocked_range<int>(0, (H + stride - 1) / stride, 8), [&](const tbb::blocked_range<int>& rr) {
    auto& keys = tl_keys.local();
    std::uint64_t recent[4] = {~0ull, ~0ull, ~0ull, ~0ull};
    int slot = 0;
    for (int ri = rr.begin(); ri < rr.end(); ++ri) {
      const int row = ri * stride;
      for (int col = 0; col < W; col += stride) {
        const float z = D.at(col, row);
        if (!isValidDepth(z)) continue;
        const Vec3d ray_W = R_WC * K.ray_C(col, row);  // z-component 1 in the camera frame
        const double len = ray_W.norm();
        const Vec3d u_W = ray_W / len;
        const double s_surf = z * len;
        for (int s = 0; s < n_samples; ++s) {
          const double dist = s_surf - trunc + (2.0 * trunc) * s / (n_samples - 1);
          if (dist <= 0) continue;
          const Vec3d p = (o_W + u_W * dist) * inv_vs;
          const std::uint64_t key = leafKeyOfVoxel(static_cast<int>(std::floor(p.x() + 0.5)), static_cast<int>(std::floor(p.y() + 0.5)),
                                                   static_cast<int>(std::floor(p.z() + 0.5)));
          if (key == recent[0] || key == recent[1] || key == recent[2] || key == recent[3]) continue;
          recent[slot] = key;
          slot = (slot + 1) & 3;
          keys.push_back(key);
        }
      }
    }
  });
  std::vector<std::uint64_t> keys;
  for (auto& k : tl_keys) keys.insert(keys.end(), k.begin(), k.end());
  tbb::parallel_sort(keys.begin(), keys.end());
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  std::vector<Coord> blocks(keys.size());
  for (std::size_t i = 0; i < keys.size(); ++i) blocks[i] = leafOrigin(keys[i]);

  // Space carving also visits the existing blocks in front of the band.
  const std::size_t n_band_blocks = blocks.size();
  if (params_.space_carving) {
    const Isometry3d T_C_W = frame.T_W_C.inverse();
    const double half_diag = 0.5 * std::sqrt(3.0) * kLeafDim * vs;
    std::vector<Coord> extra;
    for (auto it = impl_->tsdf->tree().cbeginLeaf(); it; ++it) {
      const Coord o = it->origin();
      if (std::binary_search(keys.begin(), keys.end(), leafKeyOfVoxel(o.x(), o.y(), o.z()))) continue;
      const Vec3d c_W = (Vec3d(o.x(), o.y(), o.z()) + Vec3d::Constant(0.5 * (kLeafDim - 1))) * vs;
      const Vec3d c_C = T_C_W * c_W;
      if (c_C.z() <= K.min_depth_m * 0.5) continue;
      const double u = K.fx * c_C.x() / c_C.z() + K.cx, v = K.fy * c_C.y() / c_C.z() + K.cy;
      const double margin_px = K.fx * half_diag / c_C.z();
      if (u < -margin_px || u > W - 1 + margin_px || v < -margin_px || v > H - 1 + margin_px) continue;
      extra.push_back(o);
    }
    blocks.insert(blocks.end(), extra.begin(), extra.end());
  }

  // Allocate serially (the tree is not safe for concurrent structural writes); the leaves are
  // then updated in parallel, each leaf by exactly one task.
  std::vector<FloatLeaf*> tsdf_leaves(blocks.size()), weight_leaves(blocks.size());
  std::vector<std::uint8_t> was_new(blocks.size(), 0);
  {
    auto ta = impl_->tsdf->getAccessor();
    auto wa = impl_->weight->getAccessor();
    for (std::size_t i = 0; i < blocks.size(); ++i) {
      was_new[i] = ta.probeLeaf(blocks[i]) == nullptr;
      tsdf_leaves[i] = ta.touchLeaf(blocks[i]);
      weight_leaves[i] = wa.touchLeaf(blocks[i]);
    }
  }
  r.stage("allocate", msSince(t0));

  // ---- 2. Projective update of every voxel of those blocks -----------------------------------
  t0 = Clock::now();
  const Isometry3d T_C_W = frame.T_W_C.inverse();
  const Eigen::Matrix3f R_CW = T_C_W.linear().cast<float>();
  const Eigen::Vector3f t_CW = T_C_W.translation().cast<float>();
  const float vsf = static_cast<float>(vs);
  const Eigen::Vector3f dx = R_CW.col(0) * vsf, dy = R_CW.col(1) * vsf, dz = R_CW.col(2) * vsf;
  const bool carve = params_.space_carving;
  const bool carve_misses = carve && params_.carve_misses;
  const bool interp = params_.interpolate_depth;
  const float far_m = static_cast<float>(K.max_depth_m);
  const bool depth_weight = params_.weighting == "depth";
  const bool ray_weight = params_.weighting == "per_ray";
  // per_ray: weight 1 per depth pixel whose ray crosses the voxel, i.e. the voxel's footprint in
  // pixels, fx fy vs^2 / z^2 (VDBFusion's convention of one observation per ray), at least 1.
  const float ray_weight_k = static_cast<float>(K.fx * K.fy * vs * vs);
  const float wref = static_cast<float>(params_.weight_ref_depth_m);
  const float max_w = static_cast<float>(params_.max_weight);
  const float fx = static_cast<float>(K.fx), fy = static_cast<float>(K.fy);
  const float cx = static_cast<float>(K.cx) + 0.5f, cy = static_cast<float>(K.cy) + 0.5f;  // +0.5: round by truncation
  // Ray length per unit depth of every pixel: converts depth differences to distances along the ray.
  const Intrinsics& C = impl_->ray_len_K;
  if (impl_->ray_len.size() != K.numPixels() || C.width_px != W || C.fx != K.fx || C.fy != K.fy || C.cx != K.cx ||
      C.cy != K.cy) {
    impl_->ray_len.resize(K.numPixels());
    for (int row = 0; row < H; ++row)
      for (int col = 0; col < W; ++col)
        impl_->ray_len[static_cast<std::size_t>(row) * W + col] = static_cast<float>(K.ray_C(col, row).norm());
    impl_->ray_len_K = K;
  }
  const float* ray_len = impl_->ray_len.data();
  const float* depth = D.depth_m.data();
  std::vector<std::uint32_t> voxels_updated(blocks.size(), 0);  // per block: summed after the loop
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks.size(), 16), [&](const tbb::blocked_range<std::size_t>& br) {
    for (std::size_t b = br.begin(); b < br.end(); ++b) {
      std::uint32_t n_updated = 0;
      FloatLeaf& tl = *tsdf_leaves[b];
      FloatLeaf& wl = *weight_leaves[b];
      float* tv = tl.buffer().data();
      float* wv = wl.buffer().data();
      const Coord o = blocks[b];
      const Eigen::Vector3f base = R_CW * (Eigen::Vector3f(static_cast<float>(o.x()), static_cast<float>(o.y()), static_cast<float>(o.z())) * vsf) + t_CW;
      for (int i = 0; i < kLeafDim; ++i) {
        for (int j = 0; j < kLeafDim; ++j) {
          Eigen::Vector3f p = base + dx * static_cast<float>(i) + dy * static_cast<float>(j);
          for (int k = 0; k < kLeafDim; ++k, p += dz) {
            const float zc = p.z();
            if (zc <= 1e-4f) continue;
            const float inv_z = 1.0f / zc;
            const float u = fx * p.x() * inv_z + cx, v = fy * p.y() * inv_z + cy;
            if (!(u >= 0.0f && v >= 0.0f && u < static_cast<float>(W) && v < static_cast<float>(H))) continue;
            const std::size_t px = static_cast<std::size_t>(static_cast<int>(v)) * W + static_cast<int>(u);
            float d = depth[px];
            if (interp && isValidDepth(d)) {
              // Bilinear depth between the four nearest pixel centres where they form one smooth
              // surface (spread under half the truncation); the nearest pixel elsewhere.
              const float uc = u - 0.5f, vc = v - 0.5f;
              const int x0 = static_cast<int>(std::floor(uc)), y0 = static_cast<int>(std::floor(vc));
              if (x0 >= 0 && y0 >= 0 && x0 + 1 < W && y0 + 1 < H) {
                const float* r0 = depth + static_cast<std::size_t>(y0) * W + x0;
                const float d00 = r0[0], d10 = r0[1], d01 = r0[W], d11 = r0[W + 1];
                const float lo = std::min(std::min(d00, d10), std::min(d01, d11));
                const float hi = std::max(std::max(d00, d10), std::max(d01, d11));
                if (lo > 0.0f && hi - lo < 0.5f * trunc_f) {
                  const float ax = uc - static_cast<float>(x0), ay = vc - static_cast<float>(y0);
                  d = (d00 * (1 - ax) + d10 * ax) * (1 - ay) + (d01 * (1 - ax) + d11 * ax) * ay;
                }
              }
            }
            const bool measured = isValidDepth(d);
            if (!measured) {
              if (!carve_misses) continue;
              d = far_m;  // free space up to the far limit: only carving can follow
            }
            // Signed distance along the viewing ray: positive in front of the surface.
            const float sdf = (d - zc) * ray_len[px];
            if (sdf < -trunc_f) continue;
            if (sdf > trunc_f && !carve) continue;
            if (!measured && sdf <= trunc_f) continue;  // no surface at the far limit
            const openvdb::Index off = static_cast<openvdb::Index>((i << (2 * kLeafLog2)) | (j << kLeafLog2) | k);
            const float w_old = wv[off];
            if (sdf > trunc_f && w_old <= 0.f) continue;  // carving clears observed voxels only
            const float val = std::min(sdf, trunc_f);
            float wi = 1.0f;
            if (depth_weight) {
              const float q = wref / d;
              wi = (q * q) * (q * q);
            } else if (ray_weight) {
              // Rays through a voxel-sized patch at the voxel's depth, and at least one per frame.
              wi = std::max(1.0f, ray_weight_k * inv_z * inv_z);
            }
            const float t_old = w_old > 0.f ? tv[off] : 0.f;
            const float w_sum = w_old + wi;
            tv[off] = std::clamp((t_old * w_old + val * wi) / w_sum, -trunc_f, trunc_f);
            wv[off] = std::min(w_sum, max_w);
            tl.setActiveState(off, true);
            wl.setActiveState(off, true);
            ++n_updated;
          }
        }
      }
      voxels_updated[b] = n_updated;
    }
  });
  // Blocks allocated this frame that no voxel of the band fell into are given back.
  {
    auto ta = impl_->tsdf->getAccessor();
    auto wa = impl_->weight->getAccessor();
    for (std::size_t i = 0; i < blocks.size(); ++i) {
      if (!was_new[i] || !tsdf_leaves[i]->isEmpty()) continue;
      ta.addTile(1, blocks[i], impl_->tsdf->background(), false);
      wa.addTile(1, blocks[i], 0.0f, false);
    }
  }
  r.stage("integrate", msSince(t0));
  impl_->mesh_current = false;
  ++impl_->frames;
  if (params_.mesh_update == "incremental")
    for (const Coord& o : blocks) impl_->dirty.push_back(leafKeyOfVoxel(o.x(), o.y(), o.z()));

  if (params_.extract_every > 0 && impl_->frames % params_.extract_every == 0) {
    t0 = Clock::now();
    if (params_.mesh_update == "incremental") {
      const LeafUpdate u = updateLeafMeshes();
      r.counter("leaves_remeshed", static_cast<double>(u.leaves));
      r.counter("faces_replaced", static_cast<double>(u.faces_replaced));
      r.counter("faces_remeshed", static_cast<double>(u.faces_remeshed));
      r.counter("remesh_select_ms", u.select_ms);
      r.counter("remesh_mesher_ms", u.mesher_ms);
      r.counter("remesh_store_ms", u.store_ms);
    } else {
      extractMesh();
    }
    r.stage("extract", msSince(t0));
  }
  r.counter("band_blocks", static_cast<double>(n_band_blocks));
  r.counter("blocks_updated", static_cast<double>(blocks.size()));
  double n_vox = 0;
  for (std::uint32_t v : voxels_updated) n_vox += v;
  r.counter("voxels_updated", n_vox);
  return r;
}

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

TriangleMesh TsdfMapper::meshOfGrid() const {
  const float min_w = static_cast<float>(params_.min_weight);
  std::vector<const FloatLeaf*> wleaves;
  impl_->weight->tree().getNodes(wleaves);
  std::vector<VoxelMask> masks(wleaves.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, wleaves.size(), 8), [&](const tbb::blocked_range<std::size_t>& br) {
    auto acc = impl_->weight->getConstUnsafeAccessor();
    for (std::size_t b = br.begin(); b < br.end(); ++b) masks[b] = surfaceMaskOfLeaf(*wleaves[b], acc, min_w);
  });
  BoolGrid::Ptr mask = BoolGrid::create(false);
  mask->setTransform(impl_->tsdf->transform().copy());
  {
    auto ma = mask->getAccessor();
    for (std::size_t b = 0; b < wleaves.size(); ++b)
      if (!masks[b].isOff()) ma.touchLeaf(wleaves[b]->origin())->setValueMask(masks[b]);
  }
  TriangleMesh out;
  meshUnderMask(*impl_->tsdf, mask, out.vertices_W, [&](const std::uint32_t* c, int n) {
    out.triangles.push_back({c[0], c[1], c[2]});
    if (n == 4) out.triangles.push_back({c[0], c[2], c[3]});
  });
  // volumeToMesh may leave points that no polygon uses; drop them.
  std::vector<std::uint32_t> remap(out.vertices_W.size(), 0);
  for (const auto& t : out.triangles)
    for (auto id : t) remap[id] = 1;
  std::vector<Vec3f> kept;
  for (std::size_t i = 0; i < remap.size(); ++i)
    if (remap[i]) {
      remap[i] = static_cast<std::uint32_t>(kept.size());
      kept.push_back(out.vertices_W[i]);
    }
  for (auto& t : out.triangles)
    for (auto& id : t) id = remap[id];
  out.vertices_W = std::move(kept);
  return out;
}

namespace {

// The n-th of the 27 leaves around (and including, n = 13) the leaf at origin o.
Coord neighbourLeaf(const Coord& o, int n) {
  return Coord(o.x() + (n % 3 - 1) * kLeafDim, o.y() + (n / 3 % 3 - 1) * kLeafDim, o.z() + (n / 9 - 1) * kLeafDim);
}

// The leaves to re-mesh: the changed ones and their 26 neighbours (a polygon reads the voxels one
// step around its own, and a voxel's mask the weights one step up), where a leaf exists or had
// triangles. Sorted.
std::vector<std::uint64_t> leavesToRemesh(std::vector<std::uint64_t> dirty, const FloatTree& wtree,
                                          const std::unordered_map<std::uint64_t, LeafMesh>& meshed) {
  std::sort(dirty.begin(), dirty.end());
  dirty.erase(std::unique(dirty.begin(), dirty.end()), dirty.end());
  std::vector<std::uint64_t> todo;
  todo.reserve(dirty.size() * 2);
  for (std::uint64_t k : dirty)
    for (int n = 0; n < 27; ++n) {
      const Coord q = neighbourLeaf(leafOrigin(k), n);
      const std::uint64_t qk = leafKeyOfVoxel(q.x(), q.y(), q.z());
      if (wtree.probeConstLeaf(q) || meshed.count(qk)) todo.push_back(qk);
    }
  std::sort(todo.begin(), todo.end());
  todo.erase(std::unique(todo.begin(), todo.end()), todo.end());
  return todo;
}

namespace vtm = openvdb::tools::volume_to_mesh_internal;

// One leaf's polygons, the same as volumeToMesh (isovalue 0, no adaptivity) makes them for that
// leaf's voxels under the surface mask, without its trees. volumeToMesh makes a quad for each
// masked voxel v and each of its +x, +y and +z edges with a sign change, from one point in each
// of the four cells around that edge (a cell spans v .. v + 1; the point is the mean of the edge
// crossings of the cell's edge group that holds this edge, after the ambiguous-face correction of
// the cell's signs). Here the cells are computed by the header's own functions, so the points are
// bit for bit the same. The leaf's polygons read cells from o - 1 to o + 7 and values from o - 2
// to o + 9: its 26 neighbours' (leavesToRemesh).
class LeafMesher {
 public:
  explicit LeafMesher(const FloatGrid& tsdf) : acc_(tsdf.tree()), xform_(tsdf.transform()) {}

  LeafMesh mesh(const Coord& o, const VoxelMask& mask) {
    LeafMesh out;
    ++gen_;
    o_ = o;
    const FloatLeaf* leaf = acc_.probeConstLeaf(o);
    std::array<float, 8> v;
    for (auto it = mask.beginOn(); it; ++it) {
      const openvdb::Index pos = it.pos();
      const Coord local = FloatLeaf::offsetToLocalCoord(pos);
      const Coord ijk = o + local;
      if (leaf && vtm::isInternalLeafCoord<FloatLeaf>(local))
        vtm::getCellVertexValues(*leaf, pos, v);
      else
        vtm::getCellVertexValues(acc_, ijk, v);
      const std::uint8_t s = vtm::computeSignFlags(v, 0.f);
      if (s == 0 || s == 0xFF) continue;
      const bool inside = s & 0x01;
      // The voxel's own cell, from the values just read (its points are needed below).
      Cell& own = cellAt(ijk);
      if (own.gen != gen_) fill(own, ijk, v);
      // Corners 1, 4 and 3 are v + x, v + y and v + z; the cells around each edge and the edge's
      // index in each cell's numbering are volumeToMesh's.
      if (inside != ((s & 0x02) != 0))
        quad(out, {point(ijk, 1), point(ijk.offsetBy(0, -1, 0), 5), point(ijk.offsetBy(0, -1, -1), 7), point(ijk.offsetBy(0, 0, -1), 3)}, inside);
      if (inside != ((s & 0x10) != 0))
        quad(out, {point(ijk, 9), point(ijk.offsetBy(0, 0, -1), 12), point(ijk.offsetBy(-1, 0, -1), 11), point(ijk.offsetBy(-1, 0, 0), 10)}, inside);
      if (inside != ((s & 0x08) != 0))
        quad(out, {point(ijk, 4), point(ijk.offsetBy(0, -1, 0), 8), point(ijk.offsetBy(-1, -1, 0), 6), point(ijk.offsetBy(-1, 0, 0), 2)}, !inside);
    }
    out.points = std::move(used_);
    out.keys = std::move(keys_);
    used_.clear();
    keys_.clear();
    return out;
  }

 private:
  static constexpr int kSpan = kLeafDim + 1;  // cells o - 1 .. o + 7 on each axis
  struct Cell {
    std::uint64_t gen = 0;
    std::uint8_t signs = 0, n = 0;
    Vec3f p[4];
    std::uint64_t id_gen[4] = {0, 0, 0, 0};
    std::uint32_t id[4] = {0, 0, 0, 0};
  };

  Cell& cellAt(const Coord& c) {
    const int idx = ((c.x() - o_.x() + 1) * kSpan + (c.y() - o_.y() + 1)) * kSpan + (c.z() - o_.z() + 1);
    return cells_[static_cast<std::size_t>(idx)];
  }

  // The leaf-local index of the point of cell c for edge e (1..12), computed on first use.
  std::uint32_t point(const Coord& c, int e) {
    Cell& cell = cellAt(c);
    if (cell.gen != gen_) {
      std::array<float, 8> fv;
      vtm::getCellVertexValues(acc_, c, fv);
      fill(cell, c, fv);
    }
    const int g = vtm::sEdgeGroupTable[cell.signs][0] > 1 ? vtm::sEdgeGroupTable[cell.signs][e] - 1 : 0;
    if (g < 0 || g >= cell.n) throw Error("tsdf: incremental meshing found no point for a cell's edge; hint: set mesh_update to \"full\"");
    if (cell.id_gen[g] != gen_) {
      cell.id_gen[g] = gen_;
      cell.id[g] = static_cast<std::uint32_t>(used_.size());
      used_.push_back(cell.p[g]);
      keys_.push_back(PointKey{static_cast<std::uint32_t>(c.x()), static_cast<std::uint32_t>(c.y()),
                               static_cast<std::uint32_t>(c.z()) * 4u + static_cast<std::uint32_t>(g)});
    }
    return cell.id[g];
  }

  // Cell c's corrected signs and points from its 8 corner values.
  void fill(Cell& cell, const Coord& c, const std::array<float, 8>& fv) {
    cell.gen = gen_;
    std::uint8_t s = vtm::computeSignFlags(fv, 0.f);
    cell.n = 0;
    if (s != 0 && s != 0xFF) {
      if (const std::uint8_t amb = vtm::sAmbiguousFace[s]) vtm::correctCellSigns(s, amb, acc_, c, 0.f);
      std::array<double, 8> dv;
      for (int i = 0; i < 8; ++i) dv[i] = static_cast<double>(fv[i]);
      std::array<openvdb::Vec3d, 4> pts;
      cell.n = static_cast<std::uint8_t>(vtm::computeCellPoints(pts, dv, s, 0.0));
      for (int i = 0; i < cell.n; ++i) {
        const openvdb::Vec3d w = xform_.indexToWorld(pts[i] + c.asVec3d());
        cell.p[i] = Vec3f(static_cast<float>(w[0]), static_cast<float>(w[1]), static_cast<float>(w[2]));
      }
    }
    cell.signs = s;
  }

  // A quad as volumeToMesh orders it (reversed where the edge starts inside, for z where it
  // starts outside), split as meshUnderMask splits it.
  static void quad(LeafMesh& out, std::array<std::uint32_t, 4> q, bool reverse) {
    if (reverse) std::swap(q[0], q[3]), std::swap(q[1], q[2]);
    out.tris.push_back({q[0], q[1], q[2]});
    out.tris.push_back({q[0], q[2], q[3]});
  }

  FloatGrid::ConstAccessor acc_;
  const openvdb::math::Transform& xform_;
  Coord o_;
  std::uint64_t gen_ = 0;
  std::vector<Cell> cells_ = std::vector<Cell>(kSpan * kSpan * kSpan);
  std::vector<Vec3f> used_;
  std::vector<PointKey> keys_;
};

// The leaves' meshes, in parallel: each leaf's surface mask, then its polygons.
std::vector<LeafMesh> meshLeaves(const std::vector<std::uint64_t>& todo, const FloatGrid& tsdf, const FloatGrid& weight,
                                 float min_w) {
  std::vector<LeafMesh> fresh(todo.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, todo.size(), 16), [&](const tbb::blocked_range<std::size_t>& br) {
    LeafMesher mesher(tsdf);
    auto wa = weight.getConstUnsafeAccessor();
    for (std::size_t i = br.begin(); i < br.end(); ++i) {
      const Coord o = leafOrigin(todo[i]);
      const FloatLeaf* wl = weight.tree().probeConstLeaf(o);
      if (!wl) continue;
      const VoxelMask m = surfaceMaskOfLeaf(*wl, wa, min_w);
      if (!m.isOff()) fresh[i] = mesher.mesh(o, m);
    }
  });
  return fresh;
}

}  // namespace

TsdfMapper::LeafUpdate TsdfMapper::updateLeafMeshes() {
  LeafUpdate u;
  Impl& m = *impl_;
  if (m.dirty.empty()) return u;
  auto t0 = Clock::now();
  auto lap = [&t0](double& ms) {
    ms = msSince(t0);
    t0 = Clock::now();
  };
  const std::vector<std::uint64_t> todo = leavesToRemesh(std::move(m.dirty), m.weight->tree(), m.leaf_meshes);
  m.dirty.clear();
  u.leaves = todo.size();
  lap(u.select_ms);
  std::vector<LeafMesh> fresh = meshLeaves(todo, *m.tsdf, *m.weight, static_cast<float>(params_.min_weight));
  lap(u.mesher_ms);
  // Replace the triangles of every re-meshed leaf (in place: a leaf keeps its map node), and the
  // points that leave and enter, in two batches.
  std::vector<PointKey> gone, come;
  for (std::size_t i = 0; i < todo.size(); ++i) {
    LeafMesh& f = fresh[i];
    auto it = m.leaf_meshes.find(todo[i]);
    if (it == m.leaf_meshes.end()) {
      if (f.tris.empty()) continue;
      it = m.leaf_meshes.emplace(todo[i], LeafMesh{}).first;
    }
    LeafMesh& old = it->second;
    // Where the leaf uses the same points as before (moved or not), the table stays as it is.
    const bool same_points = old.keys.size() == f.keys.size() &&
                             std::memcmp(old.keys.data(), f.keys.data(), f.keys.size() * sizeof(PointKey)) == 0;
    if (!same_points) {
      gone.insert(gone.end(), old.keys.begin(), old.keys.end());
      come.insert(come.end(), f.keys.begin(), f.keys.end());
    }
    u.faces_replaced += old.tris.size();
    u.faces_remeshed += f.tris.size();
    m.leaf_faces = m.leaf_faces - old.tris.size() + f.tris.size();
    m.leaf_bytes = m.leaf_bytes - old.bytes() + f.bytes();
    if (f.tris.empty()) {
      m.leaf_meshes.erase(it);
    } else {
      std::swap(old, f);
    }
  }
  m.point_uses.removeAll(gone);
  m.point_uses.addAll(come);
  m.mesh_faces = m.leaf_faces;
  m.mesh_vertices = m.point_uses.size();
  ++m.surface_version;
  lap(u.store_ms);
  return u;
}

TriangleMesh TsdfMapper::assembleLeafMeshes() const {
  std::vector<std::uint64_t> keys;
  keys.reserve(impl_->leaf_meshes.size());
  for (const auto& kv : impl_->leaf_meshes) keys.push_back(kv.first);
  std::sort(keys.begin(), keys.end());
  TriangleMesh out;
  out.triangles.reserve(impl_->leaf_faces);
  out.vertices_W.reserve(impl_->point_uses.size());
  PointCounts index;  // here, by the point's identity: 1 + its vertex index
  index.reserve(impl_->point_uses.size());
  std::vector<std::uint32_t> global;
  for (std::uint64_t k : keys) {
    const LeafMesh& lm = impl_->leaf_meshes.at(k);
    global.resize(lm.points.size());
    for (std::size_t i = 0; i < lm.points.size(); ++i) {
      const std::uint32_t next = static_cast<std::uint32_t>(out.vertices_W.size()) + 1;
      const std::uint32_t got = index.getOrSet(lm.keys[i], next);
      if (got == next) out.vertices_W.push_back(lm.points[i]);
      global[i] = got - 1;
    }
    for (const auto& t : lm.tris) out.triangles.push_back({global[t[0]], global[t[1]], global[t[2]]});
  }
  return out;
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

}  // namespace mabdi
