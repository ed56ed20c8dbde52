#include "sensor/noise.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "core/errors.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

NoiseModel parseNoiseModel(const std::string& name, const std::string& context) {
  if (name == "none") return NoiseModel::kNone;
  if (name == "zbuffer") return NoiseModel::kZBuffer;
  if (name == "kinect") return NoiseModel::kKinect;
  if (name == "structured_light") return NoiseModel::kStructuredLight;
  throw ConfigError(context, "noise", "\"" + name + "\"", "one of: none, zbuffer, kinect, structured_light");
}

std::string noiseModelName(NoiseModel m) {
  switch (m) {
    case NoiseModel::kZBuffer: return "zbuffer";
    case NoiseModel::kKinect: return "kinect";
    case NoiseModel::kStructuredLight: return "structured_light";
    default: return "none";
  }
}

double noiseSigmaAt(const NoiseParams& p, const Intrinsics& K, double z_m) {
  switch (p.model) {
    case NoiseModel::kZBuffer: {
      const double n = K.min_depth_m, f = K.max_depth_m;
      // dz/dd = z^2 (f - n) / (f n)
      return p.zbuffer_sigma * z_m * z_m * (f - n) / (f * n);
    }
    case NoiseModel::kKinect: return p.kinect_coeff_per_m * z_m * z_m;
    case NoiseModel::kStructuredLight: {
      SigmaModel m;
      m.kind = SigmaModel::Kind::kNguyen;
      return m.axial(z_m);
    }
    default: return 0.0;
  }
}

SigmaModel sigmaModelOf(const NoiseParams& p, const Intrinsics& K) {
  SigmaModel m;
  m.near_m = K.min_depth_m;
  m.far_m = K.max_depth_m;
  switch (p.model) {
    case NoiseModel::kZBuffer:
      m.kind = SigmaModel::Kind::kZBuffer;
      m.zbuffer_sigma = p.zbuffer_sigma;
      break;
    case NoiseModel::kKinect:
      m.kind = SigmaModel::Kind::kKhoshelham;
      m.khoshelham_per_m = p.kinect_coeff_per_m;
      break;
    case NoiseModel::kStructuredLight: m.kind = SigmaModel::Kind::kNguyen; break;
    default: break;
  }
  return m;
}

namespace detail {
double gaussian(std::uint64_t seed, std::uint64_t frame, std::uint64_t pixel) {
  double a, b;
  gaussianPair(seed, frame, pixel >> 1, a, b);
  return (pixel & 1) ? b : a;
}

void gaussianPair(std::uint64_t seed, std::uint64_t frame, std::uint64_t pair, double& a, double& b) {
  const std::uint64_t h = splitmix64(splitmix64(splitmix64(seed) ^ frame) ^ pair);
  // Two 32-bit uniforms, u1 in (0, 1], u2 in [0, 1); Box-Muller gives two independent normals.
  const float u1 = (static_cast<float>(h >> 40) + 1.0f) * (1.0f / 16777216.0f);
  const float u2 = static_cast<float>((h >> 8) & 0xFFFFFFu) * (1.0f / 16777216.0f);
  const float r = std::sqrt(-2.0f * std::log(u1));
  const float t = 6.283185307f * u2;
  a = r * std::cos(t);
  b = r * std::sin(t);
}
}  // namespace detail

void applyNoise(DepthImage& depth, const Intrinsics& K, const NoiseParams& p, std::uint64_t seed,
                int frame_index) {
  const double n = K.min_depth_m, f = K.max_depth_m;
  const int W = depth.width_px;
  tbb::parallel_for(tbb::blocked_range<int>(0, depth.height_px, 16), [&](const tbb::blocked_range<int>& r) {
    for (int row = r.begin(); row < r.end(); ++row) {
      // Pixels 2m and 2m+1 share one hash and one Box-Muller pair (W is padded per row pair
      // by using the global pixel index, so the draw never depends on the tiling).
      const std::size_t row0 = static_cast<std::size_t>(row) * W;
      for (int col = 0; col < W; ++col) {
        const std::size_t i = row0 + col;
        float& z = depth.depth_m[i];
        if (!isValidDepth(z)) continue;
        double g0, g1;
        detail::gaussianPair(seed, static_cast<std::uint64_t>(frame_index), i >> 1, g0, g1);
        const double g = (i & 1) ? g1 : g0;
        double zn = z;
        if (p.model == NoiseModel::kZBuffer) {
          const double d = zbufferFromMetric(z, n, f) + p.zbuffer_sigma * g;
          zn = d < 1.0 ? metricFromZbuffer(d, n, f) : 0.0;  // d >= 1 lies beyond the far plane
        } else if (p.model == NoiseModel::kKinect) {
          zn = z + p.kinect_coeff_per_m * z * z * g;
        }
        z = (zn >= n && zn <= f) ? static_cast<float>(zn) : kInvalidDepth;
      }
    }
  });
}

