// The only translation unit that includes Embree.
#include "sensor/ray_scene.hpp"

#include <embree3/rtcore.h>
#include <pmmintrin.h>
#include <xmmintrin.h>
#include <tbb/blocked_range.h>
#include <tbb/blocked_range2d.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>
#include <string>

#include "core/errors.hpp"

namespace mabdi {
namespace {

const char* errorName(RTCError code) {
  switch (code) {
    case RTC_ERROR_NONE: return "RTC_ERROR_NONE";
    case RTC_ERROR_UNKNOWN: return "RTC_ERROR_UNKNOWN";
    case RTC_ERROR_INVALID_ARGUMENT: return "RTC_ERROR_INVALID_ARGUMENT";
    case RTC_ERROR_INVALID_OPERATION: return "RTC_ERROR_INVALID_OPERATION";
    case RTC_ERROR_OUT_OF_MEMORY: return "RTC_ERROR_OUT_OF_MEMORY";
    case RTC_ERROR_UNSUPPORTED_CPU: return "RTC_ERROR_UNSUPPORTED_CPU";
    case RTC_ERROR_CANCELLED: return "RTC_ERROR_CANCELLED";
  }
  return "RTC_ERROR_?";
}

constexpr int kTile = 4;  // 4x4 pixels = one 16-ray packet

// Embree asks for "flush to zero" and "denormals are zero" on every thread that traces rays:
// denormal arithmetic in traversal is many times slower. The guard sets both for the scope of one
// task and restores the thread's previous mode, so code outside the ray casts is unaffected.
class DenormalsOffGuard {
 public:
  DenormalsOffGuard() : saved_(_mm_getcsr()) {
    _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
    _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
  }
  ~DenormalsOffGuard() { _mm_setcsr(saved_); }
  DenormalsOffGuard(const DenormalsOffGuard&) = delete;
  DenormalsOffGuard& operator=(const DenormalsOffGuard&) = delete;

 private:
  unsigned int saved_;
};

// The world ray of pixel (col, row): origin o, direction dir_c + col dir_col + row dir_row
// (linear in col and row: R ((col - cx)/fx, (row - cy)/fy, 1), so z along the axis is the ray t).
struct PixelRays {
  Eigen::Vector3f o, dir_col, dir_row, dir_c;
  PixelRays(const Intrinsics& K, const Isometry3d& T_W_C) {
    const Eigen::Matrix3f R = T_W_C.linear().cast<float>();
    o = T_W_C.translation().cast<float>();
    dir_col = R.col(0) * static_cast<float>(1.0 / K.fx);
    dir_row = R.col(1) * static_cast<float>(1.0 / K.fy);
    dir_c = R.col(2) - dir_col * static_cast<float>(K.cx) - dir_row * static_cast<float>(K.cy);
  }
  // The direction of one pixel, computed as render() computes it for the tiles (from the tile's
  // corner), so that every cast of a pixel is the same ray bit for bit.
  Eigen::Vector3f dir(std::uint32_t col, std::uint32_t row) const {
    const std::uint32_t col0 = col - col % kTile, row0 = row - row % kTile;
    const Eigen::Vector3f d0 = dir_c + dir_col * static_cast<float>(col0) + dir_row * static_cast<float>(row0);
    const float kc = static_cast<float>(col - col0), kr = static_cast<float>(row - row0);
    return {d0.x() + dir_col.x() * kc + dir_row.x() * kr, d0.y() + dir_col.y() * kc + dir_row.y() * kr,
            d0.z() + dir_col.z() * kc + dir_row.z() * kr};
  }
};

// The fields of a 16-ray packet that no cast changes: origin, tnear 0, time, mask, id, flags
// (Embree only writes tfar and the hit).
void initPacket(RTCRayHit16& rh, const Eigen::Vector3f& o) {
  for (int k = 0; k < 16; ++k) {
    rh.ray.org_x[k] = o.x();
    rh.ray.org_y[k] = o.y();
    rh.ray.org_z[k] = o.z();
    rh.ray.tnear[k] = 0.0f;
    rh.ray.time[k] = 0.0f;
    rh.ray.mask[k] = 0xFFFFFFFFu;  // Debian's Embree is built with ray masks
    rh.ray.id[k] = static_cast<unsigned>(k);
    rh.ray.flags[k] = 0;
  }
}

struct Object {
  RTCGeometry geom = nullptr;   // the triangle geometry
  // Hideable scenes: 1 per hidden primitive (heap-held so the filter's user pointer stays valid
  // when the object list grows).
  std::unique_ptr<std::vector<std::uint8_t>> hidden;
  std::size_t num_hidden = 0;
  bool filtered = false;        // the hidden-triangle filter is set on geom
  bool refit = false;           // its BVH is refitted when its vertices move (updateVertices)
  bool shared = false;          // Embree reads the caller's arrays (addMeshShared)
  const float* vertices = nullptr;          // geom's buffers, for the point queries' callback
  const std::uint32_t* triangles = nullptr;
  RTCScene child = nullptr;     // kInstanced: its own scene
  RTCGeometry inst = nullptr;   // kInstanced: the instance in the top-level scene
  std::size_t num_vertices = 0;
  std::size_t num_triangles = 0;
  bool enabled = true;
  bool attached = false;
};

// Closest point on triangle (a, b, c) to p (Ericson, Real-Time Collision Detection, 5.1.5).
Vec3f closestOnTriangle(const Vec3f& p, const Vec3f& a, const Vec3f& b, const Vec3f& c) {
  const Vec3f ab = b - a, ac = c - a, ap = p - a;
  const float d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Vec3f bp = p - b;
  const float d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const float vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + ab * (d1 / (d1 - d3));
  const Vec3f cp = p - c;
  const float d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const float vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + ac * (d2 / (d2 - d6));
  const float va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
  const float denom = 1.0f / (va + vb + vc);
  return a + ab * (vb * denom) + ac * (vc * denom);
}

// Filter function of hideable geometries: hits on hidden primitives are rejected, so the ray
// goes on to the next surface.
void hiddenFilter(const RTCFilterFunctionNArguments* args) {
  const auto* hidden = static_cast<const std::vector<std::uint8_t>*>(args->geometryUserPtr);
  if (!hidden || hidden->empty()) return;
  for (unsigned i = 0; i < args->N; ++i) {
    if (args->valid[i] != -1) continue;
    const unsigned prim = RTCHitN_primID(args->hit, args->N, i);
    if (prim < hidden->size() && (*hidden)[prim]) args->valid[i] = 0;
  }
}

struct PointQueryState {
  const std::vector<Object>* objects;
  bool instanced;
  ClosestPoint best;
};

bool pointQueryCallback(RTCPointQueryFunctionArguments* args) {
  auto* st = static_cast<PointQueryState*>(args->userPtr);
  std::uint32_t obj_id = args->geomID;
  if (st->instanced) obj_id = args->context->instID[0];
  if (obj_id >= st->objects->size()) return false;
  const Object& obj = (*st->objects)[obj_id];
  if (obj.hidden && args->primID < obj.hidden->size() && (*obj.hidden)[args->primID]) return false;
  const float* v = obj.vertices;
  const std::uint32_t* t = obj.triangles + 3 * static_cast<std::size_t>(args->primID);
  auto vert = [&](std::uint32_t i) { return Vec3f(v[3 * i], v[3 * i + 1], v[3 * i + 2]); };
  const Vec3f p(args->query->x, args->query->y, args->query->z);
  const Vec3f q = closestOnTriangle(p, vert(t[0]), vert(t[1]), vert(t[2]));
  const float d = (q - p).norm();
  if (d < args->query->radius) {
    args->query->radius = d;
    st->best.found = true;
    st->best.distance_m = d;
    st->best.point_W = q;
    st->best.object_id = obj_id;
    return true;
  }
  return false;
}

}  // namespace

struct RayScene::Impl {
  Layout layout;
  BuildQuality quality;
  bool hideable = false;
  bool compact = false;
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  std::vector<Object> objects;
  bool dirty = true;
  bool transformed = false;  // some instance has a non-identity transform (setTransform)
  // Errors from the callback are stored here and raised by check() after the call returns.
  mutable std::mutex error_mutex;
  mutable RTCError error_code = RTC_ERROR_NONE;
  mutable std::string error_message;
  // Bytes Embree holds for this scene (its buffers, BVHs and build blocks), summed by the device's
  // memory monitor: positive on an allocation, negative on a release.
  std::atomic<std::int64_t> embree_bytes{0};

