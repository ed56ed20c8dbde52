// A frame into the TSDF, by stage: the blocks the truncation band touches (and, with space carving,
// the existing blocks in view), their leaves allocated, the projective update of their voxels, the
// unused new leaves given back; then, every extract_every frames, the mesh.
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <cmath>

#include "baselines/tsdf_vdb.hpp"
#include "core/timing.hpp"

namespace mabdi {
namespace tsdf_detail {

std::vector<std::uint64_t> bandBlockKeys(const Frame& frame, const TsdfParams& p) {
  const Intrinsics& K = frame.K;
  const int W = K.width_px, H = K.height_px;
  const DepthImage& D = frame.depth;
  const double vs = p.voxel_size_m;
  const double trunc = p.truncation_vox * vs;
  const Eigen::Matrix3d R_WC = frame.T_W_C.linear();
  const Vec3d o_W = frame.T_W_C.translation();
  const double inv_vs = 1.0 / vs;
  const int stride = p.alloc_stride_px;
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
          const Vec3d q = (o_W + u_W * dist) * inv_vs;
          const std::uint64_t key = leafKeyOfVoxel(static_cast<int>(std::floor(q.x() + 0.5)), static_cast<int>(std::floor(q.y() + 0.5)),
                                                   static_cast<int>(std::floor(q.z() + 0.5)));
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
  return keys;
}

std::vector<Coord> carvedBlocks(const Frame& frame, const TsdfParams& p, const FloatTree& tree,
                                const std::vector<std::uint64_t>& sorted_keys) {
  const Intrinsics& K = frame.K;
  const int W = K.width_px, H = K.height_px;
  const double vs = p.voxel_size_m;
  const Isometry3d T_C_W = frame.T_W_C.inverse();
  const double half_diag = 0.5 * std::sqrt(3.0) * kLeafDim * vs;
  std::vector<Coord> extra;
  for (auto it = tree.cbeginLeaf(); it; ++it) {
    const Coord o = it->origin();
    if (std::binary_search(sorted_keys.begin(), sorted_keys.end(), leafKeyOfVoxel(o.x(), o.y(), o.z()))) continue;
    const Vec3d c_W = (Vec3d(o.x(), o.y(), o.z()) + Vec3d::Constant(0.5 * (kLeafDim - 1))) * vs;
    const Vec3d c_C = T_C_W * c_W;
    if (c_C.z() <= K.min_depth_m * 0.5) continue;
    const double u = K.fx * c_C.x() / c_C.z() + K.cx, v = K.fy * c_C.y() / c_C.z() + K.cy;
    const double margin_px = K.fx * half_diag / c_C.z();
    if (u < -margin_px || u > W - 1 + margin_px || v < -margin_px || v > H - 1 + margin_px) continue;
    extra.push_back(o);
  }
  return extra;
}

TouchedLeaves touchLeaves(FloatGrid& tsdf, FloatGrid& weight, const std::vector<Coord>& blocks) {
  TouchedLeaves l;
  l.tsdf.resize(blocks.size());
  l.weight.resize(blocks.size());
  l.was_new.assign(blocks.size(), 0);
  auto ta = tsdf.getAccessor();
  auto wa = weight.getAccessor();
  for (std::size_t i = 0; i < blocks.size(); ++i) {
    l.was_new[i] = ta.probeLeaf(blocks[i]) == nullptr;
    l.tsdf[i] = ta.touchLeaf(blocks[i]);
    l.weight[i] = wa.touchLeaf(blocks[i]);
  }
  return l;
}

void releaseUnusedLeaves(FloatGrid& tsdf, FloatGrid& weight, const std::vector<Coord>& blocks, const TouchedLeaves& leaves) {
  auto ta = tsdf.getAccessor();
  auto wa = weight.getAccessor();
  for (std::size_t i = 0; i < blocks.size(); ++i) {
    if (!leaves.was_new[i] || !leaves.tsdf[i]->isEmpty()) continue;
    ta.addTile(1, blocks[i], tsdf.background(), false);
    wa.addTile(1, blocks[i], 0.0f, false);
  }
}

namespace {

// What the voxel update reads of the frame and the parameters, once per frame.
struct VoxelUpdate {
  int W = 0, H = 0;
  Eigen::Matrix3f R_CW;
  Eigen::Vector3f t_CW, dx, dy, dz;
  float vsf = 0, trunc_f = 0, far_m = 0, ray_weight_k = 0, wref = 0, max_w = 0, fx = 0, fy = 0, cx = 0, cy = 0;
  bool carve = false, carve_misses = false, interp = false, depth_weight = false, ray_weight = false;
  const float* depth = nullptr;
  const float* ray_len = nullptr;
};

VoxelUpdate voxelUpdateOf(const Frame& frame, const TsdfParams& p, const std::vector<float>& ray_len) {
  const Intrinsics& K = frame.K;
  VoxelUpdate u;
  u.W = K.width_px;
  u.H = K.height_px;
  const double vs = p.voxel_size_m;
  u.trunc_f = static_cast<float>(p.truncation_vox * vs);
  const Isometry3d T_C_W = frame.T_W_C.inverse();
  u.R_CW = T_C_W.linear().cast<float>();
  u.t_CW = T_C_W.translation().cast<float>();
  u.vsf = static_cast<float>(vs);
  u.dx = u.R_CW.col(0) * u.vsf;
  u.dy = u.R_CW.col(1) * u.vsf;
  u.dz = u.R_CW.col(2) * u.vsf;
  u.carve = p.space_carving;
  u.carve_misses = u.carve && p.carve_misses;
  u.interp = p.interpolate_depth;
  u.far_m = static_cast<float>(K.max_depth_m);
  u.depth_weight = p.weighting == "depth";
  u.ray_weight = p.weighting == "per_ray";
  // per_ray: weight 1 per depth pixel whose ray crosses the voxel, i.e. the voxel's footprint in
  // pixels, fx fy vs^2 / z^2 (VDBFusion's convention of one observation per ray), at least 1.
  u.ray_weight_k = static_cast<float>(K.fx * K.fy * vs * vs);
  u.wref = static_cast<float>(p.weight_ref_depth_m);
  u.max_w = static_cast<float>(p.max_weight);
  u.fx = static_cast<float>(K.fx);
  u.fy = static_cast<float>(K.fy);
  u.cx = static_cast<float>(K.cx) + 0.5f;  // +0.5: round by truncation
  u.cy = static_cast<float>(K.cy) + 0.5f;
  u.depth = frame.depth.depth_m.data();
  u.ray_len = ray_len.data();
  return u;
}

// Bilinear depth between the four nearest pixel centres where they form one smooth surface (spread
// under half the truncation); `d` (the nearest pixel's) elsewhere.
inline float interpolatedDepth(const VoxelUpdate& u, float x, float y, float d) {
  const float uc = x - 0.5f, vc = y - 0.5f;
  const int x0 = static_cast<int>(std::floor(uc)), y0 = static_cast<int>(std::floor(vc));
  if (x0 >= 0 && y0 >= 0 && x0 + 1 < u.W && y0 + 1 < u.H) {
    const float* r0 = u.depth + static_cast<std::size_t>(y0) * u.W + x0;
    const float d00 = r0[0], d10 = r0[1], d01 = r0[u.W], d11 = r0[u.W + 1];
    const float lo = std::min(std::min(d00, d10), std::min(d01, d11));
    const float hi = std::max(std::max(d00, d10), std::max(d01, d11));
    if (lo > 0.0f && hi - lo < 0.5f * u.trunc_f) {
      const float ax = uc - static_cast<float>(x0), ay = vc - static_cast<float>(y0);
      return (d00 * (1 - ax) + d10 * ax) * (1 - ay) + (d01 * (1 - ax) + d11 * ax) * ay;
    }
  }
  return d;
}

// The weighted running mean of one voxel (offset `off` of the leaves) with the signed distance
// `sdf` along its ray; false when the voxel is not updated (behind the band, or carving where
// nothing was observed).
inline bool updateVoxel(const VoxelUpdate& u, float sdf, float d, float inv_z, bool measured, openvdb::Index off,
                        FloatLeaf& tl, FloatLeaf& wl, float* tv, float* wv) {
  if (sdf < -u.trunc_f) return false;
  if (sdf > u.trunc_f && !u.carve) return false;
  if (!measured && sdf <= u.trunc_f) return false;  // no surface at the far limit
  const float w_old = wv[off];
  if (sdf > u.trunc_f && w_old <= 0.f) return false;  // carving clears observed voxels only
  const float val = std::min(sdf, u.trunc_f);
  float wi = 1.0f;
  if (u.depth_weight) {
    const float q = u.wref / d;
    wi = (q * q) * (q * q);
  } else if (u.ray_weight) {
    // Rays through a voxel-sized patch at the voxel's depth, and at least one per frame.
    wi = std::max(1.0f, u.ray_weight_k * inv_z * inv_z);
  }
  const float t_old = w_old > 0.f ? tv[off] : 0.f;
  const float w_sum = w_old + wi;
  tv[off] = std::clamp((t_old * w_old + val * wi) / w_sum, -u.trunc_f, u.trunc_f);
  wv[off] = std::min(w_sum, u.max_w);
  tl.setActiveState(off, true);
  wl.setActiveState(off, true);
  return true;
}

// Every voxel of one block projected into the frame: voxels updated.
std::uint32_t updateBlock(const VoxelUpdate& u, const Coord& o, FloatLeaf& tl, FloatLeaf& wl) {
  std::uint32_t n_updated = 0;
  float* tv = tl.buffer().data();
  float* wv = wl.buffer().data();
  const Eigen::Vector3f base =
      u.R_CW * (Eigen::Vector3f(static_cast<float>(o.x()), static_cast<float>(o.y()), static_cast<float>(o.z())) * u.vsf) + u.t_CW;
  for (int i = 0; i < kLeafDim; ++i) {
    for (int j = 0; j < kLeafDim; ++j) {
      Eigen::Vector3f p = base + u.dx * static_cast<float>(i) + u.dy * static_cast<float>(j);
      for (int k = 0; k < kLeafDim; ++k, p += u.dz) {
        const float zc = p.z();
        if (zc <= 1e-4f) continue;
        const float inv_z = 1.0f / zc;
        const float x = u.fx * p.x() * inv_z + u.cx, y = u.fy * p.y() * inv_z + u.cy;
        if (!(x >= 0.0f && y >= 0.0f && x < static_cast<float>(u.W) && y < static_cast<float>(u.H))) continue;
        const std::size_t px = static_cast<std::size_t>(static_cast<int>(y)) * u.W + static_cast<int>(x);
        float d = u.depth[px];
        if (u.interp && isValidDepth(d)) d = interpolatedDepth(u, x, y, d);
        const bool measured = isValidDepth(d);
        if (!measured) {
          if (!u.carve_misses) continue;
          d = u.far_m;  // free space up to the far limit: only carving can follow
        }
        // Signed distance along the viewing ray: positive in front of the surface.
        const float sdf = (d - zc) * u.ray_len[px];
        const openvdb::Index off = static_cast<openvdb::Index>((i << (2 * kLeafLog2)) | (j << kLeafLog2) | k);
        n_updated += updateVoxel(u, sdf, d, inv_z, measured, off, tl, wl, tv, wv) ? 1 : 0;
      }
    }
  }
  return n_updated;
}

}  // namespace

std::vector<std::uint32_t> updateVoxels(const Frame& frame, const TsdfParams& p, const std::vector<float>& ray_len,
                                        const std::vector<Coord>& blocks, const TouchedLeaves& leaves) {
  const VoxelUpdate u = voxelUpdateOf(frame, p, ray_len);
  std::vector<std::uint32_t> voxels_updated(blocks.size(), 0);  // per block: summed after the loop
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks.size(), 16), [&](const tbb::blocked_range<std::size_t>& br) {
    for (std::size_t b = br.begin(); b < br.end(); ++b) voxels_updated[b] = updateBlock(u, blocks[b], *leaves.tsdf[b], *leaves.weight[b]);
  });
  return voxels_updated;
}

}  // namespace tsdf_detail

