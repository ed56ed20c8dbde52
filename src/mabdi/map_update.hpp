#pragma once
// Step 4 of a MABDI frame: the map update. The map is the global mesh M in OpenMesh (its side:
// map_mesh.cpp) and its ray-cast copy in Embree (map_rays.cpp); what changes both is in
// map_update.cpp (add, move) and map_remove.cpp (removal). The ray-cast copy: each frame's novel
// surface is split into image-tile patches, each its own small BVH instanced under a top-level
// scene, so adding a surface costs a BVH build over its new triangles plus a top-level recommit,
// never a rebuild over the whole map. Removals delete faces from OpenMesh and hide their triangles
// from the rays.
#include <array>
#include <cstdint>
#include <memory>
#include <utility>
#include <vector>

#include "core/mesh.hpp"
#include "core/types.hpp"
#include "mabdi/classify.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

namespace detail {
/// v[i] = value, growing v as needed (the map's per-object tables, indexed by Embree object id).
template <class T>
void setAt(std::vector<T>& v, std::size_t i, T value) {
  if (v.size() <= i) v.resize(i + 1);
  v[i] = std::move(value);
}
}  // namespace detail

/// A piece of a surface: its triangles (local vertex indices) and, per triangle, its index in the
/// surface it came from.
struct SurfacePatch {
  TriangleMesh mesh;
  std::vector<std::uint32_t> source_face;
  std::vector<std::uint32_t> source_vertex;  // per local vertex, its index in the surface
};
/// Split a surface into spatially compact patches by square image tiles of `tile_px` pixels (each
/// triangle goes to the tile of its pixel `tri_pixel`), so every patch gets a tight bounding box in
/// the map's BVH. Vertices on a tile border are copied into each patch that uses them.
std::vector<SurfacePatch> splitByImageTiles(const TriangleMesh& S, const std::vector<std::uint32_t>& tri_pixel,
                                            int width_px, int tile_px);

/// Append S to M; returns the number of faces added (always S's face count: a face that OpenMesh
/// cannot link non-manifoldly is added on its own copies of its vertices). `faces`, if given,
/// receives the handle of each triangle of S.
std::size_t appendSurface(OmMesh& M, const TriangleMesh& S, std::vector<OmMesh::FaceHandle>* faces = nullptr);
/// The same, mirrored: a face that OpenMesh cannot link gets copies of its vertices in S as well
/// (appended to S.vertices_W, the face re-indexed; `copy_of` receives the original of each copy),
/// so that S's vertices and M's new vertices correspond one to one (`verts`: M's handle of each).
std::size_t appendSurfaceMirrored(OmMesh& M, TriangleMesh& S, std::vector<OmMesh::FaceHandle>& faces,
                                  std::vector<OmMesh::VertexHandle>& verts, std::vector<std::uint32_t>& copy_of);

/// Where a movable map vertex's Embree copies are (every vertex update keeps it): the map object
/// that holds it and its index there, and the last frame it was moved.
struct VertexLink {
  std::uint32_t home = 0;        // its patch (its copies lie in that patch and the patch's siblings)
  std::uint32_t home_local = 0;  // its index in the home patch's vertices
  std::int32_t moved = -1;       // frame stamp
};

/// What a map vertex keeps for vertex adaptation by quadrics (vertex_update qem): its
/// probabilistic quadric, accumulated relative to its position at creation x0 (Q(x) =
/// (x-x0)^T A (x-x0) - 2 g^T (x-x0) + const, A symmetric: xx xy xz yy yz zz), the axial noise
/// sigma at its creation depth, and the last frame it was touched.
struct VertexState {
  float A[6] = {0, 0, 0, 0, 0, 0};
  float g[3] = {0, 0, 0};
  float x0[3] = {0, 0, 0};
  float offset[3] = {0, 0, 0};   // its position now, less x0 (kept by moveVertices)
  float sigma0_m = 0;
  std::int32_t touched = -1;     // frame stamp
};

/// What a map vertex keeps for the 1-D Kalman filter along the ray (vertex_update kalman,
/// mabdi/vertex_filter.hpp): its depth variance, how far it has moved from where it was made
/// (along the rays, signed), the sigma it was made with, and this frame's sums.
struct VertexFilter {
  float var_m2 = 0;    // variance of its position along the ray
  float moved_m = 0;   // signed sum of its moves
  float sigma0_m = 0;  // sigma at its creation (the move bound's unit)
  float sn = 0, swr = 0;  // this frame: barycentric mass and weighted residual sum
  std::int32_t touched = -1;
};

