// Test plugin: the built-in append mapper (baselines/append_mapper.hpp) behind the C ABI, as a
// user's C++ method would be. The ABI round trip: through it, a run must give the built-in's
// counts and PLY bytes exactly, and cost at most 1% of append's frame time (bench/bench_plugin.cpp).
#include <mabdi_bench/plugin.h>

#include <cstdio>
#include <exception>
#include <memory>
#include <string>
#include <vector>

#include "baselines/append_mapper.hpp"

namespace {

struct AppendAbi {
  std::unique_ptr<mabdi::AppendMapper> mapper;
  mabdi::Frame frame;                    // reused: the depth is copied into its buffer
  mabdi::FrameResult last;               // the names the result points at
  std::vector<mabdi_named_value> stages, counters;
  mabdi::TriangleMesh mesh;              // what extract_mesh hands out
};

int fail(char* error, std::size_t size, const std::exception& e) {
  std::snprintf(error, size, "%s", e.what());
  return 1;
}

void* create(const char* params_json, char* error, std::size_t error_size) {
  try {
    mabdi::AppendParams p;
    mabdi::paramsFromJson(p, mabdi::json::parse(params_json), "append_abi");
    p.validate();
    auto* m = new AppendAbi;
    m->mapper = std::make_unique<mabdi::AppendMapper>(p);
    return m;
  } catch (const std::exception& e) {
    fail(error, error_size, e);
    return nullptr;
  }
}

int integrate(void* map, const mabdi_frame* f, mabdi_frame_result* result, char* error, std::size_t error_size) {
  auto* m = static_cast<AppendAbi*>(map);
  try {
    mabdi::Frame& fr = m->frame;
    fr.index = f->index;
    fr.timestamp_s = f->timestamp_s;
    Eigen::Matrix4d T;
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) T(r, c) = f->T_W_C[4 * r + c];
    fr.T_W_C.matrix() = T;
    fr.K.width_px = f->camera.width_px;
    fr.K.height_px = f->camera.height_px;
    fr.K.fx = f->camera.fx, fr.K.fy = f->camera.fy, fr.K.cx = f->camera.cx, fr.K.cy = f->camera.cy;
    fr.K.min_depth_m = f->camera.min_depth_m, fr.K.max_depth_m = f->camera.max_depth_m;
    const int w = f->camera.width_px, h = f->camera.height_px;
    if (fr.depth.width_px != w || fr.depth.height_px != h) fr.depth = mabdi::DepthImage(w, h);
    for (int row = 0; row < h; ++row)
      std::copy(f->depth_m + row * f->row_stride_px, f->depth_m + row * f->row_stride_px + w, fr.depth.depth_m.begin() + row * w);
    m->last = m->mapper->integrate(fr);
    m->stages.clear();
    m->counters.clear();
    for (const auto& s : m->last.stages_ms) m->stages.push_back({s.first.c_str(), s.second});
    for (const auto& c : m->last.counters) m->counters.push_back({c.first.c_str(), c.second});
    result->stages_ms = m->stages.data();
    result->stage_count = static_cast<int32_t>(m->stages.size());
    result->counters = m->counters.data();
    result->counter_count = static_cast<int32_t>(m->counters.size());
    return 0;
  } catch (const std::exception& e) {
    return fail(error, error_size, e);
  }
}

int stats(void* map, mabdi_stats* s, char* error, std::size_t error_size) {
  try {
    const mabdi::MapStats st = static_cast<AppendAbi*>(map)->mapper->stats();
    auto count = [](const std::optional<std::size_t>& v) { return v ? static_cast<int64_t>(*v) : int64_t{-1}; };
    s->vertices = count(st.vertices);
    s->faces = count(st.faces);
    s->voxels = count(st.voxels);
    s->map_bytes = st.map_bytes;
    s->index_bytes = st.index_bytes;
    return 0;
  } catch (const std::exception& e) {
    return fail(error, error_size, e);
  }
}

int extract_mesh(void* map, mabdi_mesh* mesh, char* error, std::size_t error_size) {
  auto* m = static_cast<AppendAbi*>(map);
  try {
    m->mesh = m->mapper->extractMesh();
    mesh->vertices_W = m->mesh.vertices_W.empty() ? nullptr : m->mesh.vertices_W.front().data();
    mesh->vertex_count = m->mesh.vertices_W.size();
    mesh->triangles = m->mesh.triangles.empty() ? nullptr : m->mesh.triangles.front().data();
    mesh->triangle_count = m->mesh.triangles.size();
    return 0;
  } catch (const std::exception& e) {
    return fail(error, error_size, e);
  }
}

int reset(void* map, char* error, std::size_t error_size) {
  try {
    static_cast<AppendAbi*>(map)->mapper->reset();
    return 0;
  } catch (const std::exception& e) {
    return fail(error, error_size, e);
  }
}

void destroy(void* map) { delete static_cast<AppendAbi*>(map); }

const std::string& schema() {
  static const std::string s = [] {
    const mabdi::AppendParams d;
    return mabdi::json{{"discontinuity_m", {{"type", "number"}, {"default", d.discontinuity_m}, {"minimum", 0.0}}},
                       {"scale_by_z2", {{"type", "boolean"}, {"default", d.scale_by_z2}}}}
        .dump();
  }();
  return s;
}

}  // namespace

extern "C" MABDI_PLUGIN_EXPORT const mabdi_plugin* mabdi_bench_plugin(void) {
  static const mabdi_method method = {MABDI_PLUGIN_ABI_VERSION, sizeof(mabdi_method), "append_abi",
                                      "the built-in append mapper through the plugin ABI", schema().c_str(), create, integrate, stats,
                                      extract_mesh, nullptr, nullptr, reset, destroy};
  static const mabdi_plugin plugin = {MABDI_PLUGIN_ABI_VERSION, sizeof(mabdi_plugin), "append_abi", "1", 1, &method};
  return &plugin;
}
