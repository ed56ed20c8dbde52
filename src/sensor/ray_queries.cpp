// The Embree wrapper's other queries: rays of chosen pixels between per-pixel bounds, visibility
// of points from an origin, the closest point on the scene.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>

#include "sensor/embree_scene.hpp"

namespace mabdi {
using namespace embree_detail;

namespace {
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
