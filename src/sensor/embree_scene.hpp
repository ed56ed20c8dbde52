#pragma once
// Private to the Embree wrapper's files (src/sensor/ray_*.cpp, the only includers of embree3/):
// the device's error and memory callbacks, a scene's objects, the packet helpers, and
// RayScene::Impl. ray_scene.cpp: building and updating the scene; ray_render.cpp: depth images and
// layers; ray_queries.cpp: rays of chosen pixels, visibility, closest points.
#include <embree3/rtcore.h>
#include <pmmintrin.h>
#include <xmmintrin.h>

#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "core/errors.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {
namespace embree_detail {

inline const char* errorName(RTCError code) {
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
inline void initPacket(RTCRayHit16& rh, const Eigen::Vector3f& o) {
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


}  // namespace embree_detail

struct RayScene::Impl {
  using Object = embree_detail::Object;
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
      std::string msg = std::string("Embree error in ") + call + ": " + embree_detail::errorName(error_code) +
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

  RTCGeometry makeTriangles(const TriangleMesh& mesh, bool& shared);

  // The mesh's own arrays as Embree's buffers: no copy. Its vertex array's capacity covers the 16
  // bytes past the last vertex that Embree's vector loads read.
  void shareTriangles(RTCGeometry g, const TriangleMesh& mesh);

  void fillTriangles(RTCGeometry g, const TriangleMesh& mesh);

  void build(Object& obj, const TriangleMesh& mesh, std::uint32_t id, bool share = false);

  RTCGeometry topGeometry(const Object& obj) const { return layout == Layout::kFlat ? obj.geom : obj.inst; }
  void disable(Object& obj) { rtcDisableGeometry(topGeometry(obj)); }

  // Release an object's triangles (and child scene); the instance is kept so its id stays put.
  void releaseContent(Object& obj, std::uint32_t id);

  void releaseAll();
};

}  // namespace mabdi
