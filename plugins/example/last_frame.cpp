// A method plugin in 50 lines: the "map" is only the latest frame, every 4th pixel meshed on a grid
// (no triangle over a depth jump past max_jump_m). Build: see CMakeLists.txt here.
#include <mabdi_bench/plugin.h>
#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <vector>

struct LastFrame { double max_jump_m = 0.05; std::vector<float> xyz, z; std::vector<uint32_t> tri; };
static void* create(const char* params, char*, size_t) {  // params: the complete parameters as compact JSON
  auto* m = new LastFrame;
  if (const char* s = std::strstr(params, "\"max_jump_m\":")) m->max_jump_m = std::atof(s + 13);
  return m;
}
static int integrate(void* map, const mabdi_frame* f, mabdi_frame_result*, char*, size_t) {
  auto* m = static_cast<LastFrame*>(map);
  const uint32_t s = 4, w = (f->camera.width_px + s - 1) / s, h = (f->camera.height_px + s - 1) / s;
  const double* T = f->T_W_C;  // row-major camera-to-world
  m->xyz.clear(), m->z.clear(), m->tri.clear();
  for (uint32_t r = 0; r < h; ++r)
    for (uint32_t c = 0; c < w; ++c) {
      const double d = f->depth_m[r * s * f->row_stride_px + c * s], x = (c * s - f->camera.cx) / f->camera.fx * d,
                   y = (r * s - f->camera.cy) / f->camera.fy * d;
      for (int i = 0; i < 3; ++i) m->xyz.push_back(float(T[4 * i] * x + T[4 * i + 1] * y + T[4 * i + 2] * d + T[4 * i + 3]));
      m->z.push_back(float(d));
    }
  auto add = [m](uint32_t a, uint32_t b, uint32_t c) {
    const float lo = std::min({m->z[a], m->z[b], m->z[c]}), hi = std::max({m->z[a], m->z[b], m->z[c]});
    if (lo > 0 && hi - lo <= m->max_jump_m) m->tri.insert(m->tri.end(), {a, b, c});
  };
  for (uint32_t a = 0; a + w < w * h; ++a)
    if ((a + 1) % w) add(a, a + w, a + 1), add(a + 1, a + w, a + w + 1);
  return 0;
}
static int stats(void* map, mabdi_stats* s, char*, size_t) {
  auto* m = static_cast<LastFrame*>(map);
  s->vertices = int64_t(m->z.size()), s->faces = int64_t(m->tri.size() / 3);
  s->map_bytes = (m->xyz.capacity() + m->z.capacity() + m->tri.capacity()) * 4;
  return 0;
}
static int extract_mesh(void* map, mabdi_mesh* out, char*, size_t) {
  auto* m = static_cast<LastFrame*>(map);
  *out = {m->xyz.data(), m->z.size(), m->tri.data(), m->tri.size() / 3};
  return 0;
}
static void destroy(void* map) { delete static_cast<LastFrame*>(map); }

static const mabdi_method kMethod = {MABDI_PLUGIN_ABI_VERSION, sizeof(mabdi_method), "last_frame", "only the latest frame, meshed",
                                     R"({"max_jump_m": {"type": "number", "default": 0.05, "minimum": 0}})",
                                     create, integrate, stats, extract_mesh, nullptr, nullptr, nullptr, destroy};
static const mabdi_plugin kPlugin = {MABDI_PLUGIN_ABI_VERSION, sizeof(mabdi_plugin), "example", "1.0", 1, &kMethod};
extern "C" MABDI_PLUGIN_EXPORT const mabdi_plugin* mabdi_bench_plugin(void) { return &kPlugin; }
