#pragma once
// Pictures of meshes, ray-cast with the project's own Embree wrapper (RayScene): Lambert-shaded
// views, views coloured by the distance to the true surface, and the cameras they are seen from.
// The harness writes one picture per method and view (renders/); tools/plot_report.py puts them
// side by side with their labels and the colour bar (meshes.png, error.png, progression.png).
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/json_util.hpp"
#include "core/mesh.hpp"
#include "core/types.hpp"

namespace mabdi {

class RayScene;

struct RenderParams {
  bool enabled = true;
  int width_px = 640;
  int height_px = 480;
  double error_scale_m = 0.02;  // error.png: distances from 0 to this span the colour scale
  double overview_pitch_deg = 35.0;  // overview: looking down by this much, from behind the path

  template <class V>
  void forEachField(V&& v) {
    v("enabled", enabled);
    v("width_px", width_px);
    v("height_px", height_px);
    v("error_scale_m", error_scale_m);
    v("overview_pitch_deg", overview_pitch_deg);
  }
  void validate(const std::string& where) const;
};

/// A camera to render from.
struct View {
  std::string name;  // "last", "overview", "pose"
  Intrinsics K;
  Isometry3d T_W_C = Isometry3d::Identity();
};

/// A camera at `T_W_C` with the vertical field of view `vfov_deg`, at the render size.
View poseView(const std::string& name, const Isometry3d& T_W_C, double vfov_deg, const RenderParams& p);
/// The overview: from above and behind the path's mean viewing direction (its mean camera "up"
/// is up), looking down by overview_pitch_deg at the centre of `bounds`, far enough back that its
/// bounding sphere fits the narrower field of view.
View overviewView(const Aabb& bounds, const std::vector<Isometry3d>& path_T_W_C, double vfov_deg, const RenderParams& p);

/// One rendered view: per pixel the Lambert shade |cos| between the hit face's normal and the
/// light (-1 where nothing is hit), and, when a true surface was given, the distance from the hit
/// point to it (capped at the cap; NaN where nothing is hit).
struct Picture {
  int width_px = 0, height_px = 0;
  std::vector<float> shade;
  std::vector<float> distance_m;
  std::size_t hits = 0;
};

/// Ray-casts `mesh` (whose BVH is `rays`, one object) from `view`. With `truth`, also the distance
/// of every hit point to it (point queries capped at cap_m).
Picture renderMesh(const RayScene& rays, const TriangleMesh& mesh, const View& view, const RayScene* truth = nullptr,
                   float cap_m = 0.1f);

/// 8-bit RGB of a picture: grey by shade on a white background.
std::vector<std::uint8_t> shadedRgb(const Picture& pic);
/// 8-bit RGB of a picture's distances on the fixed colour scale (errorColour), white background.
std::vector<std::uint8_t> errorRgb(const Picture& pic, double scale_m);
/// The error colour scale, t in [0, 1] (clamped): dark blue, grey, yellow, interpolated linearly.
/// A blue-to-yellow ramp keeps its order for the common colour-vision deficiencies (no red-green).
std::array<std::uint8_t, 3> errorColour(double t);
/// The scale's anchors and range, for the colour bar: {"scale_mm", "anchors": [[t, r, g, b], ...]}.
json errorColourScale(double scale_m);

namespace detail {
/// The direction towards the light in the camera frame (above, left and behind the camera).
Vec3d lightDir_C();
}  // namespace detail

}  // namespace mabdi
