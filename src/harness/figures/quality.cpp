#include "harness/figures/quality.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <numeric>

#include "core/timing.hpp"
#include "harness/outputs/report.hpp"
#include "sensor/noise.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

double QualityParams::spacing_m() const {
  return 0.5 * *std::min_element(taus_m.begin(), taus_m.end());
}

void ReferenceCloud::add(const std::vector<Vec3f>& pts) {
  const double inv = 1.0 / spacing_m_;
  for (const Vec3f& p : pts) {
    std::int64_t c[3];
    for (int a = 0; a < 3; ++a) c[a] = static_cast<std::int64_t>(std::floor(p[a] * inv));
    // Block index floor(c / 8) (an arithmetic shift), the cell's place in it c mod 8.
    const PointKey block{static_cast<std::uint32_t>(c[0] >> 3), static_cast<std::uint32_t>(c[1] >> 3),
                         static_cast<std::uint32_t>(c[2] >> 3)};
    const std::uint32_t slot = blocks_.getOrSet(block, static_cast<std::uint32_t>(masks_.size() + 1));
    if (slot == masks_.size() + 1) masks_.push_back({});
    const unsigned bit = static_cast<unsigned>((c[0] & 7) + 8 * (c[1] & 7) + 64 * (c[2] & 7));
    std::uint64_t& word = masks_[slot - 1][bit >> 6];
    const std::uint64_t m = std::uint64_t{1} << (bit & 63);
    if (word & m) continue;
    word |= m;
    points_.push_back(p);
  }
}

std::vector<Vec3f> ReferenceCloud::onSurface(const TriangleMesh& surface, float tol_m) const {
  RayScene rays(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
  rays.addMesh(surface);
  rays.commit();
  return onSurface(rays, tol_m);
}

std::vector<Vec3f> ReferenceCloud::onSurface(const RayScene& surface, float tol_m) const {
  // Capped at the tolerance: a point farther away is dropped, however far.
  const std::vector<double> d = distancesToMesh(points_, surface, std::max(tol_m * 2.0f, 1e-3f));
  std::vector<Vec3f> out;
  for (std::size_t i = 0; i < points_.size(); ++i)
    if (d[i] <= tol_m) out.push_back(points_[i]);
  return out;
}

namespace {
inline double uniform(std::uint64_t& state) {
  state = detail::splitmix64(state);
  return static_cast<double>(state >> 11) * (1.0 / 9007199254740992.0);
}
}  // namespace

std::vector<Vec3f> sampleSurface(const TriangleMesh& mesh, double spacing_m, std::size_t max_samples, std::uint64_t seed) {
  std::vector<Vec3f> out;
  if (mesh.empty()) return out;
  double density = 1.0 / (spacing_m * spacing_m);
  const double area = mesh.area();
  if (area * density > static_cast<double>(max_samples)) density = static_cast<double>(max_samples) / area;
  std::uint64_t state = seed * 0x2545F4914F6CDD1Dull + 1;
  out.reserve(static_cast<std::size_t>(area * density * 1.05) + 16);
  for (const auto& t : mesh.triangles) {
    const Vec3d a = mesh.vertices_W[t[0]].cast<double>(), b = mesh.vertices_W[t[1]].cast<double>(),
                c = mesh.vertices_W[t[2]].cast<double>();
    const double expected = 0.5 * (b - a).cross(c - a).norm() * density;
    // Stochastic rounding keeps the count unbiased for triangles far smaller than the spacing.
    std::size_t n = static_cast<std::size_t>(expected);
    if (uniform(state) < expected - static_cast<double>(n)) ++n;
    for (std::size_t k = 0; k < n; ++k) {
      double u = uniform(state), v = uniform(state);
      if (u + v > 1.0) {
        u = 1.0 - u;
        v = 1.0 - v;
      }
      out.push_back((a + (b - a) * u + (c - a) * v).cast<float>());
    }
  }
  return out;
}

std::vector<Vec3f> uniformSubset(const std::vector<Vec3f>& points, std::size_t max, std::uint64_t seed) {
  if (points.size() <= max) return points;
  // A partial Fisher-Yates shuffle of the indices picks `max` of them, each subset alike likely;
  // sorted again, the queries keep the points' spatial coherence.
  std::vector<std::uint32_t> idx(points.size());
  std::iota(idx.begin(), idx.end(), 0u);
  std::uint64_t state = seed * 0x9E3779B97F4A7C15ull + 7;
  for (std::size_t i = 0; i < max; ++i) {
    const std::size_t j = i + static_cast<std::size_t>(uniform(state) * static_cast<double>(points.size() - i));
    std::swap(idx[i], idx[std::min(j, points.size() - 1)]);
  }
  idx.resize(max);
  std::sort(idx.begin(), idx.end());
  std::vector<Vec3f> out;
  out.reserve(max);
  for (std::uint32_t i : idx) out.push_back(points[i]);
  return out;
}

namespace detail {
std::vector<std::uint32_t> mortonOrder(const std::vector<Vec3f>& points) {
  std::vector<std::uint32_t> order(points.size());
  std::iota(order.begin(), order.end(), 0u);
  if (points.size() < 2) return order;
  Vec3f lo = points[0], hi = points[0];
  for (const Vec3f& p : points) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double extent = std::max(1e-9, static_cast<double>((hi - lo).maxCoeff()));
  const double scale = static_cast<double>((1u << 21) - 1) / extent;
  // Every third bit of the 64-bit key is one axis's bit: the coordinate's 21 bits spread out.
  auto spread = [](std::uint64_t x) {
    x &= 0x1FFFFFull;
    x = (x | x << 32) & 0x1F00000000FFFFull;
    x = (x | x << 16) & 0x1F0000FF0000FFull;
    x = (x | x << 8) & 0x100F00F00F00F00Full;
    x = (x | x << 4) & 0x10C30C30C30C30C3ull;
    x = (x | x << 2) & 0x1249249249249249ull;
    return x;
  };
  std::vector<std::uint64_t> key(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    std::uint64_t c[3];
    for (int a = 0; a < 3; ++a) {
      const double q = std::floor((static_cast<double>(points[i][a]) - lo[a]) * scale);
      c[a] = static_cast<std::uint64_t>(std::clamp(q, 0.0, static_cast<double>((1u << 21) - 1)));
    }
    key[i] = spread(c[0]) | spread(c[1]) << 1 | spread(c[2]) << 2;
  }
  // Ties keep the points' order: the order is a function of the points alone.
  std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return key[a] < key[b]; });
  return order;
}
}  // namespace detail

