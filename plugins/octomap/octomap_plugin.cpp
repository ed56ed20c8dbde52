// OctoMap (Hornung et al., "OctoMap: an efficient probabilistic 3D mapping framework based on
// octrees", 2013) as a mabdi-bench method plugin: a probabilistic occupancy octree (octomap::OcTree)
// updated by OctoMap's own ray insertion (insertPointCloud) from every stride_px-th pixel of each
// depth frame. Its mesh is the occupied leaves as axis-aligned boxes (a pruned leaf is a larger
// cube); a face between two occupied leaves of the same size is left out, every other face is kept.
// No render_expected: a castRay per pixel would be too slow to be a fair prediction step.
//
// Depends only on mabdi_bench/plugin.h (the C ABI), OctoMap and nlohmann_json (to read the params).
#include <mabdi_bench/plugin.h>

#include <octomap/OcTree.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#ifndef MABDI_OCTOMAP_VERSION
#define MABDI_OCTOMAP_VERSION "unknown"
#endif

namespace {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

constexpr const char* kParamsSchema = R"json({
  "voxel_size_m": {"type": "number", "default": 0.02, "minimum": 0.001, "maximum": 1,
                   "description": "edge of a leaf voxel at full depth (OcTree resolution), metres"},
  "stride_px": {"type": "integer", "default": 2, "minimum": 1, "maximum": 64,
                "description": "every stride_px-th pixel in both directions becomes a point"},
  "max_range_m": {"type": "number", "default": -1, "minimum": -1,
                  "description": "insertPointCloud maxrange: a longer ray only clears space up to it; -1: none beyond the camera's [min_depth_m, max_depth_m] depth filter"},
  "prob_hit": {"type": "number", "default": 0.7, "minimum": 0.5, "maximum": 1,
               "description": "occupancy probability of a ray's end voxel (above 0.5)"},
  "prob_miss": {"type": "number", "default": 0.4, "minimum": 0, "maximum": 0.5,
                "description": "occupancy probability of a voxel a ray passes (below 0.5)"},
  "clamp_min": {"type": "number", "default": 0.1192, "minimum": 0, "maximum": 1,
                "description": "lower clamping of a voxel's occupancy probability"},
  "clamp_max": {"type": "number", "default": 0.971, "minimum": 0, "maximum": 1,
                "description": "upper clamping of a voxel's occupancy probability"},
  "occupancy_threshold": {"type": "number", "default": 0.5, "minimum": 0, "maximum": 1,
                          "description": "a voxel above this probability is occupied"},
  "discretize": {"type": "boolean", "default": true,
                 "description": "insertPointCloud's discretize: one ray per end voxel instead of per point"},
  "lazy_eval": {"type": "boolean", "default": false,
                "description": "insertPointCloud's lazy_eval: inner nodes updated after the frame, not per ray"},
  "prune": {"type": "boolean", "default": true,
            "description": "OcTree::prune() after each frame (with lazy_eval, updateInnerOccupancy() first)"}
})json";

struct Params {
  double voxel_size_m = 0.02;
  int stride_px = 2;
  double max_range_m = -1;
  double prob_hit = 0.7, prob_miss = 0.4;
  double clamp_min = 0.1192, clamp_max = 0.971;
  double occupancy_threshold = 0.5;
  bool discretize = true, lazy_eval = false, prune = true;
};

// ---- errors across the C boundary ----

void writeError(char* error, size_t error_size, const std::string& message) {
  if (!error || error_size == 0) return;
  const size_t n = std::min(error_size - 1, message.size());
  std::memcpy(error, message.data(), n);
  error[n] = '\0';
}

// Runs `body`; an exception becomes the error message and a non-zero return.
template <class Body>
int guarded(char* error, size_t error_size, Body&& body) {
  try {
    body();
    return 0;
  } catch (const std::exception& e) {
    writeError(error, error_size, e.what());
  } catch (...) {
    writeError(error, error_size, "an unknown C++ exception");
  }
  return 1;
}

[[noreturn]] void refuse(const std::string& name, const json& value, const std::string& expected) {
  throw std::invalid_argument(name + " = " + value.dump() + "; expected " + expected);
}

// ---- parameters ----

const json& schema() {
  static const json s = json::parse(kParamsSchema);
  return s;
}