  static bool onMemory(void* user, ssize_t bytes, bool /*post*/) {
    static_cast<Impl*>(user)->embree_bytes.fetch_add(static_cast<std::int64_t>(bytes), std::memory_order_relaxed);
    return true;
  }

  static void onError(void* user, RTCError code, const char* str) {
    auto* self = static_cast<Impl*>(user);
    std::lock_guard<std::mutex> lock(self->error_mutex);
    if (self->error_code == RTC_ERROR_NONE) {
      self->error_code = code;
      self->error_message = str ? str : "";
    }
  }

  void check(const char* call) const {
    std::lock_guard<std::mutex> lock(error_mutex);
    if (error_code != RTC_ERROR_NONE) {
      std::string msg = std::string("Embree error in ") + call + ": " + errorName(error_code) +
                        (error_message.empty() ? "" : " (" + error_message + ")");
      error_code = RTC_ERROR_NONE;
      error_message.clear();
      throw EmbreeError(msg + "; hint: check the mesh for NaN coordinates or invalid indices");
    }
  }

  RTCBuildQuality rtcQuality() const {
    switch (quality) {
      case BuildQuality::kLow: return RTC_BUILD_QUALITY_LOW;
      case BuildQuality::kHigh: return RTC_BUILD_QUALITY_HIGH;
      default: return RTC_BUILD_QUALITY_MEDIUM;
    }
  }

  RTCGeometry makeTriangles(const TriangleMesh& mesh, bool& shared) {
    // Indices are checked before Embree owns anything, so a bad mesh leaks no geometry.
    const std::uint32_t n_vert = static_cast<std::uint32_t>(mesh.vertices_W.size());
    for (std::size_t i = 0; i < mesh.triangles.size(); ++i)
      for (int k = 0; k < 3; ++k)
        if (mesh.triangles[i][k] >= n_vert)
          throw EmbreeError("triangle " + std::to_string(i) + " references vertex " + std::to_string(mesh.triangles[i][k]) +
                            " of " + std::to_string(n_vert) + "; expected indices below the vertex count");
    RTCGeometry g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
    check("rtcNewGeometry");
    try {
      shared = shared && mesh.vertices_W.capacity() >= mesh.vertices_W.size() + 2 && !mesh.triangles.empty();
      if (shared)
        shareTriangles(g, mesh);
      else
        fillTriangles(g, mesh);
    } catch (...) {
      rtcReleaseGeometry(g);
      throw;
    }
    return g;
  }

