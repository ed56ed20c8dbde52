// The Embree wrapper: the device and the scene it owns, its objects built, replaced, hidden,
// moved, enabled and committed (RAII; errors from the device's callback raised after each call).
#include <tbb/blocked_range.h>
#include "sensor/embree_version.hpp"
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cstring>

#include "sensor/embree_scene.hpp"

namespace mabdi {
using namespace embree_detail;

namespace {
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
}  // namespace

RTCGeometry RayScene::Impl::makeTriangles(const TriangleMesh& mesh, bool& shared) {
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
void RayScene::Impl::shareTriangles(RTCGeometry g, const TriangleMesh& mesh) {
  rtcSetSharedGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, mesh.vertices_W.data(), 0, 3 * sizeof(float),
                             mesh.vertices_W.size());
  rtcSetSharedGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, mesh.triangles.data(), 0,
                             3 * sizeof(std::uint32_t), mesh.triangles.size());
  check("rtcSetSharedGeometryBuffer");
  rtcSetGeometryBuildQuality(g, rtcQuality());
}

void RayScene::Impl::fillTriangles(RTCGeometry g, const TriangleMesh& mesh) {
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

void RayScene::Impl::build(Object& obj, const TriangleMesh& mesh, std::uint32_t id, bool share) {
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

// Release an object's triangles (and child scene); the instance is kept so its id stays put.
void RayScene::Impl::releaseContent(Object& obj, std::uint32_t id) {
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

void RayScene::Impl::releaseAll() {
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

std::string embreeVersion() { return RTC_VERSION_STRING; }
}  // namespace mabdi
