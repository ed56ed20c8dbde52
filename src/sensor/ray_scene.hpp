#pragma once
// RayScene: the one wrapper around Embree 3 (the only file that includes embree3/ is its .cpp).
// It owns an Embree device and scene (RAII), turns errors reported through the device error
// callback into EmbreeError exceptions after the failing call, and ray-casts whole depth images
// with 16-ray packets in parallel over image tiles (TBB).
//
// Two layouts:
//   * kFlat: every object is a geometry of one scene (the sensor's few scene objects);
//   * kInstanced: every object is its own child scene under a top-level scene of instances, so
//     adding an object costs a BVH build over that object only plus a cheap top-level recommit
//     (MABDI's growing map: one object per frame's novel surface).
#include <cstdint>
#include <memory>
#include <vector>

#include "core/mesh.hpp"
#include "core/types.hpp"

namespace mabdi {

/// Per-pixel results of a ray cast; ids are kNoHit where the ray hit nothing.
struct RayHits {
  static constexpr std::uint32_t kNoHit = 0xFFFFFFFFu;
  DepthImage depth;                     // z along the optical axis, kInvalidDepth on a miss
  std::vector<std::uint32_t> object_id;  // filled only when requested
  std::vector<std::uint32_t> prim_id;
  /// With `fill_barycentrics` set and ids requested: the hit's barycentric coordinates, so that the
  /// hit point is (1 - u - v) v0 + u v1 + v v2 of its triangle's vertices (undefined on a miss).
  bool fill_barycentrics = false;
  std::vector<float> bary_u, bary_v;
};

/// Closest point on the scene's surface (enabled objects only).
struct ClosestPoint {
  bool found = false;
  double distance_m = 0;
  Vec3f point_W = Vec3f::Zero();
  std::uint32_t object_id = RayHits::kNoHit;
};

class RayScene;
namespace detail {
void provokeEmbreeError(const RayScene& scene);
}

class RayScene {
 public:
  enum class Layout { kFlat, kInstanced };
  enum class BuildQuality { kLow, kMedium, kHigh };

  /// With `hideable`, triangles can be hidden (hideTriangles) without rebuilding any BVH: an Embree
  /// filter function skips them, set only on the objects that have hidden triangles (it costs a
  /// call on every hit candidate).
  explicit RayScene(Layout layout = Layout::kFlat, BuildQuality quality = BuildQuality::kMedium,
                    bool hideable = false);
  /// Compact BVHs for the objects built from now on (Embree's RTC_SCENE_FLAG_COMPACT: less memory,
  /// somewhat slower rays).
  void setCompact(bool compact);
  ~RayScene();
  RayScene(const RayScene&) = delete;
  RayScene& operator=(const RayScene&) = delete;

  /// Adds a triangle mesh (copied into Embree-owned, padded buffers); returns its object id.
  /// Empty meshes are accepted and never hit. Call commit() before rendering.
  std::uint32_t addMesh(const TriangleMesh& mesh);
  /// The same without the copy: Embree reads `mesh`'s own arrays, which must stay unchanged and
  /// alive as long as this scene (updateVertices() refuses the object). Copied as by addMesh()
  /// when the vertex array's capacity leaves less than 2 spare vertices (Embree reads 16 bytes
  /// past the last one). Append's 17.9 M faces: 0.7 s saved of the quality's BVH.
  std::uint32_t addMeshShared(const TriangleMesh& mesh);
  /// Replaces the triangles of one object, rebuilding only that object's acceleration structure.
  void replaceMesh(std::uint32_t object_id, const TriangleMesh& mesh);
  /// Hidden triangles are never hit (rays and point queries pass them); their primitive ids stay
  /// put until replaceMesh(). Needs a hideable scene. Rebuilds no BVH: the first hiding in an
  /// object gives it the filter (and re-commits that object's own scene), later ones take effect at
  /// once; call commit() before the next render after a first hiding.
  void hideTriangles(std::uint32_t object_id, const std::vector<std::uint32_t>& prims);
  std::size_t numHidden(std::uint32_t object_id) const;
  /// Gives an object the filter that hiding needs now: called after addMesh() and before the
  /// first commit(), a later first hiding rebuilds nothing (every candidate hit of the object
  /// calls the filter from then on). hideTriangles() installs it itself otherwise.
  void installHideFilter(std::uint32_t object_id);
  /// Read access to an object's triangles as Embree holds them (vertices xyz, three indices per
  /// triangle; hidden ones included).
  struct MeshView {
    const float* vertices_xyz = nullptr;
    const std::uint32_t* triangles = nullptr;
    std::size_t num_vertices = 0;
    std::size_t num_triangles = 0;
  };
  MeshView meshView(std::uint32_t object_id) const;
  /// Releases an object's triangles (and its instance); its id stays taken, and it is never hit
  /// until replaceMesh() gives it triangles again. Call commit() before the next render.
  void clearObject(std::uint32_t object_id);
  void setEnabled(std::uint32_t object_id, bool enabled);
  bool isEnabled(std::uint32_t object_id) const;
  void commit();
  /// Moves vertices of one object in place (`local` indices into its vertex buffer, `positions`
  /// one each) and refits that object's BVH instead of rebuilding it (the first update switches
  /// the object to refitting, which rebuilds it once). Call commit() before the next render.
  void updateVertices(std::uint32_t object_id, const std::vector<std::uint32_t>& local, const std::vector<Vec3f>& positions);
  /// Places one object of a kInstanced scene at `T_W_O` (object-to-world, rigid): its instance
  /// transform changes, no BVH of the object is rebuilt. Call commit() before the next render.
  /// closestPoint() refuses a scene with a non-identity transform.
  void setTransform(std::uint32_t object_id, const Isometry3d& T_W_O);
  /// Removes every object.
  void clear();