using namespace tsdf_detail;

// Ray length per unit depth of every pixel (converts depth differences to distances along the
// ray), kept while the camera is the same.
static const std::vector<float>& rayLengths(std::vector<float>& ray_len, Intrinsics& of, const Intrinsics& K) {
  if (ray_len.size() != K.numPixels() || of.width_px != K.width_px || of.fx != K.fx || of.fy != K.fy || of.cx != K.cx ||
      of.cy != K.cy) {
    ray_len.resize(K.numPixels());
    for (int row = 0; row < K.height_px; ++row)
      for (int col = 0; col < K.width_px; ++col)
        ray_len[static_cast<std::size_t>(row) * K.width_px + col] = static_cast<float>(K.ray_C(col, row).norm());
    of = K;
  }
  return ray_len;
}

FrameResult TsdfMapper::integrate(const Frame& frame) {
  FrameResult r;
  Impl& m = *impl_;
  // ---- 1. Blocks (leaf nodes) that the truncation band of the frame touches ----
  auto t0 = Clock::now();
  const std::vector<std::uint64_t> keys = bandBlockKeys(frame, params_);
  std::vector<Coord> blocks(keys.size());
  for (std::size_t i = 0; i < keys.size(); ++i) blocks[i] = leafOrigin(keys[i]);
  const std::size_t n_band_blocks = blocks.size();
  if (params_.space_carving) {  // also the existing blocks in front of the band
    const std::vector<Coord> extra = carvedBlocks(frame, params_, m.tsdf->tree(), keys);
    blocks.insert(blocks.end(), extra.begin(), extra.end());
  }
  const TouchedLeaves leaves = touchLeaves(*m.tsdf, *m.weight, blocks);
  r.stage("allocate", msSince(t0));

  // ---- 2. Projective update of every voxel of those blocks ----
  t0 = Clock::now();
  const std::vector<std::uint32_t> voxels_updated =
      updateVoxels(frame, params_, rayLengths(m.ray_len, m.ray_len_K, frame.K), blocks, leaves);
  releaseUnusedLeaves(*m.tsdf, *m.weight, blocks, leaves);
  r.stage("integrate", msSince(t0));
  m.mesh_current = false;
  ++m.frames;
  if (params_.mesh_update == "incremental")
    for (const Coord& o : blocks) m.dirty.push_back(leafKeyOfVoxel(o.x(), o.y(), o.z()));

  // ---- 3. The mesh, every extract_every frames ----
  if (params_.extract_every > 0 && m.frames % params_.extract_every == 0) {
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

}  // namespace mabdi
