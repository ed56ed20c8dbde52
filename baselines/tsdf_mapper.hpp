#pragma once
// TSDF-volume baseline: KinectFusion-style truncated signed distance fusion (Curless and Levoy
// 1996; Newcombe et al. 2011) in sparse OpenVDB grids, meshed as openvdb::tools::volumeToMesh
// meshes them (incrementally by default: only the leaves that changed).
// OpenVDB headers stay inside tsdf_mapper.cpp (pimpl): they cost seconds per translation unit.
#include <memory>
#include <optional>
#include <string>

#include "core/mapper.hpp"

namespace mabdi {

struct TsdfParams {
  double voxel_size_m = 0.01;       // voxel edge length
  double truncation_vox = 4.0;      // truncation distance in voxels (>= 1)
  // constant: 1 per frame that observes the voxel; per_ray: 1 per depth pixel whose ray crosses
  // it, max(1, fx fy vs^2 / z^2), VDBFusion's one observation per ray; depth: (weight_ref_depth_m / z)^4.
  std::string weighting = "per_ray";
  double weight_ref_depth_m = 1.0;  // depth weighting: depth at which an observation weighs 1
  double max_weight = 1000.0;       // running weight is clamped here
  double min_weight = 0.5;          // a voxel is meshed only where all 8 cell corners reach this
  bool space_carving = false;       // clear free space in front of the band in existing blocks
  bool carve_misses = false;        // carving: a pixel with no measurement is free space to the far limit
  int extract_every = 10;           // extract the mesh every K frames (0: only at the end)
  // incremental: only the leaf nodes changed since the last extraction and their neighbours are
  // meshed, by a per-leaf mesher that makes volumeToMesh's points and quads, and each leaf keeps
  // its triangles (voxblox's way); the mesh and its counts equal full's at every extraction.
  // full: a volumeToMesh of the whole grid at each extraction (the reference).
  std::string mesh_update = "incremental";
  int alloc_stride_px = 2;          // pixel stride when finding the blocks the band touches
  bool interpolate_depth = false;   // bilinear depth between pixel centres on smooth surfaces

  template <class V>
  void forEachField(V&& v) {
    v("voxel_size_m", voxel_size_m);
    v("truncation_vox", truncation_vox);
    v("weighting", weighting);
    v("weight_ref_depth_m", weight_ref_depth_m);
    v("max_weight", max_weight);
    v("min_weight", min_weight);
    v("space_carving", space_carving);
    v("carve_misses", carve_misses);
    v("extract_every", extract_every);
    v("mesh_update", mesh_update);
    v("alloc_stride_px", alloc_stride_px);
    v("interpolate_depth", interpolate_depth);
  }
  void validate() const;
};

class TsdfMapper : public Mapper {
 public:
  explicit TsdfMapper(const TsdfParams& params = {});
  ~TsdfMapper() override;
  FrameResult integrate(const Frame& frame) override;
  MapStats stats() const override;
  TriangleMesh extractMesh() override;
  /// The grid meshed now, not kept: the reported faces stay those of the last extraction.
  TriangleMesh snapshotMesh() override;
  void finish() override;
  void reset() override;
  std::string name() const override { return "tsdf"; }
  json params() const override { return paramsToJson(params_); }
  /// Its current mesh (extracted now if the last extraction is older), ray-cast.
  bool renderExpected(const Intrinsics& K, const Isometry3d& T_W_C, DepthImage& out) override;
  /// Of the last extracted mesh (what the method reports), through a BVH of it kept for this
  /// measurement only (rebuilt when the mesh changed; not in index_bytes).
  std::optional<double> layersAt(const Intrinsics& K, const Isometry3d& T_W_C, int stride_px, double window_m) override;

  /// TSDF value and weight at a voxel (tests): false if the voxel was never updated.
  bool voxel(int i, int j, int k, float* tsdf_m, float* weight) const;
  /// Hash of every active voxel's (coordinate, tsdf, weight), for determinism tests.
  std::uint64_t gridDigest() const;
  /// volumeToMesh of the whole grid now (the reference that incremental meshing must equal).
  TriangleMesh meshFromScratch() const { return meshOfGrid(); }

 private:
  TriangleMesh meshOfGrid() const;  // volumeToMesh of the grid under the min_weight mask
  struct LeafUpdate {
    std::size_t leaves = 0, faces_replaced = 0, faces_remeshed = 0;
    double select_ms = 0, mesher_ms = 0, store_ms = 0;  // its steps' times
  };
  /// Incremental meshing: re-meshes the leaves changed since the last update and their neighbours
  /// (each leaf by its own mesher, in parallel), then swaps their triangles into the store.
  LeafUpdate updateLeafMeshes();
  /// The leaves' triangles as one mesh (vertices shared by position, leaves in key order).
  TriangleMesh assembleLeafMeshes() const;
  struct Impl;
  TsdfParams params_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mabdi