std::vector<double> distancesToMesh(const std::vector<Vec3f>& points, const TriangleMesh& mesh, float cap_m) {
  if (mesh.empty() || points.empty()) return std::vector<double>(points.size(), cap_m);
  RayScene scene(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
  scene.addMesh(mesh);
  scene.commit();
  return distancesToMesh(points, scene, cap_m);
}

std::vector<double> distancesToMesh(const std::vector<Vec3f>& points, const RayScene& scene, float cap_m) {
  std::vector<double> d(points.size(), cap_m);
  if (scene.numTriangles() == 0 || points.empty()) return d;
  const std::vector<std::uint32_t> order = detail::mortonOrder(points);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, points.size(), 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t k = r.begin(); k < r.end(); ++k) {
      const std::uint32_t i = order[k];
      const ClosestPoint cp = scene.closestPoint(points[i], cap_m);
      d[i] = cp.found ? cp.distance_m : cap_m;
    }
  });
  return d;
}

namespace {
double mean(const std::vector<double>& v) {
  return v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}
double rms(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x * x;
  return v.empty() ? 0.0 : std::sqrt(s / static_cast<double>(v.size()));
}
double fractionBelow(const std::vector<double>& v, double tau) {
  if (v.empty()) return 0.0;
  std::size_t n = 0;
  for (double x : v) n += x < tau ? 1 : 0;
  return static_cast<double>(n) / static_cast<double>(v.size());
}
}  // namespace

json meshQuality(const TriangleMesh& recon, const TriangleMesh& truth, const std::vector<Vec3f>& reference,
                 const QualityParams& p) {
  auto bvh = [](const TriangleMesh& m) {
    auto s = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
    s->addMesh(m);
    s->commit();
    return s;
  };
  return meshQuality(recon, *bvh(recon), *bvh(truth), reference, p);
}

json meshQuality(const TriangleMesh& recon, const RayScene& recon_rays, const RayScene& truth_rays,
                 const std::vector<Vec3f>& reference, const QualityParams& p) {
  auto t0 = Clock::now();
  json stage_s = json::object();
  auto lap = [&](const char* name) {
    stage_s[name] = msSince(t0) / 1000.0;
    t0 = Clock::now();
  };
  const std::vector<Vec3f> samples = sampleSurface(recon, p.spacing_m(), p.max_samples, p.seed);
  lap("sample");
  const std::vector<double> acc = distancesToMesh(samples, truth_rays);
  lap("accuracy");
  const std::vector<Vec3f> tested = uniformSubset(reference, p.max_reference, p.seed);
  const std::vector<double> comp = distancesToMesh(tested, recon_rays);
  lap("completeness");
  json per_tau = json::array();
  for (double tau : p.taus_m) {
    const double precision = fractionBelow(acc, tau), recall = fractionBelow(comp, tau);
    const double f = precision + recall > 0 ? 2 * precision * recall / (precision + recall) : 0.0;
    per_tau.push_back({{"tau_m", tau}, {"precision", precision}, {"recall", recall}, {"fscore", f}, {"completion_ratio", recall}});
  }
  // Vertex accuracy (the figure VDBFusion's authors quote): distances of mesh vertices to the true
  // surface, every k-th vertex so at most max_samples are tested.
  std::vector<Vec3f> verts;
  const std::size_t stride = std::max<std::size_t>(1, (recon.vertices_W.size() + p.max_samples - 1) / p.max_samples);
  for (std::size_t i = 0; i < recon.vertices_W.size(); i += stride) verts.push_back(recon.vertices_W[i]);
  const std::vector<double> vd = distancesToMesh(verts, truth_rays);
  lap("vertex_accuracy");
  return {{"reference_points", reference.size()},
          {"reference_tested", tested.size()},
          {"stage_s", stage_s},
          {"vertex_accuracy", {{"median_m", percentile(vd, 0.5)}, {"p95_m", percentile(vd, 0.95)}, {"tested", verts.size()}}},
          {"samples", samples.size()},
          {"sample_spacing_m", p.spacing_m()},
          {"accuracy", {{"mean_m", mean(acc)}, {"median_m", percentile(acc, 0.5)}, {"p90_m", percentile(acc, 0.9)}, {"rms_m", rms(acc)}}},
          {"completeness", {{"mean_m", mean(comp)}, {"median_m", percentile(comp, 0.5)}, {"p90_m", percentile(comp, 0.9)}}},
          {"chamfer_l1_m", 0.5 * (mean(acc) + mean(comp))},
          {"per_tau", per_tau}};
}

