#include "harness/figures/scene_truth.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <functional>

#include "core/errors.hpp"

namespace mabdi {

namespace detail {

void sampleTriangle(const Vec3f& a, const Vec3f& b, const Vec3f& c, float spacing_m, std::vector<Vec3f>& points,
                    std::vector<float>& areas) {
  const float lab = (b - a).norm(), lbc = (c - b).norm(), lca = (a - c).norm();
  const float longest = std::max({lab, lbc, lca});
  if (longest > spacing_m) {  // bisect the longest edge (angles stay bounded: no slivers)
    if (longest == lab) {
      const Vec3f m = 0.5f * (a + b);
      sampleTriangle(a, m, c, spacing_m, points, areas);
      sampleTriangle(m, b, c, spacing_m, points, areas);
    } else if (longest == lbc) {
      const Vec3f m = 0.5f * (b + c);
      sampleTriangle(a, b, m, spacing_m, points, areas);
      sampleTriangle(a, m, c, spacing_m, points, areas);
    } else {
      const Vec3f m = 0.5f * (c + a);
      sampleTriangle(a, b, m, spacing_m, points, areas);
      sampleTriangle(m, b, c, spacing_m, points, areas);
    }
    return;
  }
  points.push_back((a + b + c) / 3.0f);
  areas.push_back(0.5f * (b - a).cross(c - a).norm());
}

}  // namespace detail

namespace {

Vec3f apply(const Isometry3d& T, const Vec3f& p) { return (T * p.cast<double>()).cast<float>(); }
using Pair = std::pair<double, double>;

// Inside the image and the sensor's depth range of the camera (K, T_C_W).
bool inView(const Intrinsics& K, const Isometry3d& T_C_W, const Vec3f& p_W) {
  const Vec3d pc = T_C_W * p_W.cast<double>();
  if (!(pc.z() >= K.min_depth_m && pc.z() <= K.max_depth_m)) return false;
  const double u = K.fx * pc.x() / pc.z() + K.cx, v = K.fy * pc.y() / pc.z() + K.cy;
  return u >= 0 && u < K.width_px && v >= 0 && v < K.height_px;
}

}  // namespace



SceneTruth::SceneTruth(const SceneSpec& spec, int frames, const SceneTruthParams& params)
    : spec_(spec), frames_(frames), p_(params) {
  if (!(p_.distance_m > 0) || !(p_.spacing_m > 0))
    throw ConfigError("SceneTruth: distance_m = " + std::to_string(p_.distance_m) + ", spacing_m = " +
                      std::to_string(p_.spacing_m) + "; expected positive lengths in metres");
  const std::size_t n_obj = spec.objects.size();
  present_.assign(n_obj, 0);
  pose_.assign(n_obj, Isometry3d::Identity());
  version_.assign(n_obj, 0);
  for (std::size_t i = 0; i < n_obj; ++i) {
    const SceneObject& o = spec.objects[i];
    has_moving_ = has_moving_ || o.motion >= 0;
    const TriangleMesh& m = o.motion >= 0 ? o.mesh_O : o.mesh_W;
    const std::size_t before = sample_pos_.size();
    for (const auto& t : m.triangles)
      detail::sampleTriangle(m.vertices_W[t[0]], m.vertices_W[t[1]], m.vertices_W[t[2]], static_cast<float>(p_.spacing_m),
                             sample_pos_, sample_area_);
    sample_obj_.resize(sample_pos_.size(), static_cast<std::uint32_t>(i));
    (void)before;
  }
  seen_version_.assign(sample_pos_.size(), -1);
  sample_W_ = sample_pos_;
}

SceneTruth::~SceneTruth() = default;

void SceneTruth::setFrame(int k) {
  bool changed = frame_ < 0;
  for (std::size_t i = 0; i < spec_.objects.size(); ++i) {
    const bool pr = spec_.present(i, k, frames_);
    const Isometry3d T = spec_.objectPose(i, k, frames_);
    if (frame_ < 0 || pr != static_cast<bool>(present_[i]) || !T.isApprox(pose_[i], 1e-12)) {
      changed = true;
      ++version_[i];
      present_[i] = pr;
      pose_[i] = T;
    }
  }
  frame_ = k;
  if (!changed) return;
  // World positions of the samples of moving objects, and the reference surfaces.
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, sample_pos_.size(), 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t s = r.begin(); s < r.end(); ++s)
      if (spec_.objects[sample_obj_[s]].motion >= 0) sample_W_[s] = apply(pose_[sample_obj_[s]], sample_pos_[s]);
  });
  surface_ = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
  moving_.reset();
  for (std::size_t i = 0; i < spec_.objects.size(); ++i) {
    if (!present_[i]) continue;
    const TriangleMesh m = spec_.objectMeshAt(i, k, frames_);
    surface_->addMesh(m);
    if (spec_.objects[i].motion >= 0) {
      if (!moving_) moving_ = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
      moving_->addMesh(m);
    }
  }
  surface_->commit();
  if (moving_) moving_->commit();
}

