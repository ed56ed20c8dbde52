#pragma once
// The one interface that every mapping method implements. The harness drives methods only through
// it, never special-casing one. A factory (harness/config/registry.hpp) builds a Mapper from a name and
// JSON parameters.
#include <cstddef>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/json_util.hpp"
#include "core/mesh.hpp"
#include "core/types.hpp"

namespace mabdi {

/// What one integrate() call did. Stages and counters keep insertion order.
struct FrameResult {
  std::vector<std::pair<std::string, double>> stages_ms;
  std::vector<std::pair<std::string, double>> counters;
  /// Time integrate() spent measuring for the report (counters such as crack pixels), not mapping:
  /// the harness leaves it out of frame_ms and reports it as measure_ms.
  double untimed_ms = 0;
  void stage(const std::string& name, double ms) { stages_ms.emplace_back(name, ms); }
  void counter(const std::string& name, double v) { counters.emplace_back(name, v); }
  double totalMs() const {
    double t = 0;
    for (const auto& s : stages_ms) t += s.second;
    return t;
  }
};

/// Size of the map now. A count that a method does not have is empty (voxels for mesh methods;
/// faces for the TSDF before it has extracted a mesh).
struct MapStats {
  std::optional<std::size_t> vertices;
  std::optional<std::size_t> faces;
  std::optional<std::size_t> voxels;
  std::optional<std::size_t> nodes;  // tree nodes (an octree's: OctoMap's plugin)
  std::size_t map_bytes = 0;  // from the map's containers, not process RSS
  /// What the method keeps beside its map to update or show it: its ray-cast copy of the map
  /// (Embree's buffers and BVHs, from the device's memory monitor) and cached meshes.
  std::size_t index_bytes = 0;
  /// The method's own counters of its map now (a plugin's stats), logged with each frame.
  std::vector<std::pair<std::string, double>> counters;
};

class Mapper {
 public:
  virtual ~Mapper() = default;
  virtual FrameResult integrate(const Frame& frame) = 0;
  virtual MapStats stats() const = 0;
  /// The current map as triangles (the TSDF extracts it now).
  virtual TriangleMesh extractMesh() = 0;
  virtual void exportPly(const std::string& path) { writePlyBinary(extractMesh(), path); }
  /// The map's mesh now, for a measurement (the pictures) that must not change what the method
  /// reports: a volume method meshes its grid without keeping the result as its last mesh.
  virtual TriangleMesh snapshotMesh() { return extractMesh(); }
  /// Called once after the last frame (the TSDF extracts its final mesh here).
  virtual void finish() {}
  /// The depth image the map predicts from a camera (z along the optical axis, kInvalidDepth where
  /// the map has nothing within the sensor's range), for MABDI's front end (`filtered`). Returns
  /// false when the method keeps no ray-castable copy of its map: the caller then ray-casts
  /// extractMesh() through a BVH of its own.
  virtual bool renderExpected(const Intrinsics& K, const Isometry3d& T_W_C, DepthImage& out) {
    (void)K, (void)T_W_C, (void)out;
    return false;
  }
  /// True when the map only grows at its end: the mesh after any frame is a prefix (vertices and
  /// triangles, unchanged) of the mesh after every later frame. Pictures of earlier maps can then
  /// be drawn from the final mesh instead of a copy kept at each moment.
  virtual bool meshGrowsByAppending() const { return false; }
  /// Layers of the map seen from a camera: over every stride_px-th pixel whose ray hits the map,
  /// the mean number of its surfaces the ray meets within `window_m` behind the first hit, the
  /// first included (RayScene::layers). A measurement for the report: it changes nothing the
  /// method reports. nullopt when the method keeps no ray-castable copy of its surface.
  virtual std::optional<double> layersAt(const Intrinsics& K, const Isometry3d& T_W_C, int stride_px, double window_m) {
    (void)K, (void)T_W_C, (void)stride_px, (void)window_m;
    return std::nullopt;
  }
  virtual void reset() = 0;
  virtual std::string name() const = 0;
  virtual json params() const = 0;
};

}  // namespace mabdi