void DepthConsistencyAccumulator::add(const DepthImage& D, const DepthImage& R) {
  if (explained.size() != taus_m.size()) explained.assign(taus_m.size(), 0);
  if (in_front.size() != taus_m.size()) in_front.assign(taus_m.size(), 0);
  ++frames;
  for (std::size_t i = 0; i < D.size(); ++i) {
    const float d = D.depth_m[i];
    if (!isValidDepth(d)) continue;
    ++measured;
    const float r = i < R.size() ? R.depth_m[i] : kInvalidDepth;
    if (!isValidDepth(r)) continue;
    const double e = std::abs(static_cast<double>(d) - r);
    l1_sum += e;
    ++both;
    for (std::size_t t = 0; t < taus_m.size(); ++t) {
      explained[t] += e < taus_m[t] ? 1 : 0;
      in_front[t] += r < d - taus_m[t] ? 1 : 0;
    }
  }
}

void DepthConsistencyAccumulator::add(const DepthImage& D, const DepthImage& R, const SigmaModel& sigma) {
  add(D, R);
  if (sigmas.empty() || !sigma.enabled()) return;
  if (explained_s.size() != sigmas.size()) explained_s.assign(sigmas.size(), 0);
  if (in_front_s.size() != sigmas.size()) in_front_s.assign(sigmas.size(), 0);
  for (std::size_t i = 0; i < D.size(); ++i) {
    const float d = D.depth_m[i];
    if (!isValidDepth(d)) continue;
    ++measured_s;
    const float r = i < R.size() ? R.depth_m[i] : kInvalidDepth;
    if (!isValidDepth(r)) continue;
    ++both_s;
    const double e = std::abs(static_cast<double>(d) - r), s = sigma.at(d);
    for (std::size_t t = 0; t < sigmas.size(); ++t) {
      explained_s[t] += e < sigmas[t] * s ? 1 : 0;
      in_front_s[t] += r < d - sigmas[t] * s ? 1 : 0;
    }
  }
}

json DepthConsistencyAccumulator::result() const {
  json per_tau = json::array();
  auto ratio = [&](std::size_t k) { return measured ? static_cast<double>(k) / static_cast<double>(measured) : 0.0; };
  for (std::size_t t = 0; t < taus_m.size(); ++t) {
    const std::size_t ex = t < explained.size() ? explained[t] : 0, fr = t < in_front.size() ? in_front[t] : 0;
    per_tau.push_back({{"tau_m", taus_m[t]},
                       {"explained_ratio", ratio(ex)},
                       {"in_front_ratio", ratio(fr)},
                       {"behind_ratio", ratio(both - ex - fr)}});
  }
  json per_sigma = json::array();
  for (std::size_t t = 0; t < sigmas.size() && measured_s > 0; ++t) {
    const std::size_t ex = t < explained_s.size() ? explained_s[t] : 0, fr = t < in_front_s.size() ? in_front_s[t] : 0;
    const double m = static_cast<double>(measured_s);
    per_sigma.push_back({{"sigmas", sigmas[t]},
                       {"explained_ratio", static_cast<double>(ex) / m},
                       {"in_front_ratio", static_cast<double>(fr) / m},
                       {"behind_ratio", static_cast<double>(both_s - ex - fr) / m}});
  }
  return {{"frames", frames},
          {"measured_pixels", measured},
          {"valid_in_both", both},
          {"missing_ratio", ratio(measured - both)},
          {"per_sigma", per_sigma},
          {"depth_l1_m", both ? l1_sum / static_cast<double>(both) : 0.0},
          {"per_tau", per_tau}};
}

}  // namespace mabdi