  // The mesh's own arrays as Embree's buffers: no copy. Its vertex array's capacity covers the 16
  // bytes past the last vertex that Embree's vector loads read.
  void shareTriangles(RTCGeometry g, const TriangleMesh& mesh) {
    rtcSetSharedGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, mesh.vertices_W.data(), 0, 3 * sizeof(float),
                               mesh.vertices_W.size());
    rtcSetSharedGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, mesh.triangles.data(), 0,
                               3 * sizeof(std::uint32_t), mesh.triangles.size());
    check("rtcSetSharedGeometryBuffer");
    rtcSetGeometryBuildQuality(g, rtcQuality());
  }

  void fillTriangles(RTCGeometry g, const TriangleMesh& mesh) {
    static_assert(sizeof(std::array<std::uint32_t, 3>) == 3 * sizeof(std::uint32_t), "triangles are packed index triples");
    const std::size_t nv = std::max<std::size_t>(mesh.vertices_W.size(), 1);
    const std::size_t nt = std::max<std::size_t>(mesh.triangles.size(), 1);
    // Embree allocates these buffers itself, padded so 16-byte loads past the end are safe.
    auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0,
                                                          RTC_FORMAT_FLOAT3, 3 * sizeof(float), nv));
    auto* idx = static_cast<std::uint32_t*>(rtcSetNewGeometryBuffer(
        g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(std::uint32_t), nt));
    check("rtcSetNewGeometryBuffer");
    if (mesh.triangles.empty()) {
      // One degenerate (zero-area) placeholder triangle: never hit.
      v[0] = v[1] = v[2] = 0.f;
      idx[0] = idx[1] = idx[2] = 0;
    } else {
      std::memcpy(v, mesh.vertices_W.data(), mesh.vertices_W.size() * 3 * sizeof(float));
      std::memcpy(idx, mesh.triangles.data(), mesh.triangles.size() * 3 * sizeof(std::uint32_t));
    }
    rtcSetGeometryBuildQuality(g, rtcQuality());
  }

  void build(Object& obj, const TriangleMesh& mesh, std::uint32_t id, bool share = false) {
    obj.geom = makeTriangles(mesh, share);
    obj.shared = share;
    obj.vertices = static_cast<const float*>(rtcGetGeometryBufferData(obj.geom, RTC_BUFFER_TYPE_VERTEX, 0));
    obj.triangles = static_cast<const std::uint32_t*>(rtcGetGeometryBufferData(obj.geom, RTC_BUFFER_TYPE_INDEX, 0));
    if (hideable) {
      if (!obj.hidden) obj.hidden = std::make_unique<std::vector<std::uint8_t>>();
      obj.hidden->clear();
      obj.num_hidden = 0;
      rtcSetGeometryUserData(obj.geom, obj.hidden.get());
      obj.filtered = false;  // the filter is set at the first hidden triangle (hideTriangles)
    }
    rtcCommitGeometry(obj.geom);
    check("rtcCommitGeometry");
    obj.refit = false;
    obj.num_triangles = mesh.triangles.size();
    obj.num_vertices = mesh.triangles.empty() ? 0 : mesh.vertices_W.size();
    if (layout == Layout::kFlat) {
      rtcAttachGeometryByID(scene, obj.geom, id);
      check("rtcAttachGeometryByID");
    } else {
      obj.child = rtcNewScene(device);
      // Watertight intersection: MABDI's rays pass exactly through the map's own vertices when a
      // pose repeats, and must not slip between the triangles that share them.
      rtcSetSceneFlags(obj.child, compact ? RTC_SCENE_FLAG_ROBUST | RTC_SCENE_FLAG_COMPACT : RTC_SCENE_FLAG_ROBUST);
      rtcSetSceneBuildQuality(obj.child, rtcQuality());
      rtcAttachGeometry(obj.child, obj.geom);
      rtcCommitScene(obj.child);
      check("rtcCommitScene(child)");
      if (!obj.inst) {
        obj.inst = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_INSTANCE);
        check("rtcNewGeometry(instance)");
        const float identity[12] = {1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};
        rtcSetGeometryTransform(obj.inst, 0, RTC_FORMAT_FLOAT3X4_COLUMN_MAJOR, identity);
        rtcSetGeometryInstancedScene(obj.inst, obj.child);
        rtcCommitGeometry(obj.inst);
        rtcAttachGeometryByID(scene, obj.inst, id);
        check("rtcAttachGeometryByID(instance)");
      } else {
        rtcSetGeometryInstancedScene(obj.inst, obj.child);
        rtcCommitGeometry(obj.inst);
        check("rtcSetGeometryInstancedScene");
      }
    }
    obj.attached = true;
    if (!obj.enabled) disable(obj);
  }

  RTCGeometry topGeometry(const Object& obj) const { return layout == Layout::kFlat ? obj.geom : obj.inst; }
  void disable(Object& obj) { rtcDisableGeometry(topGeometry(obj)); }

  // Release an object's triangles (and child scene); the instance is kept so its id stays put.
  void releaseContent(Object& obj, std::uint32_t id) {
    if (layout == Layout::kFlat && obj.attached) {
      rtcDetachGeometry(scene, id);
      obj.attached = false;
    }
    if (obj.geom) rtcReleaseGeometry(obj.geom);
    if (obj.child) rtcReleaseScene(obj.child);
    obj.geom = nullptr;
    obj.child = nullptr;
    obj.vertices = nullptr;
    obj.triangles = nullptr;
    check("release");
  }

  void releaseAll() {
    for (std::uint32_t id = 0; id < objects.size(); ++id) {
      Object& obj = objects[id];
      releaseContent(obj, id);
      if (obj.inst) {
        rtcDetachGeometry(scene, id);
        rtcReleaseGeometry(obj.inst);
        obj.inst = nullptr;
      }
    }
    objects.clear();
    check("clear");
  }
};

void RayScene::setCompact(bool compact) { impl_->compact = compact; }