// One parameter's value (the schema's default when absent), checked against its schema entry.
json checkedValue(const json& params, const std::string& name, const json& spec) {
  const json value = params.contains(name) ? params.at(name) : spec.at("default");
  const std::string type = spec.at("type");
  const std::string desc = " (" + spec.value("description", std::string()) + ")";
  if (type == "boolean" && !value.is_boolean()) refuse(name, value, "true or false" + desc);
  if (type == "integer" && !(value.is_number() && std::floor(value.get<double>()) == value.get<double>()))
    refuse(name, value, "an integer" + desc);
  if (type == "number" && !(value.is_number() && std::isfinite(value.get<double>()))) refuse(name, value, "a finite number" + desc);
  if (value.is_number()) {
    const double x = value.get<double>();
    if (spec.contains("minimum") && x < spec["minimum"].get<double>()) refuse(name, value, "a value >= " + spec["minimum"].dump() + desc);
    if (spec.contains("maximum") && x > spec["maximum"].get<double>()) refuse(name, value, "a value <= " + spec["maximum"].dump() + desc);
  }
  return value;
}

// The complete parameters: defaults filled in, types and ranges checked, unknown names refused.
json completeParams(const char* params_json) {
  json params = json::object();
  if (params_json && *params_json) {
    try {
      params = json::parse(params_json);
    } catch (const json::exception& e) {
      throw std::invalid_argument(std::string("params are not JSON (") + e.what() + "); expected an object of parameter names to values");
    }
  }
  if (!params.is_object()) refuse("params", params, "an object of parameter names to values");
  for (auto it = params.begin(); it != params.end(); ++it)
    if (!schema().contains(it.key()))
      refuse(it.key(), it.value(), "no such parameter: one of voxel_size_m, stride_px, max_range_m, prob_hit, prob_miss, "
                                   "clamp_min, clamp_max, occupancy_threshold, discretize, lazy_eval, prune");
  json out = json::object();
  for (auto it = schema().begin(); it != schema().end(); ++it) out[it.key()] = checkedValue(params, it.key(), it.value());
  return out;
}

// What the schema's ranges cannot say: strict bounds and the relations between parameters.
void checkRelations(const Params& p) {
  if (!(p.max_range_m == -1 || p.max_range_m > 0))
    refuse("max_range_m", p.max_range_m, "-1 (no cap beyond the camera's max_depth_m) or a range > 0 in metres");
  if (!(p.prob_hit > 0.5 && p.prob_hit < 1))
    refuse("prob_hit", p.prob_hit, "a probability above 0.5 and below 1 (prob_miss < 0.5 < prob_hit)");
  if (!(p.prob_miss > 0 && p.prob_miss < 0.5))
    refuse("prob_miss", p.prob_miss, "a probability above 0 and below 0.5 (prob_miss < 0.5 < prob_hit)");
  if (!(p.clamp_min > 0 && p.clamp_min < 1)) refuse("clamp_min", p.clamp_min, "a probability above 0 and below 1");
  if (!(p.clamp_max > 0 && p.clamp_max < 1)) refuse("clamp_max", p.clamp_max, "a probability above 0 and below 1");
  if (!(p.clamp_min < p.clamp_max))
    refuse("clamp_min", p.clamp_min, "a value below clamp_max = " + json(p.clamp_max).dump() + " (clamp_min < clamp_max)");
  if (!(p.occupancy_threshold > p.clamp_min && p.occupancy_threshold < p.clamp_max))
    refuse("occupancy_threshold", p.occupancy_threshold,
           "a value between clamp_min = " + json(p.clamp_min).dump() + " and clamp_max = " + json(p.clamp_max).dump() +
               " (otherwise no voxel, or every one, is occupied)");
}

Params readParams(const char* params_json) {
  const json j = completeParams(params_json);
  Params p;
  p.voxel_size_m = j["voxel_size_m"];
  p.stride_px = static_cast<int>(j["stride_px"].get<double>());
  p.max_range_m = j["max_range_m"];
  p.prob_hit = j["prob_hit"];
  p.prob_miss = j["prob_miss"];
  p.clamp_min = j["clamp_min"];
  p.clamp_max = j["clamp_max"];
  p.occupancy_threshold = j["occupancy_threshold"];
  p.discretize = j["discretize"];
  p.lazy_eval = j["lazy_eval"];
  p.prune = j["prune"];
  checkRelations(p);
  return p;
}

// ---- the map ----

