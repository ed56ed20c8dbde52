#pragma once
// The units a MABDI mode measures depth in: z-buffer values d = f/(f-n)(1 - n/z) of the sensor's
// range n..f (reference and adaptive modes, as the 2016 code), or metres (metric mode, thresholds
// times z^2 when scaled).
#include "core/types.hpp"

namespace mabdi {

/// A mode's units and thresholds, as the stages after classification need them (the sampled
/// triangulation, the crack measure, the vertex update).
struct ModeThresholds {
  bool zbuffer_units = true;    // z-buffer values (reference, adaptive) or metres (metric)
  bool scale_by_z2 = true;      // metric: thresholds times z^2
  double explained = 0.01;      // the map explains a pixel where |D - E| <= this
  double discontinuity = 0.01;  // neighbours farther apart (per pixel step) are two surfaces
  double sensor_sigma = 0.002;  // the sensor's noise (z-buffer: constant)
};

struct DepthUnits {
  bool zbuf = true;
  bool scaled = true;
  float za = 1.25f, zb = 1.0f;  // d = za - zb / z
  DepthUnits(bool zbuffer_units, bool scale_by_z2, const Intrinsics& K)
      : zbuf(zbuffer_units),
        scaled(scale_by_z2),
        za(static_cast<float>(K.max_depth_m / (K.max_depth_m - K.min_depth_m))),
        zb(static_cast<float>(K.max_depth_m / (K.max_depth_m - K.min_depth_m) * K.min_depth_m)) {}
  /// The depth z (metres) in the mode's units.
  float code(float z) const { return zbuf ? za - zb / z : z; }
  /// A value affine in the image coordinates over a plane: the z-buffer value, or 1/z.
  float affine(float z) const { return zbuf ? za - zb / z : 1.0f / z; }
  float depthFromAffine(float w) const { return zbuf ? zb / (za - w) : 1.0f / w; }
  /// A threshold t of the mode at depth z (metres: times z^2 when scaled).
  float thr(double t, float z) const { return static_cast<float>(zbuf || !scaled ? t : t * z * z); }
};

}  // namespace mabdi