RayScene::RayScene(Layout layout, BuildQuality quality, bool hideable) : impl_(std::make_unique<Impl>()) {
  impl_->layout = layout;
  impl_->quality = quality;
  impl_->hideable = hideable;
  impl_->device = rtcNewDevice(nullptr);
  if (!impl_->device)
    throw EmbreeError(std::string("rtcNewDevice failed: ") + errorName(rtcGetDeviceError(nullptr)) +
                      "; hint: the CPU may lack SSE2 or Embree may be misinstalled");
  rtcSetDeviceErrorFunction(impl_->device, &Impl::onError, impl_.get());
  rtcSetDeviceMemoryMonitorFunction(impl_->device, &Impl::onMemory, impl_.get());
  impl_->scene = rtcNewScene(impl_->device);
  impl_->check("rtcNewScene");
  // Watertight traversal where rays may pass through the scene's own vertices (MABDI's map).
  // The instanced top level is recommitted after every change (MABDI: every frame): the dynamic
  // flag selects Embree's faster rebuild for it (bunnies_noise append stage 5.1 -> 3.8 ms).
  if (layout == Layout::kInstanced) rtcSetSceneFlags(impl_->scene, RTC_SCENE_FLAG_ROBUST | RTC_SCENE_FLAG_DYNAMIC);
  // A flat scene of low quality is built once and queried a while (a final mesh's quality and
  // pictures): the dynamic flag selects Embree's Morton builder and compact its smaller nodes.
  // Append's 17.9 M faces build in 1.3 s instead of 3.2 s, and point queries take no longer.
  if (layout == Layout::kFlat && quality == BuildQuality::kLow)
    rtcSetSceneFlags(impl_->scene, RTC_SCENE_FLAG_DYNAMIC | RTC_SCENE_FLAG_COMPACT);
  rtcSetSceneBuildQuality(impl_->scene, layout == Layout::kInstanced ? RTC_BUILD_QUALITY_MEDIUM
                                                                     : impl_->rtcQuality());
}

RayScene::~RayScene() {
  if (!impl_) return;
  try {
    impl_->releaseAll();
  } catch (...) {
  }
  if (impl_->scene) rtcReleaseScene(impl_->scene);
  if (impl_->device) rtcReleaseDevice(impl_->device);
}

std::size_t RayScene::embreeBytes() const {
  const std::int64_t b = impl_->embree_bytes.load(std::memory_order_relaxed);
  return b > 0 ? static_cast<std::size_t>(b) : 0;
}

std::uint32_t RayScene::addMesh(const TriangleMesh& mesh) { return addMesh(mesh, false); }

std::uint32_t RayScene::addMeshShared(const TriangleMesh& mesh) { return addMesh(mesh, true); }

std::uint32_t RayScene::addMesh(const TriangleMesh& mesh, bool share) {
  const auto id = static_cast<std::uint32_t>(impl_->objects.size());
  impl_->objects.emplace_back();
  try {
    impl_->build(impl_->objects.back(), mesh, id, share);
  } catch (...) {
    impl_->objects.pop_back();
    throw;
  }
  impl_->dirty = true;
  return id;
}

void RayScene::replaceMesh(std::uint32_t object_id, const TriangleMesh& mesh) {
  if (object_id >= impl_->objects.size())
    throw Error("RayScene::replaceMesh: object id " + std::to_string(object_id) +
                " does not exist (expected an id below " + std::to_string(impl_->objects.size()) + ")");
  Object& obj = impl_->objects[object_id];
  impl_->releaseContent(obj, object_id);
  impl_->build(obj, mesh, object_id);
  impl_->dirty = true;
}

void RayScene::hideTriangles(std::uint32_t object_id, const std::vector<std::uint32_t>& prims) {
  if (!impl_->hideable)
    throw Error("RayScene::hideTriangles on a scene made without hideable = true; hint: construct it hideable");
  if (object_id >= impl_->objects.size())
    throw Error("RayScene::hideTriangles: object id " + std::to_string(object_id) + " does not exist (expected an id below " +
                std::to_string(impl_->objects.size()) + ")");
  Object& obj = impl_->objects[object_id];
  auto& h = *obj.hidden;
  if (h.size() < obj.num_triangles) h.resize(obj.num_triangles, 0);
  for (std::uint32_t p : prims) {
    if (p >= obj.num_triangles)
      throw Error("RayScene::hideTriangles: primitive " + std::to_string(p) + " of object " + std::to_string(object_id) +
                  " with " + std::to_string(obj.num_triangles) + " triangles");
    obj.num_hidden += h[p] ? 0 : 1;
    h[p] = 1;
  }
  // Every candidate hit of a filtered geometry calls the filter, so only geometries with hidden
  // triangles get one; setting it re-commits this object's own scene only.
  if (obj.num_hidden > 0 && !obj.filtered) installHideFilter(object_id);
}

void RayScene::installHideFilter(std::uint32_t object_id) {
  if (!impl_->hideable) throw Error("RayScene::installHideFilter on a scene made without hideable = true");
  if (object_id >= impl_->objects.size()) throw Error("RayScene::installHideFilter: object id " + std::to_string(object_id) + " does not exist");
  Object& obj = impl_->objects[object_id];
  if (obj.filtered) return;
  rtcSetGeometryIntersectFilterFunction(obj.geom, &hiddenFilter);
  rtcSetGeometryOccludedFilterFunction(obj.geom, &hiddenFilter);
  rtcCommitGeometry(obj.geom);
  impl_->check("rtcCommitGeometry(filter)");
  if (obj.child) {
    rtcCommitScene(obj.child);
    impl_->check("rtcCommitScene(child)");
  }
  obj.filtered = true;
  impl_->dirty = true;
}

std::size_t RayScene::numHidden(std::uint32_t object_id) const {
  return object_id < impl_->objects.size() ? impl_->objects[object_id].num_hidden : 0;
}

RayScene::MeshView RayScene::meshView(std::uint32_t object_id) const {
  if (object_id >= impl_->objects.size())
    throw Error("RayScene::meshView: object id " + std::to_string(object_id) + " does not exist");
  const Object& obj = impl_->objects[object_id];
  MeshView v;
  if (!obj.geom || obj.num_triangles == 0) return v;
  v.vertices_xyz = static_cast<const float*>(rtcGetGeometryBufferData(obj.geom, RTC_BUFFER_TYPE_VERTEX, 0));
  v.triangles = static_cast<const std::uint32_t*>(rtcGetGeometryBufferData(obj.geom, RTC_BUFFER_TYPE_INDEX, 0));
  v.num_vertices = obj.num_vertices;
  v.num_triangles = obj.num_triangles;
  return v;
}

