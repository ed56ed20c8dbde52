#pragma once
// Core value types shared by the sensor, the mappers and the harness.
//
// Camera convention (documented once, used everywhere):
//   * camera frame C: x right, y down, z forward along the optical axis (metres);
//   * pixel (col, row) has its centre at image coordinates u = col, v = row, so the reference's
//     cx = 319.5, cy = 239.5 put the principal point at the centre of a 640x480 image;
//   * the ray of pixel (u, v) in C is ((u - cx)/fx, (v - cy)/fy, 1): its ray parameter equals the
//     depth along the optical axis;
//   * T_W_C maps camera coordinates to world coordinates (p_W = T_W_C * p_C);
//   * the seed scenes are y-up in the world, metres.
#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "core/sigma_model.hpp"

namespace mabdi {

using Vec3f = Eigen::Vector3f;
using Vec3d = Eigen::Vector3d;
using Isometry3d = Eigen::Isometry3d;

/// Depth value of a pixel with no measurement (miss, out of range). Valid depths are > 0.
constexpr float kInvalidDepth = 0.0f;
inline bool isValidDepth(float z_m) { return z_m > 0.0f; }

/// Pinhole intrinsics with the sensor's working range.
struct Intrinsics {
  int width_px = 640;
  int height_px = 480;
  double fx = 415.69219381653056;  // 240 / tan(30 deg): the reference's 60 deg vertical FOV
  double fy = 415.69219381653056;
  double cx = 319.5;
  double cy = 239.5;
  double min_depth_m = 0.8;
  double max_depth_m = 4.0;

  /// Square pixels, principal point at the image centre.
  static Intrinsics fromVerticalFov(int width_px, int height_px, double vfov_deg,
                                    double min_depth_m, double max_depth_m);
  /// Throws ConfigError (with `context` as the file) on impossible values.
  void validate(const std::string& context = "intrinsics") const;
  std::size_t numPixels() const { return static_cast<std::size_t>(width_px) * height_px; }
  /// Ray of pixel (u, v) in the camera frame, z = 1.
  Vec3d ray_C(double u, double v) const { return {(u - cx) / fx, (v - cy) / fy, 1.0}; }
  bool inRange(float z_m) const { return z_m >= min_depth_m && z_m <= max_depth_m; }
};

/// Metric depth image: float metres along the optical axis, row-major, kInvalidDepth = invalid.
struct DepthImage {
  int width_px = 0;
  int height_px = 0;
  std::vector<float> depth_m;

  DepthImage() = default;
  DepthImage(int w, int h, float fill = kInvalidDepth)
      : width_px(w), height_px(h), depth_m(static_cast<std::size_t>(w) * h, fill) {}
  float at(int col, int row) const { return depth_m[static_cast<std::size_t>(row) * width_px + col]; }
  float& at(int col, int row) { return depth_m[static_cast<std::size_t>(row) * width_px + col]; }
  std::size_t size() const { return depth_m.size(); }
  std::size_t countValid() const;
};

/// The cosine of the angle between pixel (col, row)'s ray and the surface normal of the depth image
/// `Z`, from its gradient over +-r pixels (central differences; one-sided where a neighbour is off
/// the image, unmeasured, or farther in depth than r * max_step_m); -1 where neither side works.
/// The simulator's structured light and MABDI's input cleaning share it.
float viewCosine(const DepthImage& Z, const Intrinsics& K, int col, int row, int r, float max_step_m);

/// What every mapping method receives: rendered (or read) once, shared by all methods.
struct Frame {
  int index = 0;
  double timestamp_s = 0.0;
  Isometry3d T_W_C = Isometry3d::Identity();
  Intrinsics K;
  DepthImage depth;
  /// What the source knows of its depth noise and of its poses' error (a simulator its noise
  /// model, a recording its camera.json or the command line); kNone when it says nothing.
  SigmaModel sensor;
};

/// Back-project pixel (col, row) with depth z into the world frame.
inline Vec3d backProject_W(const Intrinsics& K, const Isometry3d& T_W_C, int col, int row,
                           double z_m) {
  return T_W_C * (K.ray_C(col, row) * z_m);
}

/// Axis-aligned bounds.
struct Aabb {
  Vec3d min_W = Vec3d::Constant(1e300);
  Vec3d max_W = Vec3d::Constant(-1e300);
  bool empty() const { return min_W.x() > max_W.x(); }
  void extend(const Vec3d& p) {
    min_W = min_W.cwiseMin(p);
    max_W = max_W.cwiseMax(p);
  }
  void extend(const Aabb& b) {
    if (!b.empty()) {
      extend(b.min_W);
      extend(b.max_W);
    }
  }
};

}  // namespace mabdi