struct OctoMapMap {
  explicit OctoMapMap(const Params& p) : params(p), tree(p.voxel_size_m) {
    tree.setProbHit(p.prob_hit);
    tree.setProbMiss(p.prob_miss);
    tree.setClampingThresMin(p.clamp_min);
    tree.setClampingThresMax(p.clamp_max);
    tree.setOccupancyThres(p.occupancy_threshold);
  }

  Params params;
  octomap::OcTree tree;
  bool inner_stale = false;  // lazy_eval without prune: inner nodes not yet updated
  octomap::Pointcloud cloud_W;
  // What the last call handed out (valid until the next call).
  std::array<mabdi_named_value, 3> stages_ms{};
  std::array<mabdi_named_value, 2> frame_counters{};
  std::array<mabdi_named_value, 4> stats_counters{};
  std::vector<float> vertices_W;
  std::vector<uint32_t> triangles;
};

double msSince(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

void checkFrame(const mabdi_frame* f) {
  if (!f) throw std::invalid_argument("frame is NULL; expected a mabdi_frame");
  const mabdi_camera& K = f->camera;
  if (K.width_px <= 0 || K.height_px <= 0)
    throw std::invalid_argument("camera " + std::to_string(K.width_px) + " x " + std::to_string(K.height_px) + " px; expected a positive size");
  if (!f->depth_m) throw std::invalid_argument("depth_m is NULL; expected width_px * height_px floats");
  if (f->row_stride_px < K.width_px)
    throw std::invalid_argument("row_stride_px = " + std::to_string(f->row_stride_px) + "; expected >= width_px = " + std::to_string(K.width_px));
  if (!(K.fx > 0 && K.fy > 0 && std::isfinite(K.cx) && std::isfinite(K.cy)))
    throw std::invalid_argument("intrinsics fx = " + std::to_string(K.fx) + ", fy = " + std::to_string(K.fy) + "; expected fx, fy > 0 and finite cx, cy");
}

// Every stride-th pixel with a depth in the camera's range, back-projected into the world.
// Returns the number of sampled pixels left out (no depth or out of range).
int64_t backProject(const mabdi_frame& f, int stride, octomap::Pointcloud& cloud_W) {
  const mabdi_camera& K = f.camera;
  const double* T = f.T_W_C;
  const double max_depth_m = K.max_depth_m > 0 ? K.max_depth_m : std::numeric_limits<double>::infinity();
  cloud_W.clear();
  cloud_W.reserve(static_cast<size_t>((K.width_px / stride + 1) * (K.height_px / stride + 1)));
  int64_t rejected = 0;
  for (int row = 0; row < K.height_px; row += stride) {
    const float* depth_row = f.depth_m + row * f.row_stride_px;
    const double y_per_m = (row - K.cy) / K.fy;
    for (int col = 0; col < K.width_px; col += stride) {
      const double z = depth_row[col];
      if (!(z > 0 && z >= K.min_depth_m && z <= max_depth_m)) {  // also NaN
        ++rejected;
        continue;
      }
      const double x = (col - K.cx) / K.fx * z, y = y_per_m * z;
      cloud_W.push_back(static_cast<float>(T[0] * x + T[1] * y + T[2] * z + T[3]),
                        static_cast<float>(T[4] * x + T[5] * y + T[6] * z + T[7]),
                        static_cast<float>(T[8] * x + T[9] * y + T[10] * z + T[11]));
    }
  }
  return rejected;
}

// After a frame's insertion: inner nodes and pruning as the params ask.
void tidyTree(OctoMapMap& m) {
  if (m.params.prune) {
    if (m.params.lazy_eval) m.tree.updateInnerOccupancy();
    m.tree.prune();
    m.inner_stale = false;
  } else if (m.params.lazy_eval) {
    m.inner_stale = true;  // updated in finish()
  }
}

void integrateFrame(OctoMapMap& m, const mabdi_frame& f, mabdi_frame_result& result) {
  auto t0 = Clock::now();
  const int64_t rejected = backProject(f, m.params.stride_px, m.cloud_W);
  const double points_ms = msSince(t0);

  t0 = Clock::now();
  const octomap::point3d origin_W(static_cast<float>(f.T_W_C[3]), static_cast<float>(f.T_W_C[7]), static_cast<float>(f.T_W_C[11]));
  if (m.cloud_W.size() > 0)
    m.tree.insertPointCloud(m.cloud_W, origin_W, m.params.max_range_m > 0 ? m.params.max_range_m : -1.0, m.params.lazy_eval,
                            m.params.discretize);
  const double insert_ms = msSince(t0);

  t0 = Clock::now();
  tidyTree(m);
  const double prune_ms = msSince(t0);

  m.stages_ms = {{{"points", points_ms}, {"insert", insert_ms}, {"prune", prune_ms}}};
  m.frame_counters = {{{"points_inserted", static_cast<double>(m.cloud_W.size())}, {"pixels_rejected", static_cast<double>(rejected)}}};
  result.stages_ms = m.stages_ms.data();
  result.stage_count = static_cast<int32_t>(m.stages_ms.size());
  result.counters = m.frame_counters.data();
  result.counter_count = static_cast<int32_t>(m.frame_counters.size());
}

void fillStats(OctoMapMap& m, mabdi_stats& s) {
  int64_t occupied = 0;
  double occupied_m3 = 0;
  for (auto it = m.tree.begin_leafs(), end = m.tree.end_leafs(); it != end; ++it)
    if (m.tree.isNodeOccupied(*it)) {
      ++occupied;
      occupied_m3 += std::pow(it.getSize(), 3);
    }
  s.nodes = static_cast<int64_t>(m.tree.size());
  s.map_bytes = static_cast<uint64_t>(m.tree.memoryUsage());
  s.index_bytes = 0;
  m.stats_counters = {{{"leaf_nodes", static_cast<double>(m.tree.getNumLeafNodes())},
                       {"occupied_leaves", static_cast<double>(occupied)},
                       {"occupied_volume_m3", occupied_m3},
                       {"tree_depth", static_cast<double>(m.tree.getTreeDepth())}}};
  s.counters = m.stats_counters.data();
  s.counter_count = static_cast<int32_t>(m.stats_counters.size());
}

// ---- the mesh: occupied leaves as boxes ----

// Corner c of a box has x, y, z offsets from bits 0, 1, 2 of c. Each face lists its corners
// counter-clockwise seen from outside; kFaceAxis/kFaceSign give its outward normal.
constexpr int kFaceCorners[6][4] = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};
constexpr int kFaceAxis[6] = {0, 0, 1, 1, 2, 2};
constexpr int kFaceSign[6] = {-1, 1, -1, 1, -1, 1};