/// The evidence of one map face (mabdi/evidence.hpp), 8 bytes: the frames in which measurements
/// supported it and the frames since then in which they saw through it (saturating counts), the
/// frames it was in view and unsupported while provisional, whether it is trusted, and this frame's
/// pixel counts.
struct FaceEvidence {
  std::uint16_t stamp = 0xFFFF;  // the frame (mod 65536) whose pixels now_* count
  std::uint8_t support = 0;
  std::uint8_t conflict = 0;
  std::uint8_t idle = 0;
  std::uint8_t flags = 0;  // kTrusted, kConfirmedNow
  std::uint8_t now_support = 0, now_conflict = 0;
  static constexpr std::uint8_t kTrusted = 1;
  /// This frame, a conflict of it lands on trusted geometry behind it (the free space is confirmed).
  static constexpr std::uint8_t kConfirmedNow = 2;
  bool trusted() const { return flags & kTrusted; }
};

/// Adds w (n n^T + sigma_n^2 I), the matrix of a probabilistic plane quadric, to a symmetric 3x3
/// (xx xy xz yy yz zz). Every quadric of the vertex update is summed through this.
inline void addPlaneMatrix(float A[6], const Vec3d& n, double sigma_n2, double w) {
  A[0] += static_cast<float>(w * (n.x() * n.x() + sigma_n2));
  A[1] += static_cast<float>(w * n.x() * n.y());
  A[2] += static_cast<float>(w * n.x() * n.z());
  A[3] += static_cast<float>(w * (n.y() * n.y() + sigma_n2));
  A[4] += static_cast<float>(w * n.y() * n.z());
  A[5] += static_cast<float>(w * (n.z() * n.z() + sigma_n2));
}

/// A new vertex's first observation: the plane of the measurement that created it (through its
/// position, with the normal of D there), as a probabilistic plane quadric (vertex_update.hpp).
struct FirstObservation {
  Vec3f n_W = Vec3f::Zero();  // zero: no normal (the vertex starts with an empty quadric)
  float weight = 0;           // 1 / sigma_z^2
  float sigma_n2 = 0;         // normal variance (rad^2)
  float sigma_z_m = 0;        // axial noise sigma at its depth
};

struct MeshMapParams {
  int patch_px = 64;  // surfaces enter the BVH as patches of patch_px^2 image pixels
  RayScene::BuildQuality quality = RayScene::BuildQuality::kMedium;
  bool compact = false;  // compact BVHs (RayScene::setCompact)
  /// Faces can be removed (adaptive MABDI): each patch keeps its faces' handles, and removed
  /// triangles are hidden from the rays.
  bool removable = false;
  double gc_fraction = 0.1;  // garbage-collect OpenMesh when this share of its faces is deleted
  /// Merging: once the patches added since the last merge hold more than merge_ratio times the
  /// triangles of the merged part, every patch is merged into one BVH (amortised: a geometric
  /// schedule, so a map that levels off stops merging). Rays through one BVH over a map of few,
  /// large triangles cost a third of rays through its overlapping per-frame patches; over the
  /// grid's millions of pixel triangles a merge costs more to build than it saves. 0: never.
  double merge_ratio = 0;
  /// ... and once more than this many patches are live, whatever merge_ratio says: each Embree
  /// object costs about 5 kB of heap beyond what Embree's memory monitor counts (1.4 kB), and the
  /// process grows faster than that as their number rises (tools/memory_slope.py). 0: no bound.
  std::size_t max_patches = 0;
  /// Vertex adaptation: each vertex keeps a VertexLink, and each patch the vertices of its
  /// Embree copy, so that a vertex can be moved in both copies at once.
  bool vertex_state = false;
  bool quadrics = false;  // and a VertexState (vertex_update qem)
  bool filters = false;   // and a VertexFilter (vertex_update kalman)
  /// Every face keeps a FaceEvidence (needs removable).
  bool evidence = false;
};

/// What a removal needs to know of the classification.
struct RemovalParams {
  double classify_zbuf = 0.01;
  int min_blob_px = 100;            // a patch that loses this many faces to confirmed pixels is remembered
  bool miss_is_free_space = false;  // a pixel without a measurement is free space to the far limit
};

