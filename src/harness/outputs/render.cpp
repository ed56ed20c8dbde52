#include "harness/outputs/render.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/errors.hpp"
#include "sensor/ray_scene.hpp"
#include "sensor/trajectory.hpp"

namespace mabdi {

namespace {
constexpr std::uint8_t kBackground = 255;
// The error scale's anchors: t, then 8-bit RGB.
constexpr double kAnchors[3][4] = {{0.0, 0, 34, 78}, {0.5, 124, 123, 120}, {1.0, 254, 232, 56}};
}  // namespace

void RenderParams::validate(const std::string& where) const {
  auto bad = [&](const char* field, const std::string& got, const char* expected) {
    throw ConfigError(where, field, got, expected);
  };
  if (width_px < 16 || width_px > 8192) bad("width_px", std::to_string(width_px), "an image width in [16, 8192] pixels");
  if (height_px < 16 || height_px > 8192) bad("height_px", std::to_string(height_px), "an image height in [16, 8192] pixels");
  if (!(error_scale_m > 0) || !std::isfinite(error_scale_m))
    bad("error_scale_m", std::to_string(error_scale_m), "a positive distance in metres (e.g. 0.02)");
  if (!(overview_pitch_deg >= 0 && overview_pitch_deg <= 89))
    bad("overview_pitch_deg", std::to_string(overview_pitch_deg), "an angle in [0, 89] degrees");
}

View poseView(const std::string& name, const Isometry3d& T_W_C, double vfov_deg, const RenderParams& p) {
  View v;
  v.name = name;
  v.K = Intrinsics::fromVerticalFov(p.width_px, p.height_px, vfov_deg, 0.01, 1000.0);
  v.T_W_C = T_W_C;
  return v;
}

View overviewView(const Aabb& bounds, const std::vector<Isometry3d>& path_T_W_C, double vfov_deg, const RenderParams& p) {
  if (bounds.empty()) throw ConfigError("overview camera: the scene has no extent to frame");
  Vec3d forward = Vec3d::Zero(), down = Vec3d::Zero();  // mean camera z and y axes in the world
  for (const auto& T : path_T_W_C) {
    forward += T.linear().col(2);
    down += T.linear().col(1);
  }
  const Vec3d up = down.norm() > 1e-9 ? Vec3d(-down.normalized()) : Vec3d::UnitY();
  Vec3d ahead = forward - forward.dot(up) * up;  // the path's mean heading, level
  if (ahead.norm() < 1e-6) ahead = up.unitOrthogonal();
  ahead.normalize();
  const double pitch = p.overview_pitch_deg * M_PI / 180.0;
  const Vec3d dir = (std::cos(pitch) * ahead - std::sin(pitch) * up).normalized();  // down and ahead
  const Vec3d centre = 0.5 * (bounds.min_W + bounds.max_W);
  const double radius = std::max(0.5 * (bounds.max_W - bounds.min_W).norm(), 1e-3);
  View v = poseView("overview", Isometry3d::Identity(), vfov_deg, p);
  const double half_v = std::atan((p.height_px / 2.0) / v.K.fy), half_h = std::atan((p.width_px / 2.0) / v.K.fx);
  const double dist = 1.05 * radius / std::sin(std::min(half_v, half_h));
  v.T_W_C = lookAt(centre - dist * dir, centre, up);
  return v;
}

namespace detail {
Vec3d lightDir_C() { return Vec3d(-0.3, -0.5, -1.0).normalized(); }
}  // namespace detail

Picture renderMesh(const RayScene& rays, const TriangleMesh& mesh, const View& view, const RayScene* truth, float cap_m) {
  Picture pic;
  const Intrinsics& K = view.K;
  pic.width_px = K.width_px;
  pic.height_px = K.height_px;
  const std::size_t n = K.numPixels();
  pic.shade.assign(n, -1.0f);
  if (truth) pic.distance_m.assign(n, std::numeric_limits<float>::quiet_NaN());
  if (mesh.empty()) return pic;
  RayHits h;
  rays.render(K, view.T_W_C, h, /*want_ids=*/true, /*clip_to_range=*/false);
  const Vec3d l_W = view.T_W_C.linear() * detail::lightDir_C();
  const int W = K.width_px;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 2048), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const std::uint32_t prim = h.prim_id[i];
      if (prim == RayHits::kNoHit || prim >= mesh.triangles.size() || !isValidDepth(h.depth.depth_m[i])) continue;
      const auto& t = mesh.triangles[prim];
      const Vec3d a = mesh.vertices_W[t[0]].cast<double>(), b = mesh.vertices_W[t[1]].cast<double>(),
                  c = mesh.vertices_W[t[2]].cast<double>();
      const Vec3d nrm = (b - a).cross(c - a);
      const double len = nrm.norm();
      pic.shade[i] = len > 0 ? static_cast<float>(std::abs(nrm.dot(l_W)) / len) : 0.0f;
      if (truth) {
        const Vec3d p_W = backProject_W(K, view.T_W_C, static_cast<int>(i % W), static_cast<int>(i / W), h.depth.depth_m[i]);
        const ClosestPoint cp = truth->closestPoint(p_W.cast<float>(), cap_m);
        pic.distance_m[i] = cp.found ? static_cast<float>(cp.distance_m) : cap_m;
      }
    }
  });
  for (float s : pic.shade) pic.hits += s >= 0.0f;
  return pic;
}

std::vector<std::uint8_t> shadedRgb(const Picture& pic) {
  std::vector<std::uint8_t> rgb(pic.shade.size() * 3, kBackground);
  for (std::size_t i = 0; i < pic.shade.size(); ++i) {
    if (pic.shade[i] < 0) continue;
    const auto g = static_cast<std::uint8_t>(std::lround(40.0 + 200.0 * std::clamp(pic.shade[i], 0.0f, 1.0f)));
    rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = g;
  }
  return rgb;
}

std::array<std::uint8_t, 3> errorColour(double t) {
  t = std::clamp(std::isfinite(t) ? t : 1.0, 0.0, 1.0);
  const int k = t <= kAnchors[1][0] ? 0 : 1;
  const double f = (t - kAnchors[k][0]) / (kAnchors[k + 1][0] - kAnchors[k][0]);
  std::array<std::uint8_t, 3> c;
  for (int ch = 0; ch < 3; ++ch)
    c[ch] = static_cast<std::uint8_t>(std::lround(kAnchors[k][ch + 1] + f * (kAnchors[k + 1][ch + 1] - kAnchors[k][ch + 1])));
  return c;
}

std::vector<std::uint8_t> errorRgb(const Picture& pic, double scale_m) {
  std::vector<std::uint8_t> rgb(pic.shade.size() * 3, kBackground);
  if (pic.distance_m.size() != pic.shade.size()) return rgb;
  for (std::size_t i = 0; i < pic.shade.size(); ++i) {
    if (pic.shade[i] < 0) continue;
    const auto c = errorColour(pic.distance_m[i] / scale_m);
    std::copy(c.begin(), c.end(), rgb.begin() + 3 * static_cast<std::ptrdiff_t>(i));
  }
  return rgb;
}

json errorColourScale(double scale_m) {
  json anchors = json::array();
  for (const auto& a : kAnchors) anchors.push_back({a[0], a[1], a[2], a[3]});
  return {{"scale_mm", scale_m * 1000.0}, {"anchors", anchors}};
}

}  // namespace mabdi