// The node at exactly `depth` containing `key`, or NULL (none there, or a larger leaf above it).
const octomap::OcTreeNode* nodeAtDepth(const octomap::OcTree& tree, const octomap::OcTreeKey& key, unsigned depth) {
  const octomap::OcTreeNode* node = tree.getRoot();
  const int tree_depth = static_cast<int>(tree.getTreeDepth());
  for (int level = tree_depth - 1; node && level >= tree_depth - static_cast<int>(depth); --level) {
    const unsigned pos = octomap::computeChildIdx(key, level);
    node = tree.nodeChildExists(node, pos) ? tree.getNodeChild(node, pos) : nullptr;
  }
  return node;
}

// Whether the leaf (key, depth) has an occupied leaf of its own size across the given face.
bool sameSizeOccupiedNeighbour(const octomap::OcTree& tree, octomap::OcTreeKey key, unsigned depth, int face) {
  if (depth == 0) return false;
  const uint32_t step = 1u << (tree.getTreeDepth() - depth);
  const int axis = kFaceAxis[face];
  const uint32_t k = key[axis];
  if (kFaceSign[face] > 0 ? k + step > 0xFFFFu : k < step) return false;  // the key space ends here
  key[axis] = static_cast<octomap::key_type>(kFaceSign[face] > 0 ? k + step : k - step);
  const octomap::OcTreeNode* n = nodeAtDepth(tree, key, depth);
  return n && !tree.nodeHasChildren(n) && tree.isNodeOccupied(n);
}

