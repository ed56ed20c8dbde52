#include "sensor/noise.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cmath>

#include "core/errors.hpp"

namespace mabdi {

NoiseModel parseNoiseModel(const std::string& name, const std::string& context) {
  if (name == "none") return NoiseModel::kNone;
  if (name == "zbuffer") return NoiseModel::kZBuffer;
  if (name == "kinect") return NoiseModel::kKinect;
  throw ConfigError(context, "noise", "\"" + name + "\"", "one of: none, zbuffer, kinect");
}

std::string noiseModelName(NoiseModel m) {
  switch (m) {
    case NoiseModel::kZBuffer: return "zbuffer";
    case NoiseModel::kKinect: return "kinect";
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

}  // namespace mabdi