void RayScene::updateVertices(std::uint32_t object_id, const std::vector<std::uint32_t>& local,
                              const std::vector<Vec3f>& positions) {
  if (object_id >= impl_->objects.size())
    throw Error("RayScene::updateVertices: object id " + std::to_string(object_id) + " does not exist");
  if (local.size() != positions.size())
    throw Error("RayScene::updateVertices: " + std::to_string(local.size()) + " indices but " + std::to_string(positions.size()) +
                " positions (expected one each)");
  Object& obj = impl_->objects[object_id];
  if (!obj.geom || local.empty()) return;
  if (obj.shared)
    throw Error("RayScene::updateVertices: object " + std::to_string(object_id) +
                " reads the caller's mesh (addMeshShared); hint: add it with addMesh to move its vertices");
  auto* v = static_cast<float*>(rtcGetGeometryBufferData(obj.geom, RTC_BUFFER_TYPE_VERTEX, 0));
  for (std::size_t k = 0; k < local.size(); ++k) {
    if (local[k] >= obj.num_vertices)
      throw Error("RayScene::updateVertices: vertex " + std::to_string(local[k]) + " of object " + std::to_string(object_id) +
                  " with " + std::to_string(obj.num_vertices) + " vertices");
    std::memcpy(v + 3 * static_cast<std::size_t>(local[k]), positions[k].data(), 3 * sizeof(float));
  }
  rtcUpdateGeometryBuffer(obj.geom, RTC_BUFFER_TYPE_VERTEX, 0);
  if (!obj.refit) {
    // Embree refits a geometry's own BVH (RTC_BUILD_QUALITY_REFIT) when its scene is built with low
    // quality, which gives every geometry a BVH of its own under the scene's.
    rtcSetGeometryBuildQuality(obj.geom, RTC_BUILD_QUALITY_REFIT);
    if (obj.child) {
      rtcSetSceneBuildQuality(obj.child, RTC_BUILD_QUALITY_LOW);
      rtcSetSceneFlags(obj.child, RTC_SCENE_FLAG_ROBUST | RTC_SCENE_FLAG_DYNAMIC | (impl_->compact ? RTC_SCENE_FLAG_COMPACT : RTC_SCENE_FLAG_NONE));
    }
    obj.refit = true;
  }
  rtcCommitGeometry(obj.geom);
  impl_->check("rtcCommitGeometry(vertices)");
  if (obj.child) {
    rtcCommitScene(obj.child);
    impl_->check("rtcCommitScene(child, vertices)");
  }
  impl_->dirty = true;
}

void RayScene::clearObject(std::uint32_t object_id) {
  if (object_id >= impl_->objects.size())
    throw Error("RayScene::clearObject: object id " + std::to_string(object_id) + " does not exist (expected an id below " +
                std::to_string(impl_->objects.size()) + ")");
  Object& obj = impl_->objects[object_id];
  if (obj.inst) {
    rtcDetachGeometry(impl_->scene, object_id);
    rtcReleaseGeometry(obj.inst);
    obj.inst = nullptr;
  }
  impl_->releaseContent(obj, object_id);
  obj.num_triangles = obj.num_vertices = 0;
  if (obj.hidden) obj.hidden->clear();
  obj.num_hidden = 0;
  obj.filtered = false;
  impl_->dirty = true;
}

void RayScene::setEnabled(std::uint32_t object_id, bool enabled) {
  if (object_id >= impl_->objects.size())
    throw Error("RayScene::setEnabled: object id " + std::to_string(object_id) + " does not exist");
  Object& obj = impl_->objects[object_id];
  if (obj.enabled == enabled) return;
  obj.enabled = enabled;
  if (enabled)
    rtcEnableGeometry(impl_->topGeometry(obj));
  else
    rtcDisableGeometry(impl_->topGeometry(obj));
  impl_->check("rtcEnableGeometry");
  impl_->dirty = true;
}

bool RayScene::isEnabled(std::uint32_t object_id) const {
  return object_id < impl_->objects.size() && impl_->objects[object_id].enabled;
}

void RayScene::commit() {
  if (!impl_->dirty) return;
  rtcCommitScene(impl_->scene);
  impl_->check("rtcCommitScene");
  impl_->dirty = false;
}

void RayScene::setTransform(std::uint32_t object_id, const Isometry3d& T_W_O) {
  if (impl_->layout != Layout::kInstanced)
    throw Error("RayScene::setTransform on a flat scene; hint: construct it with Layout::kInstanced");
  if (object_id >= impl_->objects.size())
    throw Error("RayScene::setTransform: object id " + std::to_string(object_id) + " does not exist");
  Object& obj = impl_->objects[object_id];
  if (!obj.inst) throw Error("RayScene::setTransform: object " + std::to_string(object_id) + " was cleared");
  float m[12];  // 3x4, column major
  for (int c = 0; c < 3; ++c)
    for (int r = 0; r < 3; ++r) m[3 * c + r] = static_cast<float>(T_W_O.linear()(r, c));
  for (int r = 0; r < 3; ++r) m[9 + r] = static_cast<float>(T_W_O.translation()(r));
  rtcSetGeometryTransform(obj.inst, 0, RTC_FORMAT_FLOAT3X4_COLUMN_MAJOR, m);
  rtcCommitGeometry(obj.inst);
  impl_->check("rtcSetGeometryTransform");
  if (!T_W_O.isApprox(Isometry3d::Identity(), 0.0)) impl_->transformed = true;
  impl_->dirty = true;
}