// Appends the box's faces that are not shared with a same-size occupied leaf (and only the corners they use).
void appendBox(const octomap::OcTree& tree, const octomap::OcTree::leaf_iterator& it, OctoMapMap& m) {
  const octomap::point3d c = it.getCoordinate();
  const double half_m = 0.5 * it.getSize();
  int64_t index[8] = {-1, -1, -1, -1, -1, -1, -1, -1};
  auto corner = [&](int i) -> uint32_t {
    if (index[i] < 0) {
      const size_t n = m.vertices_W.size() / 3;
      if (n >= std::numeric_limits<uint32_t>::max()) throw std::length_error("the mesh has more vertices than uint32 indices can name");
      index[i] = static_cast<int64_t>(n);
      m.vertices_W.push_back(static_cast<float>(c.x() + (i & 1 ? half_m : -half_m)));
      m.vertices_W.push_back(static_cast<float>(c.y() + (i & 2 ? half_m : -half_m)));
      m.vertices_W.push_back(static_cast<float>(c.z() + (i & 4 ? half_m : -half_m)));
    }
    return static_cast<uint32_t>(index[i]);
  };
  for (int face = 0; face < 6; ++face) {
    if (sameSizeOccupiedNeighbour(tree, it.getKey(), it.getDepth(), face)) continue;
    const int* q = kFaceCorners[face];
    const uint32_t a = corner(q[0]), b = corner(q[1]), cc = corner(q[2]), d = corner(q[3]);
    m.triangles.insert(m.triangles.end(), {a, b, cc, a, cc, d});
  }
}

void buildMesh(OctoMapMap& m, mabdi_mesh& mesh) {
  m.vertices_W.clear();
  m.triangles.clear();
  for (auto it = m.tree.begin_leafs(), end = m.tree.end_leafs(); it != end; ++it)
    if (m.tree.isNodeOccupied(*it)) appendBox(m.tree, it, m);
  mesh.vertices_W = m.vertices_W.data();
  mesh.vertex_count = m.vertices_W.size() / 3;
  mesh.triangles = m.triangles.data();
  mesh.triangle_count = m.triangles.size() / 3;
}

// ---- the C entry points ----

OctoMapMap& mapOf(void* map) {
  if (!map) throw std::invalid_argument("map is NULL; expected a map from create()");
  return *static_cast<OctoMapMap*>(map);
}

void* create(const char* params_json, char* error, size_t error_size) {
  OctoMapMap* map = nullptr;
  guarded(error, error_size, [&] { map = new OctoMapMap(readParams(params_json)); });
  return map;
}

int integrate(void* map, const mabdi_frame* frame, mabdi_frame_result* result, char* error, size_t error_size) {
  return guarded(error, error_size, [&] {
    checkFrame(frame);
    mabdi_frame_result ignored{};
    integrateFrame(mapOf(map), *frame, result ? *result : ignored);
  });
}

int stats(void* map, mabdi_stats* out, char* error, size_t error_size) {
  return guarded(error, error_size, [&] {
    if (!out) throw std::invalid_argument("stats is NULL; expected a mabdi_stats to fill");
    fillStats(mapOf(map), *out);
  });
}

int extractMesh(void* map, mabdi_mesh* out, char* error, size_t error_size) {
  return guarded(error, error_size, [&] {
    if (!out) throw std::invalid_argument("mesh is NULL; expected a mabdi_mesh to fill");
    buildMesh(mapOf(map), *out);
  });
}

int finish(void* map, char* error, size_t error_size) {
  return guarded(error, error_size, [&] {
    OctoMapMap& m = mapOf(map);
    if (m.inner_stale) m.tree.updateInnerOccupancy();
    m.inner_stale = false;
  });
}

int reset(void* map, char* error, size_t error_size) {
  return guarded(error, error_size, [&] {
    OctoMapMap& m = mapOf(map);
    m.tree.clear();
    m.inner_stale = false;
    m.vertices_W.clear();
    m.triangles.clear();
  });
}

void destroy(void* map) {
  try {
    delete static_cast<OctoMapMap*>(map);
  } catch (...) {
  }
}

const mabdi_method kMethod = {MABDI_PLUGIN_ABI_VERSION,
                              sizeof(mabdi_method),
                              "octomap",
                              "OctoMap: probabilistic occupancy octree by ray insertion; mesh = occupied leaves as boxes",
                              kParamsSchema,
                              create,
                              integrate,
                              stats,
                              extractMesh,
                              nullptr,  // render_expected
                              finish,
                              reset,
                              destroy};

const mabdi_plugin kPlugin = {MABDI_PLUGIN_ABI_VERSION, sizeof(mabdi_plugin), "octomap", "1.0.0 (OctoMap " MABDI_OCTOMAP_VERSION ")", 1,
                              &kMethod};

}  // namespace

extern "C" MABDI_PLUGIN_EXPORT const mabdi_plugin* mabdi_bench_plugin(void) { return &kPlugin; }
