#pragma once
// The simulated scene as it is at each frame, for the figures that compare a map with the world
// while the world changes (results/README.md, "Stale faces and missing surface"):
//   * stale faces: map faces farther than distance_m from the scene as it is at this frame;
//   * moving-object faces: map faces within distance_m of a moving object as it is now;
//   * missing surface: the area of the surface seen so far, where it is now, that no map face
//     covers within distance_m.
// The true surface is sampled once, per object in the object's own frame (stratified: each
// triangle bisected into pieces no longer than spacing_m, one sample per piece with the piece's
// area), so the samples move with their object. A sample is "seen" once a sensor ray reaches it
// unoccluded within the sensor's range; it counts while its object keeps the presence and pose it
// had then (a moved object must be seen again where it is now).
#include <cstdint>
#include <memory>
#include <vector>

#include "core/mesh.hpp"
#include "core/types.hpp"
#include "scene/scene.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

struct SceneTruthParams {
  double distance_m = 0.02;        // a face or sample within this of the other side is matched
  /// > 0: the tolerance is this many sigmas of `sigma` at the point's distance from the camera of
  /// the frame instead (the run's sensor model, core/sigma_model.hpp), never below 1 mm.
  double distance_sigmas = 0;
  SigmaModel sigma;
  double spacing_m = 0.02;         // surface samples: pieces no longer than this
  int max_faces = 200000;          // map faces tested per frame (uniform stride; exact below this)
  int max_samples = 200000;        // seen samples tested per frame (uniform stride; exact below this)
  bool faces = true;               // measure stale and moving-object faces
  bool surface = true;             // measure missing surface (observe() is then needed every frame)
};

struct SceneTruthFigures {
  double stale_faces = 0;          // estimated from the tested faces (exact when all are tested)
  double stale_faces_in_view = 0;  // ... of them, those the last observed view sees unoccluded: what
                                   // a method that removes by looking could have removed this frame
  std::size_t faces_tested = 0;
  double moving_faces = 0;         // map faces on a moving object (same estimate)
  double visible_area_m2 = 0;      // the surface seen so far, where it is now
  double missing_area_m2 = 0;      // ... that the map does not cover
  double moving_visible_area_m2 = 0;  // the same two, restricted to moving objects
  double moving_missing_area_m2 = 0;
  std::vector<double> missing_by_object_m2;  // per scene object (same estimate)
  std::size_t samples_tested = 0;
};

namespace detail {
/// Stratified samples of one triangle: split at the midpoint of the longest edge until no edge is
/// longer than spacing_m, one sample at each piece's centroid with the piece's area. The areas sum
/// to the triangle's.
void sampleTriangle(const Vec3f& a, const Vec3f& b, const Vec3f& c, float spacing_m, std::vector<Vec3f>& points,
                    std::vector<float>& areas);
}  // namespace detail

class SceneTruth {
 public:
  SceneTruth(const SceneSpec& spec, int frames, const SceneTruthParams& params);
  ~SceneTruth();
  /// The scene at frame k: rebuilds the reference surfaces when a presence or a pose changed.
  void setFrame(int k);
  /// Marks the samples that a sensor at T_W_C sees (frame k as set by setFrame); remembers the view
  /// for stale_faces_in_view.
  void observe(const Intrinsics& K, const Isometry3d& T_W_C);
  /// Stale faces, moving-object faces and missing surface of one map at the current frame.
  SceneTruthFigures measure(const TriangleMesh& map_W) const;
  bool hasMovingObjects() const { return has_moving_; }
  std::size_t numSamples() const { return sample_pos_.size(); }

 private:
  /// The match tolerance at a point: fixed_m, or distance_sigmas sigmas at its range.
  float toleranceAt(const Vec3f& p_W, float fixed_m) const;
  void measureFaces(const TriangleMesh& map_W, SceneTruthFigures& out) const;
  void measureSurface(const TriangleMesh& map_W, SceneTruthFigures& out) const;

  const SceneSpec& spec_;
  int frames_;
  SceneTruthParams p_;
  int frame_ = -1;
  bool has_moving_ = false;
  // Per object: present at the current frame, its pose, and a version bumped at every change.
  std::vector<char> present_;
  std::vector<Isometry3d> pose_;
  std::vector<int> version_;
  // Per sample: position in its object's frame (mesh_W for a static object), area, object, the
  // object's version when it was last seen (-1: never), and its world position now.
  std::vector<Vec3f> sample_pos_;
  std::vector<float> sample_area_;
  std::vector<std::uint32_t> sample_obj_;
  std::vector<int> seen_version_;
  std::vector<Vec3f> sample_W_;
  bool have_view_ = false;  // the last observe()'s camera
  Intrinsics K_;
  Isometry3d T_W_C_ = Isometry3d::Identity();
  std::unique_ptr<RayScene> surface_;  // the scene now (flat)
  std::unique_ptr<RayScene> moving_;   // the moving objects now (flat; null if none present)
};

}  // namespace mabdi