void RayScene::visibleFrom(const Vec3d& origin_W, const std::vector<Vec3f>& targets_W, float end_eps_m,
                           std::vector<std::uint8_t>& out) const {
  if (impl_->dirty) throw Error("RayScene::visibleFrom called before commit()");
  out.assign(targets_W.size(), 0);
  const Vec3f o = origin_W.cast<float>();
  RTCScene scene = impl_->scene;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, targets_W.size(), 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    const DenormalsOffGuard denormals_off;
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const Vec3f d = targets_W[i] - o;
      const float len = d.norm();
      if (!(len > end_eps_m)) {
        out[i] = 1;
        continue;
      }
      alignas(16) RTCRay ray;
      ray.org_x = o.x();
      ray.org_y = o.y();
      ray.org_z = o.z();
      ray.dir_x = d.x() / len;
      ray.dir_y = d.y() / len;
      ray.dir_z = d.z() / len;
      ray.tnear = 0.0f;
      ray.tfar = len - end_eps_m;
      ray.time = 0.0f;
      ray.mask = 0xFFFFFFFFu;  // Debian's Embree is built with ray masks
      ray.id = 0;
      ray.flags = 0;
      rtcOccluded1(scene, &ctx, &ray);
      out[i] = ray.tfar >= 0.0f ? 1 : 0;  // Embree sets tfar to -inf when occluded
    }
  });
  impl_->check("rtcOccluded1");
}

void RayScene::clear() {
  impl_->releaseAll();
  impl_->transformed = false;
  impl_->dirty = true;
}

std::size_t RayScene::numObjects() const { return impl_->objects.size(); }

std::size_t RayScene::numLiveObjects() const {
  std::size_t n = 0;
  for (const auto& o : impl_->objects) n += o.geom != nullptr && o.num_triangles > 0;
  return n;
}

std::size_t RayScene::numTriangles() const {
  std::size_t n = 0;
  for (const auto& o : impl_->objects) n += o.num_triangles;
  return n;
}

