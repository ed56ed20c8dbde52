#pragma once
// The pictures of one run (issue "pictures of the meshes"): per method its final mesh from the
// run's last pose and from an overview (shaded, and coloured by the distance to the true surface
// on simulated runs), and its map from the overview at four moments of the run. The panels go to
// <run>/renders/; tools/plot_report.py composes meshes.png, error.png and progression.png.
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/json_util.hpp"
#include "core/mesh.hpp"
#include "harness/outputs/render.hpp"

namespace mabdi {

class RayScene;

/// The frames of progression.png for a run of n frames: a quarter, a half, three quarters, the
/// end (frame indices ceil(n q) - 1); the frame just after each event (or the event frame itself
/// at the end of the run) replaces the nearest of the first three moments. Sorted, unique.
std::vector<int> progressionFrames(int n, const std::vector<int>& events);

class RunPictures {
 public:
  /// `path_T_W_C`: the run's poses (the overview's direction, the last view); `vfov_deg`: the
  /// sensor's vertical field of view; `events`: frames where objects appear or vanish.
  RunPictures(const RenderParams& p, const std::filesystem::path& run_dir, std::vector<Isometry3d> path_T_W_C,
              double vfov_deg, int n_frames, const std::vector<int>& events);
  ~RunPictures();
  bool enabled() const { return p_.enabled; }
  /// What the overview must frame: the scene's bounds (simulated), or what the first frame saw
  /// and the camera path (recorded); set before the first picture.
  void setSceneBounds(const Aabb& b) { bounds_ = b; }
  /// The true surface at the end (simulated runs; a kFlat BVH the caller keeps alive): error
  /// pictures are drawn against it.
  void setTruth(const RayScene* truth) { truth_ = truth; }
  /// Whether the map after frame k is drawn for progression.png before the end.
  bool wantsProgression(int k) const;
  /// The map of `label` after frame k, from the overview, drawn now (a BVH of `map` is built).
  void drawProgression(const std::string& label, const TriangleMesh& map, int k);
  /// The same for a map that grows by appending (Mapper::meshGrowsByAppending): only its size
  /// is noted, and drawFinal draws it from the final mesh's first `faces` triangles.
  void deferProgression(const std::string& label, int k, std::size_t faces);
  /// The final mesh of `label` (its BVH `rays`: a hideable kFlat RayScene of `mesh` alone) from the
  /// last pose and the overview, shaded and, with a truth, coloured by error; its overview is also
  /// the last panel of the progression. Then the deferred moments, latest first, each by hiding
  /// the triangles added after it: `rays` is left with them hidden. `last_frame`: the last frame
  /// integrated.
  void drawFinal(const std::string& label, const TriangleMesh& mesh, RayScene& rays, int last_frame);
  /// The "pictures" block of report.json: files, views, frames, colour scale, times.
  json report() const;

 private:
  const View& overview();
  std::string write(const std::string& file, const std::vector<std::uint8_t>& rgb, int w, int h);

  RenderParams p_;
  std::filesystem::path run_dir_;
  std::vector<Isometry3d> path_;
  double vfov_deg_;
  int n_frames_;
  std::vector<int> frames_;  // progression frames
  Aabb bounds_;
  std::unique_ptr<View> overview_;
  const RayScene* truth_ = nullptr;
  struct Deferred {
    std::string label;
    int frame;
    std::size_t faces;
  };
  std::vector<Deferred> deferred_;
  json panels_ = json::object();  // label -> {view or "frame k": file}
  std::vector<double> view_s_;    // seconds per rendered view (the ray cast and the colouring)
  double progression_s_ = 0, final_s_ = 0;
};

/// `mabdi-bench render DIR`: the pictures drawn again from the PLY files of finished runs.
struct RedrawOptions {
  RenderParams render;              // picture size
  std::string view = "all";         // last | overview | pose | all (all: those the report has, and pose if given)
  std::optional<Isometry3d> pose;   // --pose: an extra camera, named "pose"
};
/// Redraws the panels of the run folder DIR (or of every run folder under it) with the cameras its
/// report.json recorded, or `pose`, and records them in report.json; the error pictures need the
/// run's scene. Returns the number of panels drawn. IoError when no PLY mesh is there to draw,
/// ConfigError when a view has no camera.
int redrawPictures(const std::string& dir, const RedrawOptions& o);
/// A TUM trajectory line, "[timestamp] tx ty tz qx qy qz qw" (camera-to-world), as T_W_C.
/// ConfigError naming `what` and the expected form.
Isometry3d parseTumPose(const std::string& line, const std::string& what);

}  // namespace mabdi
