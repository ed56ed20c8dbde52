#include "sensor/depth_sensor.hpp"

#include <algorithm>
#include <cmath>

namespace mabdi {

DepthSensor::DepthSensor(const RayScene& scene, const Intrinsics& K, const NoiseParams& noise,
                         std::uint64_t seed)
    : scene_(scene), K_(K), noise_(noise), seed_(seed) {
  K_.validate("sensor");
}

Frame DepthSensor::capture(int index, const StampedPose& pose, std::vector<Vec3f>* true_points_W) const {
  Frame f;
  f.index = index;
  f.timestamp_s = pose.timestamp_s;
  f.T_W_C = pose.T_W_C;
  f.K = K_;
  f.sensor = sigmaModelOf(noise_, K_);
  RayHits hits;
  scene_.render(K_, pose.T_W_C, hits, false, /*clip_to_range=*/true);
  if (true_points_W) {
    true_points_W->clear();
    for (int row = 0; row < K_.height_px; ++row)
      for (int col = 0; col < K_.width_px; ++col) {
        const float z = hits.depth.at(col, row);
        if (isValidDepth(z)) true_points_W->push_back(backProject_W(K_, pose.T_W_C, col, row, z).cast<float>());
      }
  }
  f.depth = std::move(hits.depth);
  if (noise_.model == NoiseModel::kStructuredLight)
    applyStructuredLight(f.depth, K_, pose.T_W_C, scene_, noise_.structured_light, seed_, index);
  else if (noise_.model != NoiseModel::kNone)
    applyNoise(f.depth, K_, noise_, seed_, index);
  return f;
}

std::vector<std::uint8_t> depthPreviewRgb(const DepthImage& depth, double min_m, double max_m) {
  std::vector<std::uint8_t> rgb(depth.size() * 3, 0);
  for (std::size_t i = 0; i < depth.size(); ++i) {
    const float z = depth.depth_m[i];
    if (!isValidDepth(z)) continue;
    const double t = std::clamp((z - min_m) / (max_m - min_m), 0.0, 1.0);
    // Piecewise-linear blue -> cyan -> yellow -> red ramp.
    const double r = std::clamp(1.5 - std::abs(4.0 * t - 3.0), 0.0, 1.0);
    const double g = std::clamp(1.5 - std::abs(4.0 * t - 2.0), 0.0, 1.0);
    const double b = std::clamp(1.5 - std::abs(4.0 * t - 1.0), 0.0, 1.0);
    rgb[3 * i] = static_cast<std::uint8_t>(255 * r);
    rgb[3 * i + 1] = static_cast<std::uint8_t>(255 * g);
    rgb[3 * i + 2] = static_cast<std::uint8_t>(255 * b);
  }
  return rgb;
}

}  // namespace mabdi