void RayScene::render(const Intrinsics& K, const Isometry3d& T_W_C, RayHits& out, bool want_ids,
                      bool clip_to_range, const std::vector<float>* ray_max_t,
                      const std::vector<float>* ray_continue_t) const {
  if (impl_->dirty)
    throw Error("RayScene::render called before commit(); hint: call commit() after changing objects");
  const int W = K.width_px, H = K.height_px;
  if (out.depth.width_px != W || out.depth.height_px != H) out.depth = DepthImage(W, H);
  const bool want_bary = want_ids && out.fill_barycentrics;
  if (want_ids) {  // every pixel is written below
    out.object_id.resize(K.numPixels());
    out.prim_id.resize(K.numPixels());
  }
  if (want_bary) {
    out.bary_u.resize(K.numPixels());
    out.bary_v.resize(K.numPixels());
  }
  const PixelRays pr(K, T_W_C);
  const Eigen::Vector3f &dir_col = pr.dir_col, &dir_row = pr.dir_row, &dir_c = pr.dir_c;
  const float zmin = static_cast<float>(K.min_depth_m), zmax = static_cast<float>(K.max_depth_m);
  // With range clipping, nothing beyond the far limit can be valid: stop the rays there (a ray
  // that would hit farther reports a miss, which is invalid all the same).
  const float tfar = clip_to_range ? zmax * 1.0001f : std::numeric_limits<float>::infinity();
  const float* max_t = ray_max_t && ray_max_t->size() == K.numPixels() ? ray_max_t->data() : nullptr;
  const float* cont_t = max_t && ray_continue_t && ray_continue_t->size() == K.numPixels() ? ray_continue_t->data() : nullptr;
  const int tiles_x = (W + kTile - 1) / kTile, tiles_y = (H + kTile - 1) / kTile;
  const bool instanced = impl_->layout == Layout::kInstanced;
  RTCScene scene = impl_->scene;
  float* depth = out.depth.depth_m.data();
  std::uint32_t* obj_ids = want_ids ? out.object_id.data() : nullptr;
  std::uint32_t* prim_ids = want_ids ? out.prim_id.data() : nullptr;
  float* bu = want_bary ? out.bary_u.data() : nullptr;
  float* bv = want_bary ? out.bary_v.data() : nullptr;

  tbb::parallel_for(tbb::blocked_range2d<int>(0, tiles_y, 0, tiles_x),
                    [&](const tbb::blocked_range2d<int>& r) {
    const DenormalsOffGuard denormals_off;
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    alignas(64) RTCRayHit16 rh;
    alignas(64) int valid[16];
    alignas(64) int valid_on[16];  // the rays that go on past their first end
    initPacket(rh, pr.o);  // once per task
    alignas(64) float kc[16], kr[16];  // column and row offsets of the 16 pixels of a tile
    for (int k = 0; k < 16; ++k) {
      kc[k] = static_cast<float>(k & 3);
      kr[k] = static_cast<float>(k >> 2);
    }
    for (int ty = r.rows().begin(); ty < r.rows().end(); ++ty) {
      for (int tx = r.cols().begin(); tx < r.cols().end(); ++tx) {
        const int col0 = tx * kTile, row0 = ty * kTile;
        const bool full = col0 + kTile <= W && row0 + kTile <= H;
        const Eigen::Vector3f d0 = dir_c + dir_col * static_cast<float>(col0) + dir_row * static_cast<float>(row0);
        for (int k = 0; k < 16; ++k) {
          rh.ray.dir_x[k] = d0.x() + dir_col.x() * kc[k] + dir_row.x() * kr[k];
          rh.ray.dir_y[k] = d0.y() + dir_col.y() * kc[k] + dir_row.y() * kr[k];
          rh.ray.dir_z[k] = d0.z() + dir_col.z() * kc[k] + dir_row.z() * kr[k];
          rh.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
          rh.hit.primID[k] = RTC_INVALID_GEOMETRY_ID;
          rh.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
        }
        bool any = true;
        if (full && !max_t) {
          for (int k = 0; k < 16; ++k) {
            valid[k] = -1;
            rh.ray.tfar[k] = tfar;
          }
        } else if (full) {
          // Per-pixel ray ends; a pixel with none casts no ray.
          int n_valid = 0;
          for (int rr = 0; rr < kTile; ++rr) {
            const float* mt = max_t + static_cast<std::size_t>(row0 + rr) * W + col0;
            for (int cc = 0; cc < kTile; ++cc) {
              const int k = rr * kTile + cc;
              const float t_end = mt[cc];
              valid[k] = t_end > 0.0f ? -1 : 0;
              rh.ray.tfar[k] = t_end > 0.0f ? std::min(t_end, tfar) : 0.0f;
              n_valid += t_end > 0.0f;
            }
          }
          any = n_valid > 0;
        } else {
          any = false;
          for (int k = 0; k < 16; ++k) {
            const int col = col0 + (k & 3), row = row0 + (k >> 2);
            const float t_end = col < W && row < H ? (max_t ? max_t[static_cast<std::size_t>(row) * W + col] : tfar) : 0.0f;
            const bool in = t_end > 0.0f;
            valid[k] = in ? -1 : 0;
            rh.ray.tfar[k] = in ? std::min(t_end, tfar) : 0.0f;
            any = any || in;
          }
        }
        if (!any) {
          for (int k = 0; k < 16; ++k) {
            const int col = col0 + (k & 3), row = row0 + (k >> 2);
            if (col >= W || row >= H) continue;
            const std::size_t p = static_cast<std::size_t>(row) * W + col;
            depth[p] = kInvalidDepth;
            if (obj_ids) obj_ids[p] = prim_ids[p] = RayHits::kNoHit;
          }
          continue;
        }
        rtcIntersect16(valid, scene, &ctx, &rh);
        bool missed = false;
        if (cont_t)
          for (int k = 0; k < 16; ++k) missed = missed || (valid[k] && rh.hit.geomID[k] == RTC_INVALID_GEOMETRY_ID);
        if (missed) {
          // The rays that met nothing up to their end go on from there, in one more cast of the
          // tile's packet while the nodes it just visited are in cache.
          bool again = false;
          for (int k = 0; k < 16; ++k) {
            const int col = col0 + (k & 3), row = row0 + (k >> 2);
            const float t_to = valid[k] && col < W && row < H ? cont_t[static_cast<std::size_t>(row) * W + col] : 0.0f;
            const bool go_on = valid[k] && rh.hit.geomID[k] == RTC_INVALID_GEOMETRY_ID && t_to > rh.ray.tfar[k];
            valid_on[k] = go_on ? -1 : 0;
            if (go_on) {
              rh.ray.tnear[k] = rh.ray.tfar[k];  // a miss leaves tfar at the ray's end
              rh.ray.tfar[k] = std::min(t_to, tfar);
              again = true;
            }
          }
          if (again) {
            rtcIntersect16(valid_on, scene, &ctx, &rh);
            for (int k = 0; k < 16; ++k) rh.ray.tnear[k] = 0.0f;
          }
        }
        if (full) {
          // Whole tile: branch-free depth (and ids) of the four rows.
          for (int rr = 0; rr < kTile; ++rr) {
            const std::size_t p0 = static_cast<std::size_t>(row0 + rr) * W + col0;
            for (int cc = 0; cc < kTile; ++cc) {
              const int k = rr * kTile + cc;
              const float z = rh.ray.tfar[k];
              const bool hit = valid[k] && rh.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
              const bool ok = hit && (!clip_to_range || (z >= zmin && z <= zmax));
              depth[p0 + cc] = ok ? z : kInvalidDepth;
              if (obj_ids) {
                obj_ids[p0 + cc] = hit ? (instanced ? rh.hit.instID[0][k] : rh.hit.geomID[k]) : RayHits::kNoHit;
                prim_ids[p0 + cc] = hit ? rh.hit.primID[k] : RayHits::kNoHit;
              }
              if (bu) {
                bu[p0 + cc] = rh.hit.u[k];
                bv[p0 + cc] = rh.hit.v[k];
              }
            }
          }
          continue;
        }
        for (int k = 0; k < 16; ++k) {
          const int col = col0 + (k & 3), row = row0 + (k >> 2);
          if (col >= W || row >= H) continue;
          const std::size_t p = static_cast<std::size_t>(row) * W + col;
          const bool hit = valid[k] && rh.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
          float z = hit ? rh.ray.tfar[k] : kInvalidDepth;
          if (hit && clip_to_range && (z < zmin || z > zmax)) z = kInvalidDepth;
          depth[p] = z;
          if (obj_ids) {
            obj_ids[p] = hit ? (instanced ? rh.hit.instID[0][k] : rh.hit.geomID[k]) : RayHits::kNoHit;
            prim_ids[p] = hit ? rh.hit.primID[k] : RayHits::kNoHit;
          }
          if (bu) {
            bu[p] = rh.hit.u[k];
            bv[p] = rh.hit.v[k];
          }
        }
      }
    }
  });
  impl_->check("rtcIntersect16");
}

double RayScene::layers(const Intrinsics& K, const Isometry3d& T_W_C, int stride_px, float window_m, float min_gap_m,
                        std::size_t* rays) const {
  const int stride = std::max(1, stride_px);
  std::vector<std::uint32_t> px;
  for (int row = 0; row < K.height_px; row += stride)
    for (int col = 0; col < K.width_px; col += stride) px.push_back(static_cast<std::uint32_t>(row * K.width_px + col));
  PixelHits hits;
  std::vector<float> t_near(px.size(), static_cast<float>(K.min_depth_m)), t_far(px.size(), static_cast<float>(K.max_depth_m));
  castPixels(K, T_W_C, px, t_near, t_far, hits);
  // The rays that hit, with the end of their window; then the next surface along each, until none.
  std::vector<std::uint32_t> live, live_px;
  std::vector<float> end;
  for (std::size_t i = 0; i < px.size(); ++i) {
    if (!isValidDepth(hits.depth_m[i])) continue;
    live.push_back(static_cast<std::uint32_t>(i));
    live_px.push_back(px[i]);
    end.push_back(hits.depth_m[i] + window_m);
  }
  const std::size_t n_rays = live.size();
  if (rays) *rays = n_rays;
  if (n_rays == 0) return 0.0;
  std::size_t surfaces = n_rays;
  std::vector<float> from(n_rays);
  for (std::size_t j = 0; j < n_rays; ++j) from[j] = hits.depth_m[live[j]];
  for (int pass = 0; pass < 16 && !live_px.empty(); ++pass) {
    std::vector<float> near(live_px.size());
    for (std::size_t j = 0; j < live_px.size(); ++j) near[j] = from[j] + min_gap_m;
    castPixels(K, T_W_C, live_px, near, end, hits);
    std::vector<std::uint32_t> next_px;
    std::vector<float> next_from, next_end;
    for (std::size_t j = 0; j < live_px.size(); ++j) {
      if (!isValidDepth(hits.depth_m[j])) continue;
      ++surfaces;
      next_px.push_back(live_px[j]);
      next_from.push_back(hits.depth_m[j]);
      next_end.push_back(end[j]);
    }
    live_px.swap(next_px);
    from.swap(next_from);
    end.swap(next_end);
  }
  return static_cast<double>(surfaces) / static_cast<double>(n_rays);
}