  std::size_t numObjects() const;  // ids handed out, cleared ones included
  std::size_t numLiveObjects() const;  // objects with triangles
  std::size_t numTriangles() const;
  /// Memory Embree holds for this scene now (vertex and index buffers, BVHs, build blocks), as its
  /// device's memory monitor counts it.
  std::size_t embreeBytes() const;

  /// Ray-cast a depth image with exactly the camera (K, T_W_C): one ray per pixel centre.
  /// Depth is the ray parameter of the closest hit (= z along the optical axis). With
  /// `clip_to_range`, hits outside [min_depth_m, max_depth_m] are invalid too.
  /// Optional `ray_max_t` (one value per pixel): a pixel with a value <= 0 casts no ray (left
  /// invalid); otherwise its ray ends there, and a farther hit reports a miss.
  /// Optional `ray_continue_t` (with `ray_max_t`, one value per pixel): a ray that meets nothing
  /// up to its end goes on to this farther end. The result is the first hit over the whole
  /// interval, as one ray over it would give, but the rays that hit early stop early (a short
  /// ray is cheaper: its packet culls the farther nodes).
  void render(const Intrinsics& K, const Isometry3d& T_W_C, RayHits& out, bool want_ids,
              bool clip_to_range, const std::vector<float>* ray_max_t = nullptr,
              const std::vector<float>* ray_continue_t = nullptr) const;

  /// Sparse cast: one ray through the centre of each listed pixel (index row * width_px + col),
  /// over [t_near[i], t_far[i]] (t_near may be empty: 0), listed pixels packed 16 to a packet.
  /// The rays are render()'s, bit for bit, so a pixel cast both ways meets the same hit.
  /// Results per listed pixel: depth kInvalidDepth and ids kNoHit on a miss.
  struct PixelHits {
    std::vector<float> depth_m;
    std::vector<std::uint32_t> object_id, prim_id;
  };
  void castPixels(const Intrinsics& K, const Isometry3d& T_W_C, const std::vector<std::uint32_t>& pixels,
                  const std::vector<float>& t_near, const std::vector<float>& t_far, PixelHits& out) const;

  /// Layers: over every stride_px-th pixel (of every stride_px-th row) whose ray hits the scene
  /// within the camera's range, the mean number of surfaces the ray meets from its first hit to
  /// `window_m` behind it (along the optical axis), the first included: 1 for a single surface.
  /// Hits closer than `min_gap_m` to the one before count once (a ray through a shared edge, or
  /// two triangles of one surface). `rays`, if given, receives the number of rays averaged.
  /// 0 when no ray hits.
  double layers(const Intrinsics& K, const Isometry3d& T_W_C, int stride_px, float window_m, float min_gap_m = 0.001f,
                std::size_t* rays = nullptr) const;

  /// Line of sight: out[i] = 1 when nothing lies between `origin_W` and `targets_W[i]` (the segment
  /// minus its last `end_eps_m`, so a target on the surface does not hide itself), else 0. One
  /// incoherent ray per target, in parallel.
  void visibleFrom(const Vec3d& origin_W, const std::vector<Vec3f>& targets_W, float end_eps_m,
                   std::vector<std::uint8_t>& out) const;

  /// Nearest surface point within `max_distance_m` (Embree point query); found=false if none.
  ClosestPoint closestPoint(const Vec3f& p_W, float max_distance_m) const;

 private:
  std::uint32_t addMesh(const TriangleMesh& mesh, bool share);
  friend void detail::provokeEmbreeError(const RayScene& scene);
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

namespace detail {
/// Makes an invalid Embree call on the scene's device (tests of the error path).
void provokeEmbreeError(const RayScene& scene);
}  // namespace detail

}  // namespace mabdi
