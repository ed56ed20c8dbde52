#pragma once
// The simulated depth sensor: ray-casts a RayScene with a pinhole camera, adds noise, applies the
// sensor's range. Shared by every mapping method (each frame is rendered once).
#include <cstdint>
#include <vector>

#include "core/types.hpp"
#include "sensor/noise.hpp"
#include "sensor/ray_scene.hpp"
#include "sensor/trajectory.hpp"

namespace mabdi {

class DepthSensor {
 public:
  DepthSensor(const RayScene& scene, const Intrinsics& K, const NoiseParams& noise, std::uint64_t seed);

  /// Renders frame `index` at `pose`. If `true_points_W` is given, it receives the noise-free hit
  /// points (in range) of the frame.
  Frame capture(int index, const StampedPose& pose, std::vector<Vec3f>* true_points_W = nullptr) const;

  const Intrinsics& intrinsics() const { return K_; }
  const NoiseParams& noise() const { return noise_; }
  /// The sigma model of its noise, as every frame carries it (Frame::sensor).
  SigmaModel sigmaModel() const { return sigmaModelOf(noise_, K_); }

 private:
  const RayScene& scene_;
  Intrinsics K_;
  NoiseParams noise_;
  std::uint64_t seed_;
};

/// False-colour (turbo-like) RGB preview of a depth image; invalid pixels black.
std::vector<std::uint8_t> depthPreviewRgb(const DepthImage& depth, double min_m, double max_m);

}  // namespace mabdi