void SceneTruth::observe(const Intrinsics& K, const Isometry3d& T_W_C) {
  if (frame_ < 0) throw Error("SceneTruth::observe before setFrame()");
  K_ = K;
  T_W_C_ = T_W_C;
  have_view_ = true;
  if (!p_.surface) return;
  const Isometry3d T_C_W = T_W_C.inverse();
  // Candidates: samples of present objects, not yet seen where they are, inside the image and the
  // sensor's range.
  std::vector<std::uint8_t> in_view(sample_W_.size(), 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, sample_W_.size(), 8192), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t s = r.begin(); s < r.end(); ++s)
      in_view[s] = present_[sample_obj_[s]] && seen_version_[s] != version_[sample_obj_[s]] && inView(K, T_C_W, sample_W_[s]);
  });
  std::vector<std::uint32_t> cand;
  std::vector<Vec3f> targets;
  for (std::size_t s = 0; s < sample_W_.size(); ++s) {
    if (!in_view[s]) continue;
    cand.push_back(static_cast<std::uint32_t>(s));
    targets.push_back(sample_W_[s]);
  }
  std::vector<std::uint8_t> vis;
  surface_->visibleFrom(T_W_C.translation(), targets, 1e-3f, vis);
  for (std::size_t i = 0; i < cand.size(); ++i)
    if (vis[i]) seen_version_[cand[i]] = version_[sample_obj_[cand[i]]];
}

float SceneTruth::toleranceAt(const Vec3f& p_W, float fixed_m) const {
  if (!(p_.distance_sigmas > 0) || !p_.sigma.enabled()) return fixed_m;
  const double range = (p_W.cast<double>() - T_W_C_.translation()).norm();
  return static_cast<float>(std::max(1e-3, p_.distance_sigmas * p_.sigma.at(range)));
}

void SceneTruth::measureFaces(const TriangleMesh& map, SceneTruthFigures& out) const {
  const float dist = static_cast<float>(p_.distance_m);
  const std::size_t F = map.numFaces();
  const std::size_t step = std::max<std::size_t>(1, (F + p_.max_faces - 1) / p_.max_faces);
  const std::size_t n_test = F == 0 ? 0 : (F + step - 1) / step;
  std::vector<std::uint8_t> stale(n_test, 0);
  const double on_moving = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n_test, 512), 0.0,
      [&](const tbb::blocked_range<std::size_t>& r, double acc) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) {
          const auto& t = map.triangles[i * step];
          const Vec3f c = (map.vertices_W[t[0]] + map.vertices_W[t[1]] + map.vertices_W[t[2]]) / 3.0f;
          const float d = toleranceAt(c, dist);
          stale[i] = !surface_->closestPoint(c, d).found;
          if (moving_ && moving_->closestPoint(c, d).found) acc += 1;
        }
        return acc;
      },
      std::plus<double>());
  // Of the stale faces, those in the last view with nothing of the true scene in front.
  std::vector<Vec3f> stale_c;
  std::size_t n_stale = 0;
  const Isometry3d T_C_W = T_W_C_.inverse();
  for (std::size_t i = 0; i < n_test; ++i) {
    if (!stale[i]) continue;
    ++n_stale;
    const auto& t = map.triangles[i * step];
    const Vec3f c = (map.vertices_W[t[0]] + map.vertices_W[t[1]] + map.vertices_W[t[2]]) / 3.0f;
    if (have_view_ && inView(K_, T_C_W, c)) stale_c.push_back(c);
  }
  std::vector<std::uint8_t> vis;
  surface_->visibleFrom(T_W_C_.translation(), stale_c, 1e-3f, vis);
  double n_in_view = 0;
  for (std::uint8_t v : vis) n_in_view += v;
  out.faces_tested = n_test;
  const double scale = n_test ? static_cast<double>(F) / n_test : 0.0;
  out.stale_faces = std::round(static_cast<double>(n_stale) * scale);
  out.stale_faces_in_view = std::round(n_in_view * scale);
  out.moving_faces = std::round(on_moving * scale);
}