class MeshMap {
 public:
  explicit MeshMap(const MeshMapParams& params = {});
  ~MeshMap();
  MeshMap(const MeshMap&) = delete;
  MeshMap& operator=(const MeshMap&) = delete;

  /// Empties the map.
  void clear();
  /// Adds S (its triangles' pixels in `tri_pixel`, for the patches) to the mesh and to the rays,
  /// and commits the rays. Returns the faces added.
  /// With vertex_state, `first` (one per vertex of S) seeds each new vertex's quadric.
  std::size_t add(const TriangleMesh& S, const std::vector<std::uint32_t>& tri_pixel, int width_px,
                  const std::vector<FirstObservation>* first = nullptr);

  /// Deletes the faces that the rays of the D_r pixels hit (and the faces of those patches that
  /// project inside the D_r region in front of the measurement) and hides their triangles from the
  /// rays, rebuilding a patch only once half of it is hidden; re-casts the D_r pixels and
  /// reclassifies them, up to 4 passes. Returns faces removed. A patch that loses at least
  /// min_blob_px faces to pixels of blob-confirmed D_r regions (not to `remembered` ones) is
  /// remembered from `frame_index` on. Without `have_ids` (E's ids were not rendered), the D_r rays
  /// are cast once more for them.
  std::size_t removeHitFaces(const Frame& frame, AdaptiveClassification& ac, RayHits& E, const PixelMask& remembered,
                             bool have_ids, const RemovalParams& p, int frame_index);
  /// Deletes the faces in free space: faces whose three vertices project into the image onto
  /// measured depths (or misses, with miss_is_free_space) farther than the vertex by more than the
  /// classification threshold, whether or not a ray hits them (slivers between the rays, layers
  /// behind other faces). A face on a silhouette keeps a vertex on the measured surface, so it
  /// stays. Returns the faces removed; a patch that loses at least min_blob_px is remembered.
  std::size_t removeFreeSpaceFaces(const Frame& frame, const RemovalParams& p, int frame_index);
  /// Per map object: whether it lost faces to a removal within `memory_frames` of `frame_index`;
  /// empty if none did. (The ray-cast side, map_rays.cpp.)
  std::vector<std::uint8_t> rememberedPatches(int frame_index, int memory_frames) const;
  /// Garbage-collects OpenMesh once gc_fraction of its faces are deleted (amortised; the OpenMesh
  /// side, map_mesh.cpp).
  void collectGarbageIfDue();
  /// Merges the patches into one BVH when merge_ratio says so (see MeshMapParams) and `allowed`
  /// (no patch is remembered by a removal). Returns whether it merged. (map_rays.cpp)
  bool mergeIfDue(bool allowed);
  std::size_t numMerges() const { return merges_; }
  /// Patches rebuilt over their remaining triangles (once half of one was hidden) since clear().
  std::size_t numRebuilds() const { return rebuilds_; }

  // ---- vertex adaptation (vertex_state) ----
  /// The three map vertices of a primitive of a map object (as its Embree triangle holds them).
  /// `views[object_id]` is that object's meshView, looked up once by the caller.
  std::array<OmMesh::VertexHandle, 3> corners(std::uint32_t object_id, std::uint32_t prim,
                                              const std::vector<RayScene::MeshView>& views) const;
  VertexState& state(OmMesh::VertexHandle vh) { return mesh_.property(vstate_, vh); }
  VertexLink& link(OmMesh::VertexHandle vh) { return mesh_.property(vlink_, vh); }
  VertexFilter& filter(OmMesh::VertexHandle vh) { return mesh_.property(vfilter_, vh); }
  bool hasQuadrics() const { return params_.quadrics; }
  bool hasFilters() const { return params_.filters; }
  Vec3f point(OmMesh::VertexHandle vh) const {
    const auto& p = mesh_.point(vh);
    return {p[0], p[1], p[2]};
  }
  bool isDeleted(OmMesh::VertexHandle vh) const { return mesh_.has_vertex_status() && mesh_.status(vh).deleted(); }
  struct Move {
    OmMesh::VertexHandle vh;
    Vec3f to_W;
  };
  /// Moves vertices in OpenMesh and in every Embree copy (the patches that hold them), refitting
  /// only those patches; `frame_index` stamps them. Returns the patches updated.
  std::size_t moveVertices(const std::vector<Move>& moves, int frame_index);

