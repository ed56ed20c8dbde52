#pragma once
// Depth noise models. Every draw is a pure function of (seed, frame index, pixel index), so an
// image is identical whatever the thread count or tile order.
#include <cstdint>
#include <string>

#include "core/types.hpp"

namespace mabdi {

enum class NoiseModel {
  kNone,
  /// The reference's: N(0, sigma) added to the normalised z-buffer value
  /// d = f/(f-n) (1 - n/z) of the sensor's range n..f, converted back to metres.
  kZBuffer,
  /// Khoshelham and Oude Elberink 2012: axial sigma = 1.425e-3 z^2 m.
  kKinect,
};

struct NoiseParams {
  NoiseModel model = NoiseModel::kNone;
  double zbuffer_sigma = 0.002;     // in normalised z-buffer units
  double kinect_coeff_per_m = 1.425e-3;  // sigma_z = coeff * z^2
};

/// "none" | "zbuffer" | "kinect"; throws ConfigError listing the valid names.
NoiseModel parseNoiseModel(const std::string& name, const std::string& context);
std::string noiseModelName(NoiseModel m);

/// Normalised z-buffer depth of metric z for a near/far range, and its inverse.
inline double zbufferFromMetric(double z_m, double n, double f) { return f / (f - n) * (1.0 - n / z_m); }
inline double metricFromZbuffer(double d, double n, double f) { return n / (1.0 - d * (f - n) / f); }

/// Axial standard deviation of a model at depth z (first order for the z-buffer model).
double noiseSigmaAt(const NoiseParams& p, const Intrinsics& K, double z_m);
/// The sigma model of a noise model (core/sigma_model.hpp) with the sensor's range: what every
/// simulated frame carries (Frame::sensor). kNone for noise "none".
SigmaModel sigmaModelOf(const NoiseParams& p, const Intrinsics& K);

namespace detail {
/// SplitMix64 finaliser: the counter-based hash behind every deterministic draw.
inline std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}
/// Standard normal draw from a counter-based hash of (seed, frame, pixel).
double gaussian(std::uint64_t seed, std::uint64_t frame, std::uint64_t pixel);
/// Two independent standard normals from one hash of (seed, frame, pair).
void gaussianPair(std::uint64_t seed, std::uint64_t frame, std::uint64_t pair, double& a, double& b);
}  // namespace detail

/// Add noise to every valid pixel; pixels then outside [min_depth_m, max_depth_m] become invalid.
void applyNoise(DepthImage& depth, const Intrinsics& K, const NoiseParams& p, std::uint64_t seed,
                int frame_index);

}  // namespace mabdi
