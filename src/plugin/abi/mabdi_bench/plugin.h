/* mabdi-bench plugin ABI, version 1: benchmark your own mapping method without forking the project.
 *
 * A plugin is a shared library that exports one C symbol, `mabdi_bench_plugin`, returning a
 * mabdi_plugin: its ABI version, its size, and an array of methods, each a versioned struct of
 * function pointers. Only C types cross the boundary (no C++ class, no exception, no allocation
 * that the other side frees), so a plugin built by any C or C++ compiler loads into any host of
 * the same ABI version. The host (src/plugin/plugin_host.cpp) refuses a plugin whose ABI version
 * or struct sizes it does not know, naming both versions.
 *
 * Conventions (as in the rest of mabdi-bench):
 *   - camera frame: x right, y down, z forward; a pixel (col, row) has its centre at u = col, v = row;
 *   - depth is metres along the optical axis, 0 where the pixel has no measurement; a recording's
 *     values may lie outside the camera's [min_depth_m, max_depth_m]: the method filters them as it
 *     sees fit (the built-ins drop them);
 *   - T_W_C maps camera coordinates to world coordinates, a row-major 4x4 matrix (last row 0 0 0 1);
 *   - a function returns 0 on success; on failure it returns non-zero and writes a NUL-terminated
 *     message of at most error_size bytes (including the NUL) to `error`.
 *   - arrays a plugin hands out (stage times, counters and their names, the mesh) stay valid until
 *     the next call on the same map object; the host copies what it keeps.
 *   - the host calls stats() once after every integrate(), outside the frame's time: keep it cheap.
 *   - one map object is driven by one thread at a time; create() may be called again for another.
 *
 * Parameters: each method gives a JSON schema of its parameters, an object of
 *   "name": {"type": "number" | "integer" | "boolean" | "string", "default": VALUE,
 *            "minimum": X, "maximum": Y (numbers, optional), "enum": [..] (strings, optional),
 *            "description": "..."}.
 * The host checks a suite's parameters against it (unknown names, types, ranges), fills in the
 * defaults, lists them in `mabdi-bench methods`, and hands create() the complete object as JSON.
 * Bounds are inclusive; a stricter rule (a strict bound, a sentinel such as -1) is create()'s to
 * check, with a message naming the parameter.
 *
 * Build against an installed mabdi-bench (or its build tree, -Dmabdi_bench_DIR=build) with CMake:
 *   find_package(mabdi_bench CONFIG REQUIRED)
 *   mabdi_bench_add_plugin(mabdi_my_method my_method.c)   # a MODULE exporting only its entry
 * (or by hand: add_library(x MODULE x.c) and target_link_libraries(x PRIVATE mabdi_bench::plugin)),
 * and run it: mabdi-bench run SUITE --plugin ./libmy_method.so (or the suite's "plugins" list).
 */
#ifndef MABDI_BENCH_PLUGIN_H
#define MABDI_BENCH_PLUGIN_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define MABDI_PLUGIN_ABI_VERSION 1u
/* The one symbol a plugin exports (a function of type mabdi_plugin_entry). */
#define MABDI_PLUGIN_ENTRY_NAME "mabdi_bench_plugin"

#if defined(__GNUC__) || defined(__clang__)
#define MABDI_PLUGIN_EXPORT __attribute__((visibility("default")))
#else
#define MABDI_PLUGIN_EXPORT
#endif

/* Pinhole intrinsics and the sensor's working range. */
typedef struct mabdi_camera {
  int32_t width_px;
  int32_t height_px;
  double fx, fy, cx, cy;
  double min_depth_m;
  double max_depth_m;
} mabdi_camera;

/* One depth frame, as every method of a run receives it. The depth is the host's: read it during
 * integrate() only. */