  // ---- evidence (evidence) ----
  /// Per map object, per primitive: its face's evidence (empty for cleared objects).
  std::vector<FaceEvidence>& evidence(std::uint32_t object_id) { return patch_evidence_[object_id]; }
  const std::vector<FaceEvidence>& evidenceOf(std::uint32_t object_id) const { return patch_evidence_[object_id]; }
  std::size_t numEvidenceObjects() const { return patch_evidence_.size(); }
  /// Whether primitive `prim` of object `obj` is a live face of the map.
  bool isLiveFace(std::uint32_t obj, std::uint32_t prim) const {
    return obj < patch_faces_.size() && prim < patch_faces_[obj].size() && patch_faces_[obj][prim].is_valid();
  }
  /// Deletes the marked primitives of each object (`gone[obj]` empty: none) from OpenMesh and hides
  /// them from the rays, and commits. Returns the faces removed.
  std::size_t removeMarked(const std::vector<std::vector<std::uint8_t>>& gone);

  const OmMesh& mesh() const { return mesh_; }
  const RayScene& rays() const { return *rays_; }
  std::size_t numFaces() const { return mesh_.n_faces() - deleted_faces_; }
  std::size_t numVertices() const { return mesh_.n_vertices() - deleted_vertices_; }
  /// The mesh's items and properties, and with vertex_state the vertex states and each patch's
  /// vertex list (the Embree copies themselves are not counted).
  std::size_t bytes() const;

 private:
  void requestStatus();  // the status flags that deleting faces needs, at the first removal (map_mesh.cpp)
  struct Hit {
    std::uint32_t prim;
    bool confirmed;  // by a blob-confirmed pixel (not only a remembered one)
  };
  /// Per hit patch (`objs`), per primitive: 0 stays, 1 goes, 2 goes to a confirmed pixel.
  std::vector<std::vector<std::uint8_t>> facesToRemove(const Frame& frame, const AdaptiveClassification& ac,
                                                       const std::vector<std::uint32_t>& objs,
                                                       const std::vector<std::vector<Hit>>& hit, const PixelMask& remembered,
                                                       bool inside_region_too, const RemovalParams& p) const;
  /// Deletes the marked faces of one patch and hides them (rebuilding it once half is hidden).
  /// Returns {faces removed, of them confirmed}.
  std::pair<std::size_t, std::size_t> deleteFaces(std::uint32_t obj, const std::vector<std::uint8_t>& gone);
  /// Reclassifies the D_r pixels after their rays were cast again (`again`, one per pixel of `dr`):
  /// novel, supporting or invalid; returns those still behind a stale layer.
  std::vector<std::uint32_t> reclassifyRecast(const Frame& frame, AdaptiveClassification& ac, RayHits& E,
                                              const std::vector<std::uint32_t>& dr, const RayScene::PixelHits& again,
                                              const RemovalParams& p) const;
  /// The depth a removal compares with: measured, or the far limit where misses are free space.
  static float effectiveDepth(const Frame& frame, std::size_t px, bool miss_is_free_space);

  MeshMapParams params_;
  OmMesh mesh_;
  std::unique_ptr<RayScene> rays_;
  std::vector<std::vector<OmMesh::FaceHandle>> patch_faces_;  // removable: per map object, by primitive id
  std::size_t deleted_faces_ = 0, deleted_vertices_ = 0;      // awaiting garbage collection
  std::vector<int> removed_at_;  // per map object: the last frame it lost faces to a removal (-1: never)
  // vertex_state:
  OpenMesh::VPropHandleT<VertexState> vstate_;
  OpenMesh::VPropHandleT<VertexLink> vlink_;
  OpenMesh::VPropHandleT<VertexFilter> vfilter_;
  std::vector<std::vector<FaceEvidence>> patch_evidence_;  // evidence: per map object, by primitive id
  std::vector<std::vector<OmMesh::VertexHandle>> obj_verts_;  // per map object, per local vertex
  std::vector<std::vector<std::uint32_t>> siblings_;           // per map object: patches sharing its vertices
  std::vector<std::int32_t> obj_stamp_;                         // per map object: scratch for moveVertices
  /// Per map object: 1 if each of its vertices is the home copy at home_local (a new patch, the
  /// merged part), so moves write straight into it; 0 after a rebuild (scanned instead).
  std::vector<std::uint8_t> obj_direct_;
  std::size_t merged_tris_ = 0;  // triangles in the merged object at its merge
  std::size_t recent_tris_ = 0;  // triangles added since
  std::size_t merges_ = 0;
  std::size_t rebuilds_ = 0;
};

}  // namespace mabdi
