#pragma once
// Scene files (JSON, see scenes/README.md): named objects (primitives and mesh files), dynamic
// events, the sensor and the trajectory. SimScene turns a loaded scene into the Embree scene of the
// simulator and applies the events frame by frame.
#include <memory>
#include <string>
#include <vector>

#include "core/json_util.hpp"
#include "core/mesh.hpp"
#include "core/types.hpp"
#include "sensor/ray_scene.hpp"
#include "sensor/trajectory.hpp"

namespace mabdi {

struct SceneObject {
  std::string name;
  TriangleMesh mesh_W;
  bool in_bounds = true;  // false for the floor: excluded from the helix's scene bounds
};

struct SceneEvent {
  std::string object;
  bool appear = true;        // appear or disappear
  int frame = -1;            // absolute frame, or -1 when given as a fraction
  double fraction = -1;      // frame = round(fraction * n) - 1 (the reference's convention)
  int frameFor(int n) const;
};

struct TrajectorySpec {
  std::string type = "helix";  // helix | line | tum
  HelixParams helix;
  Vec3d start_m = Vec3d::Zero(), end_m = Vec3d::Zero(), look_at_m = Vec3d::Zero();
  std::string file;  // tum: resolved path
};

struct SceneSpec {
  std::string name;
  std::string file;  // where it was read from
  std::vector<SceneObject> objects;
  std::vector<SceneEvent> events;
  Intrinsics K;
  TrajectorySpec trajectory;
  int frames = 30;

  /// Bounds of the objects with in_bounds = true.
  Aabb boundsWithoutFloor() const;
  /// Poses for `frames` frames (a TUM trajectory gives its own count, truncated to `frames`).
  std::vector<StampedPose> poses(int frames) const;
  /// Is object `i` present at frame k of an n-frame run?
  bool present(std::size_t i, int k, int n) const;
  int objectIndex(const std::string& name) const;  // -1 if absent
};

/// Load a scene from a JSON file path, or by built-in name (scenes/<name>.json).
SceneSpec loadScene(const std::string& name_or_path);
/// Parse scene JSON; `file` names the source in messages and anchors relative mesh paths.
SceneSpec parseScene(const nlohmann::json& j, const std::string& file);
/// Names of the scenes shipped in scenes/.
std::vector<std::string> builtinSceneNames();
std::string sceneDir();

/// The simulator's world: one Embree object per scene object, events applied per frame.
class SimScene {
 public:
  SimScene(const SceneSpec& spec, int frames);
  /// Enable/disable objects for frame k and commit.
  void setFrame(int k);
  const RayScene& rays() const { return rays_; }
  const SceneSpec& spec() const { return spec_; }
  int frames() const { return frames_; }
  /// Frames at which some object appears or disappears.
  std::vector<int> eventFrames() const;
  /// The true surface present at frame k (for ground truth).
  TriangleMesh surfaceAt(int k) const;

 private:
  SceneSpec spec_;
  int frames_;
  RayScene rays_;
};

}  // namespace mabdi