typedef struct mabdi_frame {
  mabdi_camera camera;
  const float* depth_m;     /* row r, column c at depth_m[r * row_stride_px + c]; 0 = none */
  int64_t row_stride_px;    /* floats from one row to the next (>= camera.width_px) */
  double T_W_C[16];         /* camera-to-world, row-major */
  double timestamp_s;
  int32_t index;            /* the frame's index in the run, from 0 */
} mabdi_frame;

typedef struct mabdi_named_value {
  const char* name;
  double value;
} mabdi_named_value;

/* What one integrate() did: stage times (ms; their sum is the method's frame time as it sees it)
 * and counters of the plugin's own (any name; the host logs them per frame). */
typedef struct mabdi_frame_result {
  const mabdi_named_value* stages_ms;
  int32_t stage_count;
  const mabdi_named_value* counters;
  int32_t counter_count;
} mabdi_frame_result;

/* The size of the map now. A count the method does not have is -1. */
typedef struct mabdi_stats {
  int64_t vertices;
  int64_t faces;
  int64_t voxels;
  int64_t nodes;            /* tree nodes (an octree's), or -1 */
  uint64_t map_bytes;       /* the map's own containers */
  uint64_t index_bytes;     /* what it keeps beside the map to update or show it (a BVH, caches) */
  const mabdi_named_value* counters;  /* the plugin's own, or NULL */
  int32_t counter_count;
} mabdi_stats;

/* The map as triangles: vertex_count xyz triples (world frame, metres) and triangle_count index
 * triples. */
typedef struct mabdi_mesh {
  const float* vertices_W;
  uint64_t vertex_count;
  const uint32_t* triangles;
  uint64_t triangle_count;
} mabdi_mesh;

typedef struct mabdi_method {
  uint32_t abi_version;     /* MABDI_PLUGIN_ABI_VERSION */
  uint32_t struct_size;     /* sizeof(mabdi_method) */
  const char* name;         /* the method's name in suites: letters, digits and _ */
  const char* description;  /* one line */
  const char* params_schema;  /* JSON (see above); "{}" for none */

  /* A new map from the complete parameters (JSON); NULL and a message on failure. */
  void* (*create)(const char* params_json, char* error, size_t error_size);
  /* Integrate one frame; `result` is zeroed by the host and may be left so. */
  int (*integrate)(void* map, const mabdi_frame* frame, mabdi_frame_result* result, char* error, size_t error_size);
  /* The map's size now; `stats` is filled with -1 counts and zero bytes by the host first. */
  int (*stats)(void* map, mabdi_stats* stats, char* error, size_t error_size);
  /* The map as triangles now. */
  int (*extract_mesh)(void* map, mabdi_mesh* mesh, char* error, size_t error_size);

  /* Optional (NULL when the method has none). */
  /* The depth the map predicts from a camera, width_px * height_px floats (0 where it has nothing). */
  int (*render_expected)(void* map, const mabdi_camera* camera, const double T_W_C[16], float* depth_m, char* error,
                         size_t error_size);
  /* After the last frame (a volume method extracts its final mesh here). */
  int (*finish)(void* map, char* error, size_t error_size);
  /* Back to the empty map. */
  int (*reset)(void* map, char* error, size_t error_size);

  void (*destroy)(void* map);
} mabdi_method;

typedef struct mabdi_plugin {
  uint32_t abi_version;     /* MABDI_PLUGIN_ABI_VERSION */
  uint32_t struct_size;     /* sizeof(mabdi_plugin) */
  const char* name;         /* the plugin's name */
  const char* version;      /* its own version string */
  uint32_t method_count;
  const mabdi_method* methods;
} mabdi_plugin;

typedef const mabdi_plugin* (*mabdi_plugin_entry)(void);

/* Declared here so that a plugin's definition is checked against it. */
MABDI_PLUGIN_EXPORT const mabdi_plugin* mabdi_bench_plugin(void);

#ifdef __cplusplus
}
#endif

#endif /* MABDI_BENCH_PLUGIN_H */