void StructuredLightParams::validate(const std::string& context) const {
  auto bad = [&](const char* field, double v, const char* expected) {
    throw ConfigError(context, field, std::to_string(v), expected);
  };
  if (!(disparity_constant > 0 && disparity_constant < 1e9)) bad("disparity_constant", disparity_constant, "a positive constant (subpixel f_px baseline_cm)");
  if (!(disparity_sigma == -1 || (disparity_sigma >= 0 && disparity_sigma <= 100)))
    bad("disparity_sigma", disparity_sigma, "-1 (Nguyen's sigma) or a sigma in [0, 100] disparity steps");
  if (!(lateral_sigma_px == -1 || (lateral_sigma_px >= 0 && lateral_sigma_px <= 10)))
    bad("lateral_sigma_px", lateral_sigma_px, "-1 (Nguyen's lateral sigma) or a sigma in [0, 10] pixels");
  if (!(max_angle_deg > 0 && max_angle_deg <= 90)) bad("max_angle_deg", max_angle_deg, "an angle in (0, 90] degrees");
  if (!(std::abs(projector_x_m) <= 1)) bad("projector_x_m", projector_x_m, "an offset in [-1, 1] metres");
  if (!(mixed_prob >= 0 && mixed_prob <= 1)) bad("mixed_prob", mixed_prob, "a probability in [0, 1]");
  if (!(mixed_edge_frac > 0 && mixed_edge_frac <= 1)) bad("mixed_edge_frac", mixed_edge_frac, "a share of the depth in (0, 1]");
  if (!(depth_camera_focal_px >= 0 && depth_camera_focal_px <= 1e5))
    bad("depth_camera_focal_px", depth_camera_focal_px, "0 (the image is the IR camera's) or a focal length in pixels");
}

namespace detail {

double uniform01(std::uint64_t seed, std::uint64_t frame, std::uint64_t pixel, std::uint64_t stream) {
  const std::uint64_t h = splitmix64(splitmix64(splitmix64(seed ^ (stream * 0xD1B54A32D192ED03ull)) ^ frame) ^ pixel);
  return static_cast<double>(h >> 11) * 0x1.0p-53;
}

}  // namespace detail

namespace {

// Streams of the deterministic draws.
enum : std::uint64_t { kShift = 1, kMixed = 2, kMixedAt = 3, kDisparity = 4 };

// Whether the projector, projector_x_m along the camera's x axis, sees each source pixel's point.
std::vector<std::uint8_t> litByProjector(const DepthImage& Z0, const Intrinsics& K, const Isometry3d& T_W_C, const RayScene& scene,
                                         const StructuredLightParams& p) {
  const std::size_t n = Z0.size();
  const int W = Z0.width_px;
  std::vector<std::uint8_t> lit(n, 1);
  if (p.projector_x_m == 0) return lit;
  std::vector<Vec3f> targets;
  std::vector<std::uint32_t> which;
  for (std::size_t i = 0; i < n; ++i) {
    const float z = Z0.depth_m[i];
    if (!(z > 0)) continue;
    targets.push_back(backProject_W(K, T_W_C, static_cast<int>(i % W), static_cast<int>(i / W), z).cast<float>());
    which.push_back(static_cast<std::uint32_t>(i));
  }
  std::vector<std::uint8_t> vis;
  const Vec3d projector_W = T_W_C * Vec3d(p.projector_x_m, 0, 0);
  scene.visibleFrom(projector_W, targets, 1e-3f, vis);
  for (std::size_t k = 0; k < which.size(); ++k) lit[which[k]] = vis[k];
  return lit;
}

// One output pixel of the structured-light model, from the noise-free render Z0 and its per-pixel
// surface cosines and projector visibility.
struct StructuredLightPass {
  const DepthImage& Z0;
  const Intrinsics& K;
  const StructuredLightParams& p;
  const std::vector<float>& cosine;
  const std::vector<std::uint8_t>& lit;
  std::uint64_t seed, frame;
  SigmaModel nguyen;
  float min_cos = 0;

  // A mixed pixel on a depth edge: between its depth and a farther 4-neighbour's.
  float mixed(float z, int sc, int sr, std::size_t i) const {
    const int W = Z0.width_px, H = Z0.height_px;
    float far = z;
    const int nc[4] = {sc - 1, sc + 1, sc, sc}, nr[4] = {sr, sr, sr - 1, sr + 1};
    for (int k = 0; k < 4; ++k) {
      if (nc[k] < 0 || nr[k] < 0 || nc[k] >= W || nr[k] >= H) continue;
      const float q = Z0.at(nc[k], nr[k]);
      if (q > far) far = q;
    }
    if (far > z * (1.0 + p.mixed_edge_frac) && detail::uniform01(seed, frame, i, kMixed) < p.mixed_prob)
      z += static_cast<float>(detail::uniform01(seed, frame, i, kMixedAt)) * (far - z);
    return z;
  }

