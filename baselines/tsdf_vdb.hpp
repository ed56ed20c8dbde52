#pragma once
// Private to the TSDF's files (baselines/tsdf_*.cpp, the only includers of openvdb/): OpenVDB's
// types, the leaf keys, the surface masks, the stages' functions, and TsdfMapper::Impl. OpenVDB's
// VolumeToMesh.h, the costliest header to compile, reaches the two meshing files only.
// tsdf_mapper.cpp: the Mapper's calls; tsdf_integrate.cpp: a frame's blocks and voxels; tsdf_mesh_full.cpp: volumeToMesh of the grid; tsdf_mesh_incremental.cpp: the leaves'
// meshes; leaf_mesh_store.hpp: the store they live in.
#include <openvdb/openvdb.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <unordered_map>
#include <vector>

#include "baselines/leaf_mesh_store.hpp"
#include "baselines/tsdf_mapper.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {
namespace tsdf_detail {

using FloatGrid = openvdb::FloatGrid;
using FloatTree = openvdb::FloatTree;
using FloatLeaf = FloatTree::LeafNodeType;
using BoolGrid = openvdb::BoolGrid;
using openvdb::Coord;

constexpr int kLeafDim = FloatLeaf::DIM;       // 8
constexpr int kLeafLog2 = FloatLeaf::LOG2DIM;  // 3

inline void initOpenVdb() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

// A leaf node's key: its origin's leaf coordinates, 21 bits each.
inline std::uint64_t leafKeyOfVoxel(int x, int y, int z) {
  return (static_cast<std::uint64_t>(static_cast<std::uint32_t>(x >> kLeafLog2) & 0x1FFFFFu) << 42) |
         (static_cast<std::uint64_t>(static_cast<std::uint32_t>(y >> kLeafLog2) & 0x1FFFFFu) << 21) |
         (static_cast<std::uint64_t>(static_cast<std::uint32_t>(z >> kLeafLog2) & 0x1FFFFFu));
}
inline Coord leafOrigin(std::uint64_t k) {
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

// ---- the stages of a frame (tsdf_integrate.cpp) ----
/// The leaf nodes that the frame's truncation band touches (every alloc_stride_px-th pixel,
/// samples along d +- truncation no farther apart than half a block): sorted keys.
std::vector<std::uint64_t> bandBlockKeys(const Frame& frame, const TsdfParams& p);
/// Space carving: the existing leaves in the frame's view, not in the band (sorted_keys).
std::vector<Coord> carvedBlocks(const Frame& frame, const TsdfParams& p, const FloatTree& tree,
                                const std::vector<std::uint64_t>& sorted_keys);
/// The leaves of the blocks, allocated where missing (serially: the tree's structure is not safe
/// for concurrent writes); which of them are new.
struct TouchedLeaves {
  std::vector<FloatLeaf*> tsdf, weight;
  std::vector<std::uint8_t> was_new;
};
TouchedLeaves touchLeaves(FloatGrid& tsdf, FloatGrid& weight, const std::vector<Coord>& blocks);
/// The new leaves that no voxel of the band fell into, given back as tiles.
void releaseUnusedLeaves(FloatGrid& tsdf, FloatGrid& weight, const std::vector<Coord>& blocks, const TouchedLeaves& leaves);
/// The projective update of every voxel of the blocks (in parallel, each leaf by one task):
/// voxels updated per block.
std::vector<std::uint32_t> updateVoxels(const Frame& frame, const TsdfParams& p, const std::vector<float>& ray_len,
                                        const std::vector<Coord>& blocks, const TouchedLeaves& leaves);

// ---- meshing (tsdf_mesh_incremental.cpp) ----
/// The leaves to re-mesh: the changed ones and their 26 neighbours, where a leaf exists or had
/// triangles. Sorted.
std::vector<std::uint64_t> leavesToRemesh(std::vector<std::uint64_t> dirty, const FloatTree& wtree,
                                          const std::unordered_map<std::uint64_t, LeafMesh>& meshed);
/// The leaves' meshes, in parallel: each leaf's surface mask, then its polygons.
std::vector<LeafMesh> meshLeaves(const std::vector<std::uint64_t>& todo, const FloatGrid& tsdf, const FloatGrid& weight,
                                 float min_w);

}  // namespace tsdf_detail

struct TsdfMapper::Impl {
  using FloatGrid = tsdf_detail::FloatGrid;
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

}  // namespace mabdi