void RayScene::castPixels(const Intrinsics& K, const Isometry3d& T_W_C, const std::vector<std::uint32_t>& pixels,
                          const std::vector<float>& t_near, const std::vector<float>& t_far, PixelHits& out) const {
  if (impl_->dirty)
    throw Error("RayScene::castPixels called before commit(); hint: call commit() after changing objects");
  const std::size_t n = pixels.size();
  if (t_far.size() != n || (!t_near.empty() && t_near.size() != n))
    throw Error("RayScene::castPixels: " + std::to_string(n) + " pixels but " + std::to_string(t_near.size()) + " t_near and " +
                std::to_string(t_far.size()) + " t_far values (expected one each, t_near may be empty)");
  const std::size_t n_px = K.numPixels();
  for (std::uint32_t p : pixels)
    if (p >= n_px)
      throw Error("RayScene::castPixels: pixel index " + std::to_string(p) + " outside the " + std::to_string(K.width_px) + "x" +
                  std::to_string(K.height_px) + " image");
  out.depth_m.assign(n, kInvalidDepth);
  out.object_id.assign(n, RayHits::kNoHit);
  out.prim_id.assign(n, RayHits::kNoHit);
  if (n == 0) return;
  const int W = K.width_px;
  const PixelRays pr(K, T_W_C);
  const bool instanced = impl_->layout == Layout::kInstanced;
  RTCScene scene = impl_->scene;
  const std::size_t n_packets = (n + 15) / 16;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n_packets, 16), [&](const tbb::blocked_range<std::size_t>& r) {
    const DenormalsOffGuard denormals_off;
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    // Listed in raster order, a packet's pixels are neighbours along a row or two.
    ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    alignas(64) RTCRayHit16 rh;
    alignas(64) int valid[16];
    initPacket(rh, pr.o);
    for (std::size_t pk = r.begin(); pk < r.end(); ++pk) {
      const std::size_t i0 = pk * 16;
      for (int k = 0; k < 16; ++k) {
        const std::size_t i = i0 + k;
        rh.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
        rh.hit.primID[k] = RTC_INVALID_GEOMETRY_ID;
        rh.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
        if (i >= n) {
          valid[k] = 0;
          rh.ray.tnear[k] = 0.0f;
          rh.ray.tfar[k] = 0.0f;
          rh.ray.dir_x[k] = rh.ray.dir_y[k] = 0.0f;
          rh.ray.dir_z[k] = 1.0f;
          continue;
        }
        const std::uint32_t p = pixels[i];
        const Eigen::Vector3f d = pr.dir(p % W, p / W);
        rh.ray.dir_x[k] = d.x();
        rh.ray.dir_y[k] = d.y();
        rh.ray.dir_z[k] = d.z();
        const float t0 = t_near.empty() ? 0.0f : std::max(t_near[i], 0.0f);
        const float t1 = t_far[i];
        valid[k] = t1 > t0 ? -1 : 0;
        rh.ray.tnear[k] = t0;
        rh.ray.tfar[k] = valid[k] ? t1 : t0;
      }
      rtcIntersect16(valid, scene, &ctx, &rh);
      for (int k = 0; k < 16 && i0 + k < n; ++k) {
        if (!valid[k] || rh.hit.geomID[k] == RTC_INVALID_GEOMETRY_ID) continue;
        out.depth_m[i0 + k] = rh.ray.tfar[k];
        out.object_id[i0 + k] = instanced ? rh.hit.instID[0][k] : rh.hit.geomID[k];
        out.prim_id[i0 + k] = rh.hit.primID[k];
      }
    }
  });
  impl_->check("rtcIntersect16");
}

ClosestPoint RayScene::closestPoint(const Vec3f& p_W, float max_distance_m) const {
  if (impl_->dirty) throw Error("RayScene::closestPoint called before commit()");
  if (impl_->transformed)
    throw Error("RayScene::closestPoint on a scene with transformed instances; hint: query a flat scene of the placed meshes");
  alignas(16) RTCPointQuery q;
  q.x = p_W.x();
  q.y = p_W.y();
  q.z = p_W.z();
  q.time = 0.f;
  q.radius = max_distance_m;
  RTCPointQueryContext qctx;
  rtcInitPointQueryContext(&qctx);
  PointQueryState st{&impl_->objects, impl_->layout == Layout::kInstanced, {}};
  rtcPointQuery(impl_->scene, &q, &qctx, pointQueryCallback, &st);
  return st.best;
}

namespace detail {
void provokeEmbreeError(const RayScene& scene) {
  // Attaching a geometry under an id that is already taken is an invalid argument.
  RTCGeometry g = rtcNewGeometry(scene.impl_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  rtcAttachGeometryByID(scene.impl_->scene, g, 0);
  rtcAttachGeometryByID(scene.impl_->scene, g, 0);
  rtcReleaseGeometry(g);
  scene.impl_->check("rtcAttachGeometryByID");
}
}  // namespace detail

}  // namespace mabdi