  // Disparity noise and quantisation (z in cm), the source pixel j's angle in the spread.
  float quantised(float z, std::size_t j, std::size_t i) const {
    const double C = p.disparity_constant;
    const double z_cm = 100.0 * z;
    const double d = C / z_cm;
    double s = p.disparity_sigma;
    if (s < 0) {
      const double step_cm = z_cm * z_cm / C;  // one disparity step in depth
      const double theta = cosine[j] >= 0 ? std::acos(std::min(1.0f, cosine[j])) : 0.0;
      const double sigma_cm = 100.0 * nguyen.axialAt(z, theta);
      s = std::sqrt(std::max(0.0, sigma_cm * sigma_cm / (step_cm * step_cm) - 1.0 / 12.0));
    }
    const double dq = std::round(d + s * detail::gaussian(seed ^ kDisparity, frame, i));
    const double zq = dq > 0 ? C / dq / 100.0 : 0.0;
    return zq >= K.min_depth_m && zq <= K.max_depth_m ? static_cast<float>(zq) : kInvalidDepth;
  }

  // The shifted source pixel, its validity, its mixing, its disparity noise.
  float pixel(int col, int row) const {
    const int W = Z0.width_px, H = Z0.height_px;
    const std::size_t i = static_cast<std::size_t>(row) * W + col;
    if (p.depth_camera_focal_px > 0 && (std::abs(col - K.cx) / K.fx > 0.5 * W / p.depth_camera_focal_px ||
                                        std::abs(row - K.cy) / K.fy > 0.5 * H / p.depth_camera_focal_px))
      return kInvalidDepth;  // outside the IR camera's view
    // The lateral shift: both coordinates, one Box-Muller pair per pixel.
    double gu, gv;
    detail::gaussianPair(seed ^ kShift, frame, i, gu, gv);
    const float c0 = cosine[i];
    const double theta0 = c0 >= 0 ? std::acos(std::min(1.0f, c0)) : 0.0;
    const double s_lat = p.lateral_sigma_px >= 0 ? p.lateral_sigma_px : SigmaModel::lateralPx(theta0);
    const int sc = std::clamp(static_cast<int>(std::lround(col + s_lat * gu)), 0, W - 1);
    const int sr = std::clamp(static_cast<int>(std::lround(row + s_lat * gv)), 0, H - 1);
    const std::size_t j = static_cast<std::size_t>(sr) * W + sc;
    float z = Z0.depth_m[j];
    if (!(z > 0) || !lit[j] || (cosine[j] >= 0 && cosine[j] < min_cos)) return kInvalidDepth;
    if (p.mixed_prob > 0) z = mixed(z, sc, sr, i);
    return quantised(z, j, i);
  }
};

}  // namespace

void applyStructuredLight(DepthImage& depth, const Intrinsics& K, const Isometry3d& T_W_C, const RayScene& scene,
                          const StructuredLightParams& p, std::uint64_t seed, int frame_index) {
  const int W = depth.width_px, H = depth.height_px;
  const DepthImage Z0 = depth;  // the noise-free render
  // 1. Per source pixel: the angle to its surface, and whether the projector sees its point. The
  //    normal takes neighbours as steep as a surface at 89 degrees can put them.
  const float normal_step = static_cast<float>(std::tan(89.0 * SigmaModel::kPi / 180.0) / std::min(K.fx, K.fy));
  std::vector<float> cosine(depth.size(), -1.0f);
  tbb::parallel_for(tbb::blocked_range<int>(0, H, 8), [&](const tbb::blocked_range<int>& r) {
    for (int row = r.begin(); row < r.end(); ++row)
      for (int col = 0; col < W; ++col)
        cosine[static_cast<std::size_t>(row) * W + col] = viewCosine(Z0, K, col, row, 1, normal_step * Z0.at(col, row));
  });
  const std::vector<std::uint8_t> lit = litByProjector(Z0, K, T_W_C, scene, p);
  StructuredLightPass pass{Z0, K, p, cosine, lit, seed, static_cast<std::uint64_t>(frame_index), {}, 0.0f};
  pass.nguyen.kind = SigmaModel::Kind::kNguyen;
  pass.min_cos = static_cast<float>(std::cos(p.max_angle_deg * SigmaModel::kPi / 180.0));
  // 2. Per output pixel.
  tbb::parallel_for(tbb::blocked_range<int>(0, H, 8), [&](const tbb::blocked_range<int>& r) {
    for (int row = r.begin(); row < r.end(); ++row)
      for (int col = 0; col < W; ++col) depth.depth_m[static_cast<std::size_t>(row) * W + col] = pass.pixel(col, row);
  });
}

}  // namespace mabdi
