/* Test plugin (C, to show the ABI compiles as C): methods that fail the way real code does.
 *   segfault_at: a segmentation fault when it integrates frame `frame`;
 *   loop_at:     an endless loop at frame `frame`;
 *   abort_at:    abort() at frame `frame`.
 * Before that frame each keeps one triangle 1 m in front of the first camera, so its cell has a
 * mesh. create() refuses a `frame` past 100000 (a plugin's own parameter check). */
#include <mabdi_bench/plugin.h>

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { kSegfault, kLoop, kAbort };

typedef struct faulty_map {
  int mode;
  long frame;
  int frames_seen;
  float vertices[9];
  uint32_t triangle[3];
} faulty_map;

static long read_frame(const char* json) {
  const char* p = strstr(json, "\"frame\"");
  if (!p) return 3;
  p = strchr(p, ':');
  return p ? strtol(p + 1, NULL, 10) : 3;
}

static void* create_mode(int mode, const char* params_json, char* error, size_t error_size) {
  const long frame = read_frame(params_json);
  if (frame > 100000) {
    snprintf(error, error_size, "frame %ld is past any run; expected at most 100000", frame);
    return NULL;
  }
  faulty_map* m = (faulty_map*)calloc(1, sizeof(faulty_map));
  if (!m) {
    snprintf(error, error_size, "out of memory");
    return NULL;
  }
  m->mode = mode;
  m->frame = frame;
  return m;
}
static void* create_segfault(const char* p, char* e, size_t n) { return create_mode(kSegfault, p, e, n); }
static void* create_loop(const char* p, char* e, size_t n) { return create_mode(kLoop, p, e, n); }
static void* create_abort(const char* p, char* e, size_t n) { return create_mode(kAbort, p, e, n); }

static int integrate(void* map, const mabdi_frame* f, mabdi_frame_result* result, char* error, size_t error_size) {
  faulty_map* m = (faulty_map*)map;
  (void)result, (void)error, (void)error_size;
  if (f->index == m->frame) {
    if (m->mode == kSegfault) {
      volatile uintptr_t address = 0; /* read back: the compiler cannot see the null */
      *(volatile int*)address = 1;
    } else if (m->mode == kLoop) {
      for (;;) {
        volatile int spin = 0;
        (void)spin;
      }
    } else {
      abort();
    }
  }
  if (m->frames_seen++ == 0) {
    /* A triangle 1 m in front of the camera, in the world frame. */
    const double c[3][3] = {{0, 0, 1}, {0.1, 0, 1}, {0, 0.1, 1}};
    for (int v = 0; v < 3; ++v)
      for (int r = 0; r < 3; ++r)
        m->vertices[3 * v + r] =
            (float)(f->T_W_C[4 * r] * c[v][0] + f->T_W_C[4 * r + 1] * c[v][1] + f->T_W_C[4 * r + 2] * c[v][2] + f->T_W_C[4 * r + 3]);
    m->triangle[0] = 0, m->triangle[1] = 1, m->triangle[2] = 2;
  }
  return 0;
}

static int stats(void* map, mabdi_stats* s, char* error, size_t error_size) {
  faulty_map* m = (faulty_map*)map;
  (void)error, (void)error_size;
  s->vertices = m->frames_seen > 0 ? 3 : 0;
  s->faces = m->frames_seen > 0 ? 1 : 0;
  s->map_bytes = sizeof(faulty_map);
  return 0;
}

static int extract_mesh(void* map, mabdi_mesh* mesh, char* error, size_t error_size) {
  faulty_map* m = (faulty_map*)map;
  (void)error, (void)error_size;
  mesh->vertices_W = m->vertices;
  mesh->vertex_count = m->frames_seen > 0 ? 3 : 0;
  mesh->triangles = m->triangle;
  mesh->triangle_count = m->frames_seen > 0 ? 1 : 0;
  return 0;
}

static void destroy(void* map) { free(map); }

#define SCHEMA "{\"frame\": {\"type\": \"integer\", \"default\": 3, \"minimum\": 0, \"description\": \"the frame that fails\"}}"

static const mabdi_method kMethods[3] = {
    {MABDI_PLUGIN_ABI_VERSION, sizeof(mabdi_method), "segfault_at", "a segmentation fault at a frame", SCHEMA, create_segfault,
     integrate, stats, extract_mesh, NULL, NULL, NULL, destroy},
    {MABDI_PLUGIN_ABI_VERSION, sizeof(mabdi_method), "loop_at", "an endless loop at a frame", SCHEMA, create_loop, integrate,
     stats, extract_mesh, NULL, NULL, NULL, destroy},
    {MABDI_PLUGIN_ABI_VERSION, sizeof(mabdi_method), "abort_at", "abort() at a frame", SCHEMA, create_abort, integrate, stats,
     extract_mesh, NULL, NULL, NULL, destroy},
};

static const mabdi_plugin kPlugin = {MABDI_PLUGIN_ABI_VERSION, sizeof(mabdi_plugin), "faulty", "1", 3, kMethods};

MABDI_PLUGIN_EXPORT const mabdi_plugin* mabdi_bench_plugin(void) { return &kPlugin; }
