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
  /// A structured-light sensor (Kinect v1): applyStructuredLight, StructuredLightParams.
  kStructuredLight,
};

/// The structured-light model (scenes/README.md gives each constant's source). Per pixel, from the
/// noise-free render: the pixel takes the depth of a laterally shifted pixel (a Gaussian shift of
/// its coordinates, the simkinect recipe, or Nguyen's lateral sigma); invalid where the projector
/// cannot see the surface point (a second Embree query from its position), where the angle between
/// the ray and the surface normal exceeds max_angle_deg, or outside the sensor's range; a pixel on
/// a depth edge is mixed with the other side's depth with probability mixed_prob; then its
/// disparity C / z (z in cm, C = subpixel f b in eighths of a pixel times cm: 35130 for the Kinect's
/// f = 585.5 px and b = 7.5 cm, ICL-NUIM's simkinect constant) takes Gaussian noise and is rounded
/// to the subpixel step: z = C / round(C / z + N(0, s)).
struct StructuredLightParams {
  double disparity_constant = 35130;  // C: subpixel * f_px * baseline_cm (ICL-NUIM / simkinect)
  /// s in subpixel steps; -1: per pixel, so that the quantised depth's spread is Nguyen's axial
  /// sigma(z, theta) (s^2 + 1/12 steps^2 = sigma^2, Sheppard's correction for the rounding).
  /// simkinect uses 1/6.
  double disparity_sigma = -1;
  /// The shift of pixel coordinates (each axis, px); -1: Nguyen's lateral sigma, (0.8 + 0.035 theta /
  /// (pi/2 - theta)) px. simkinect: 0.5.
  double lateral_sigma_px = 0.5;
  double max_angle_deg = 80;        // steeper surfaces return no measurement
  double projector_x_m = 0.075;     // the projector in the camera frame (x right): the Kinect v1's 7.5 cm baseline; 0: no shadows
  double mixed_prob = 0.5;          // a pixel on a depth edge is a mixed (flying) pixel with this probability
  double mixed_edge_frac = 0.05;    // a 4-neighbour farther by more than this share of the depth is across an edge
  /// > 0: the depth image is registered to a camera of a wider view (as a recording's depth, aligned
  /// to its colour camera): the IR camera that measures it has this focal length at the image's
  /// size, and a pixel outside its view has no measurement. The Kinect v1's IR camera: 585.5 px at
  /// 640 x 480 (57 x 43 degrees; the same f as disparity_constant's). 0: the image is the IR camera's own.
  double depth_camera_focal_px = 0;
  template <class V>
  void forEachField(V&& v) {
    v("disparity_constant", disparity_constant);
    v("disparity_sigma", disparity_sigma);
    v("lateral_sigma_px", lateral_sigma_px);
    v("max_angle_deg", max_angle_deg);
    v("projector_x_m", projector_x_m);
    v("mixed_prob", mixed_prob);
    v("mixed_edge_frac", mixed_edge_frac);
    v("depth_camera_focal_px", depth_camera_focal_px);
  }
  /// Throws ConfigError naming `context` and the field.
  void validate(const std::string& context) const;
};

struct NoiseParams {
  NoiseModel model = NoiseModel::kNone;
  double zbuffer_sigma = 0.002;     // in normalised z-buffer units
  double kinect_coeff_per_m = 1.425e-3;  // sigma_z = coeff * z^2
  StructuredLightParams structured_light;
};

/// "none" | "zbuffer" | "kinect" | "structured_light"; throws ConfigError listing the valid names.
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
/// (The per-pixel models: none, zbuffer, kinect.)
void applyNoise(DepthImage& depth, const Intrinsics& K, const NoiseParams& p, std::uint64_t seed,
                int frame_index);

class RayScene;
/// The structured-light model on a noise-free render `depth` of `scene` from T_W_C (the projector's
/// shadows need the scene). Deterministic per (seed, frame, pixel), whatever the threads.
void applyStructuredLight(DepthImage& depth, const Intrinsics& K, const Isometry3d& T_W_C, const RayScene& scene,
                          const StructuredLightParams& p, std::uint64_t seed, int frame_index);

namespace detail {
/// A uniform draw in [0, 1) from (seed, frame, pixel, stream).
double uniform01(std::uint64_t seed, std::uint64_t frame, std::uint64_t pixel, std::uint64_t stream);
}  // namespace detail

}  // namespace mabdi
