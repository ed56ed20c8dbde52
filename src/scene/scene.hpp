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
  TriangleMesh mesh_W;    // placed (a moving object: at its first keyframe's pose)
  TriangleMesh mesh_O;    // moving objects only: scaled, in the object's own frame
  int motion = -1;        // index into SceneSpec::motions, -1 for a static object
  bool in_bounds = true;  // false for the floor: excluded from the helix's scene bounds
};

/// One pose of a moving object: p_W = position_m + R (scale p_O).
struct Keyframe {
  int frame = -1;          // absolute frame, or -1 when given as a fraction
  double fraction = -1;    // frame = max(0, round(fraction * n) - 1), as for events
  Vec3d position_m = Vec3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  int frameFor(int n) const;
};

/// A trajectory of one object. `keyframes` (linear position, slerp rotation, held before the first
/// and after the last) or the shorthands `line` (two keyframes) and `circle` (the angle runs
/// linearly from start_deg over `turns` turns between the two keyframes' frames, about `axis`
/// through `center_m`; with `spin` the object turns with it).
struct ObjectMotion {
  std::string object;
  std::string kind = "keyframes";  // keyframes | line | circle
  std::vector<Keyframe> keys;      // circle: the two keys give the frames and the rotation at start
  Vec3d center_m = Vec3d::Zero(), axis = Vec3d::UnitY();
  double radius_m = 0, turns = 1, start_deg = 0;
  bool spin = false;
  /// Object-to-world rigid pose at frame k of an n-frame run.
  Isometry3d poseAt(int k, int n) const;
  /// First and last frame at which the pose differs from the frame before (first > last: never).
  std::pair<int, int> span(int n) const;
};

struct SceneEvent {
  std::string object;
  bool appear = true;        // appear or disappear
  int frame = -1;            // absolute frame, or -1 when given as a fraction
  double fraction = -1;      // frame = round(fraction * n) - 1 (the reference's convention)
  int frameFor(int n) const;
};

struct TrajectorySpec {
  std::string type = "helix";  // helix | line | static | tum
  HelixParams helix;
  Vec3d start_m = Vec3d::Zero(), end_m = Vec3d::Zero(), look_at_m = Vec3d::Zero();  // static: start_m is the eye
  std::string file;  // tum: resolved path
};

struct SceneSpec {
  std::string name;
  std::string file;  // where it was read from
  std::vector<SceneObject> objects;
  std::vector<SceneEvent> events;
  std::vector<ObjectMotion> motions;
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
  /// Object-to-world pose of object i at frame k (identity for a static object: its mesh_W is placed).
  Isometry3d objectPose(std::size_t i, int k, int n) const;
  /// The object's triangles as they are at frame k (whether present or not).
  TriangleMesh objectMeshAt(std::size_t i, int k, int n) const;
};

/// Load a scene from a JSON file path, or by built-in name (scenes/<name>.json).
SceneSpec loadScene(const std::string& name_or_path);
/// Parse scene JSON; `file` names the source in messages and anchors relative mesh paths.
SceneSpec parseScene(const nlohmann::json& j, const std::string& file);
/// Names of the scenes shipped in scenes/.
std::vector<std::string> builtinSceneNames();
std::string sceneDir();

/// The frames over which an object moves (for reports and plots).
struct MotionSpan {
  std::string object;
  int first_frame = 0, last_frame = -1;
};

/// The simulator's world: one Embree object per scene object, events applied per frame. A scene
/// with moving objects is instanced: each frame moves their instances (no BVH is rebuilt).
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
  std::vector<MotionSpan> motionSpans() const;

 private:
  SceneSpec spec_;
  int frames_;
  RayScene rays_;
};

}  // namespace mabdi
