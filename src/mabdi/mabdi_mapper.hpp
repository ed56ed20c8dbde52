#pragma once
// The MABDI mapper: expected depth from the map so far, classify, triangulate the novel pixels on
// the image grid, append. Each frame's novel surface is its own Embree scene under a top-level
// scene of instances, so a frame costs O(new triangles), never a rebuild over all of M.
#include <memory>
#include <string>

#include "core/mapper.hpp"
#include "mabdi/steps.hpp"

namespace mabdi {

struct MabdiParams {
  /// reference | metric | adaptive. adaptive = reference's additions plus the 2013 proposal's
  /// removals: D_u and D_n are triangulated and appended, the map triangles behind D_r removed.
  std::string mode = "reference";
  double classify_zbuf = 0.01;
  double discontinuity_zbuf = 0.01;
  double far_plane_zbuf = 0.99;
  double classify_m = 0.01;
  double discontinuity_m = 0.01;
  bool scale_by_z2 = true;
  int patch_px = 64;   // novel surfaces enter the map's BVH as patches of patch_px^2 image pixels
  std::string bvh_quality = "medium";  // Embree build quality of the patches: low | medium | high
  int min_blob_px = 100;      // adaptive: smaller D_n / D_r regions count as supporting
  int removal_erode_px = 2;   // adaptive: D_r is opened by this many pixels before blob analysis
  /// adaptive: D_r candidates that overhang a supporting pixel on a foreground edge of D at most
  /// this many pixels away are no evidence (the map's rim over a silhouette). 0 disables.
  int removal_edge_guard_px = 5;
  /// adaptive: for this many frames after a patch lost faces to a removal, D_r pixels whose rays hit
  /// it are removals whatever their blob size (the rest of a vanished object, seen in slivers
  /// from new poses). 0 disables.
  int removal_memory_frames = 10;
  double gc_fraction = 0.1;   // adaptive: garbage-collect OpenMesh when this share of faces is deleted
  bool miss_is_free_space = false;  // adaptive: a pixel with no measurement is free space to the far limit

  template <class V>
  void forEachField(V&& v) {
    v("mode", mode);
    v("classify_zbuf", classify_zbuf);
    v("discontinuity_zbuf", discontinuity_zbuf);
    v("far_plane_zbuf", far_plane_zbuf);
    v("classify_m", classify_m);
    v("discontinuity_m", discontinuity_m);
    v("scale_by_z2", scale_by_z2);
    v("patch_px", patch_px);
    v("bvh_quality", bvh_quality);
    v("min_blob_px", min_blob_px);
    v("removal_erode_px", removal_erode_px);
    v("removal_edge_guard_px", removal_edge_guard_px);
    v("removal_memory_frames", removal_memory_frames);
    v("gc_fraction", gc_fraction);
    v("miss_is_free_space", miss_is_free_space);
  }
  /// Throws ConfigError naming the field and the expected range.
  void validate() const;
  ClassifyParams classifyParams() const;
  AdaptiveParams adaptiveParams() const;
};

class MabdiMapper : public Mapper {
 public:
  explicit MabdiMapper(const MabdiParams& params = {});
  ~MabdiMapper() override;
  FrameResult integrate(const Frame& frame) override;
  MapStats stats() const override;
  TriangleMesh extractMesh() override;
  void reset() override;
  std::string name() const override { return "mabdi"; }
  json params() const override { return paramsToJson(params_); }

  const OmMesh& mesh() const { return mesh_; }
  /// The map's ray-cast copy (per-patch Embree scenes under a top-level scene).
  const RayScene& mapRays() const { return *map_rays_; }

 private:
  /// Adds S to the mesh and its patches to the ray-cast map; returns faces added.
  std::size_t addSurface(const TriangleMesh& S, int width_px);
  /// Deletes the faces that the rays of the D_r pixels hit (and the faces of those patches that
  /// project inside the D_r region in front of the measurement) and hides their triangles from the
  /// rays, rebuilding a patch only once half of it is hidden; re-casts the D_r pixels and
  /// reclassifies them. Returns faces removed.
  /// A patch that loses at least min_blob_px faces to pixels of blob-confirmed D_r regions (not
  /// to `remembered` ones) is remembered for removal_memory_frames.
  /// Without `have_ids` (E's ids were not rendered), the D_r rays are cast once more for them.
  std::size_t removeHitFaces(const Frame& frame, AdaptiveClassification& ac, RayHits& E, const PixelMask& remembered,
                             bool have_ids);
  /// D_r candidates demoted by the blob analysis whose rays hit a `remembered` patch (see
  /// rememberedPatches) become D_r again; `promoted` marks them. Returns how many.
  std::size_t promoteRemembered(AdaptiveClassification& ac, const RayHits& E, const std::vector<std::uint8_t>& remembered,
                                PixelMask& promoted) const;
  /// Per map object: whether it lost faces to a removal within removal_memory_frames; empty if none.
  std::vector<std::uint8_t> rememberedPatches() const;
  void collectGarbageIfDue();
  /// The measured depth, or the far limit for a pixel without one when misses are free space.
  float effectiveDepth(const Frame& frame, std::size_t px) const;
  FrameResult integrateAdaptive(const Frame& frame);

  MabdiParams params_;
  OmMesh mesh_;
  std::unique_ptr<RayScene> map_rays_;
  RayHits expected_;
  ClassifyResult classified_;              // reference / metric: reused from frame to frame
  AdaptiveClassification classification_;  // adaptive: reused from frame to frame
  PixelMask usable_;                       // adaptive: reused from frame to frame
  std::vector<std::uint32_t> tri_pixel_;
  std::vector<std::vector<OmMesh::FaceHandle>> patch_faces_;  // per map object: its faces, by primitive id
  std::size_t deleted_faces_ = 0, deleted_vertices_ = 0;      // awaiting garbage collection
  std::vector<int> removed_at_;  // per map object: the last frame it lost faces to a removal (-1: never)
  int frame_counter_ = 0;        // frames integrated since reset
};

}  // namespace mabdi