void SceneTruth::measureSurface(const TriangleMesh& map, SceneTruthFigures& out) const {
  std::vector<std::uint32_t> seen;  // seen samples, where they are now
  for (std::size_t s = 0; s < sample_W_.size(); ++s)
    if (present_[sample_obj_[s]] && seen_version_[s] == version_[sample_obj_[s]]) seen.push_back(static_cast<std::uint32_t>(s));
  auto isMoving = [&](std::uint32_t s) { return spec_.objects[sample_obj_[s]].motion >= 0; };
  for (std::uint32_t s : seen) {
    out.visible_area_m2 += sample_area_[s];
    if (isMoving(s)) out.moving_visible_area_m2 += sample_area_[s];
  }
  if (seen.empty()) return;
  const std::size_t step = std::max<std::size_t>(1, (seen.size() + p_.max_samples - 1) / p_.max_samples);
  const std::size_t n_test = (seen.size() + step - 1) / step;
  out.samples_tested = n_test;
  std::unique_ptr<RayScene> map_rays;
  if (!map.empty()) {
    map_rays = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kLow);
    map_rays->addMesh(map);
    map_rays->commit();
  }
  const float dist = static_cast<float>(p_.distance_m);
  std::vector<std::uint8_t> uncovered(n_test, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n_test, 256), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i)
      uncovered[i] = !(map_rays && map_rays->closestPoint(sample_W_[seen[i * step]], toleranceAt(sample_W_[seen[i * step]], dist)).found);
  });
  Pair missing(0, 0);
  std::vector<double> missing_obj(spec_.objects.size(), 0.0), tested_obj(spec_.objects.size(), 0.0),
      seen_obj(spec_.objects.size(), 0.0);
  for (std::uint32_t s : seen) seen_obj[sample_obj_[s]] += sample_area_[s];
  for (std::size_t i = 0; i < n_test; ++i) {
    const std::uint32_t s = seen[i * step];
    tested_obj[sample_obj_[s]] += sample_area_[s];
    if (!uncovered[i]) continue;
    missing.first += sample_area_[s];
    if (isMoving(s)) missing.second += sample_area_[s];
    missing_obj[sample_obj_[s]] += sample_area_[s];
  }
  out.missing_by_object_m2.assign(spec_.objects.size(), 0.0);
  for (std::size_t o = 0; o < spec_.objects.size(); ++o)
    if (tested_obj[o] > 0) out.missing_by_object_m2[o] = missing_obj[o] * seen_obj[o] / tested_obj[o];
  // A thinned test scales by the share of the area it tested (exact when every sample is tested).
  Pair tested(0, 0);
  for (std::size_t i = 0; i < n_test; ++i) {
    const std::uint32_t s = seen[i * step];
    tested.first += sample_area_[s];
    if (isMoving(s)) tested.second += sample_area_[s];
  }
  out.missing_area_m2 = tested.first > 0 ? missing.first * out.visible_area_m2 / tested.first : 0.0;
  out.moving_missing_area_m2 = tested.second > 0 ? missing.second * out.moving_visible_area_m2 / tested.second : 0.0;
}

SceneTruthFigures SceneTruth::measure(const TriangleMesh& map) const {
  if (frame_ < 0) throw Error("SceneTruth::measure before setFrame()");
  SceneTruthFigures out;
  if (p_.faces) measureFaces(map, out);
  if (p_.surface) measureSurface(map, out);
  return out;
}

}  // namespace mabdi
