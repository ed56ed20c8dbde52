#pragma once
// The units a MABDI mode measures depth in: z-buffer values d = f/(f-n)(1 - n/z) of the sensor's
// range n..f (units zbuffer, as the 2016 code), or metres (units metric, thresholds
// times z^2 when scaled).
#include <algorithm>
#include <cmath>

#include "core/types.hpp"

namespace mabdi {

/// The units and thresholds, as the stages after classification need them (the sampled
/// triangulation, the crack measure, the vertex update).
struct ModeThresholds {
  bool zbuffer_units = true;    // z-buffer values (reference, adaptive) or metres (metric)
  bool scale_by_z2 = true;      // metric: thresholds times z^2
  double explained = 0.01;      // the map explains a pixel where |D - E| <= this
  double discontinuity = 0.01;  // neighbours farther apart (per pixel step) are two surfaces
  double sensor_sigma = 0.002;  // the sensor's noise (z-buffer: constant)
  /// With a sensor model (MABDI's sensor.model), every threshold above is a multiple of its
  /// sigma(z) at each pixel's depth (sensor_sigma is 1), converted to the run's units.
  SigmaModel sigma;
  double sigma_floor_m = 0.0005;  // the least sigma: a noise-free source still has float rounding
};

struct DepthUnits {
  bool zbuf = true;
  bool scaled = true;
  float za = 1.25f, zb = 1.0f;  // d = za - zb / z
  SigmaModel sigma;       // enabled: thresholds are multiples of sigma(z)
  float sigma_floor = 0;  // metres
  /// A noise-free source (a sensor model without axial noise, "auto" on a noise-free simulation):
  /// the depth step one pixel makes over a surface seen at kGrazingDeg, per metre of depth
  /// (tan(85 deg) / fx); 0 otherwise. Its k sigmas of float rounding would call every slanted
  /// surface's neighbours two surfaces.
  float grazing_step_per_m = 0;
  static constexpr double kGrazingDeg = 85.0;  // clean_input's grazing limit: steeper views are dropped
  DepthUnits(bool zbuffer_units, bool scale_by_z2, const Intrinsics& K)
      : zbuf(zbuffer_units),
        scaled(scale_by_z2),
        za(static_cast<float>(K.max_depth_m / (K.max_depth_m - K.min_depth_m))),
        zb(static_cast<float>(K.max_depth_m / (K.max_depth_m - K.min_depth_m) * K.min_depth_m)) {}
  /// The units of a mode with its sensor model, if any.
  DepthUnits(const ModeThresholds& t, const Intrinsics& K) : DepthUnits(t.zbuffer_units, t.scale_by_z2, K) {
    sigma = t.sigma;
    sigma_floor = static_cast<float>(t.sigma_floor_m);
    if (sigma.enabled() && sigma.axial(1.0) == 0 && sigma.axial(4.0) == 0 && K.fx > 0)
      grazing_step_per_m = static_cast<float>(std::tan(kGrazingDeg * SigmaModel::kPi / 180.0) / K.fx);
  }
  /// The sensor's sigma at depth z in metres (the floor at least); 0 without a sensor model.
  float sigmaM(float z) const {
    return sigma.enabled() ? std::max(static_cast<float>(sigma.at(z)), sigma_floor) : 0.0f;
  }
  /// The depth z (metres) in the run's units.
  float code(float z) const { return zbuf ? za - zb / z : z; }
  /// A value affine in the image coordinates over a plane: the z-buffer value, or 1/z.
  float affine(float z) const { return zbuf ? za - zb / z : 1.0f / z; }
  float depthFromAffine(float w) const { return zbuf ? zb / (za - w) : 1.0f / w; }
  /// A threshold t of the mode at depth z (metres: times z^2 when scaled). With a sensor model, t
  /// sigmas at z: t sigma(z) in metres, or in z-buffer units (dd/dz = zb / z^2).
  float thr(double t, float z) const {
    if (sigma.enabled()) {
      const float m = static_cast<float>(t) * sigmaM(z);
      return zbuf ? m * zb / (z * z) : m;
    }
    return static_cast<float>(zbuf || !scaled ? t : t * z * z);
  }
  /// The same for a threshold within one image (discontinuities, the triangulation's tolerance,
  /// the feature image's noise): with a sensor model, t sigmas of the sensor's own axial noise at
  /// z, without the pose term (one image shares its pose).
  float thrAxial(double t, float z) const {
    if (sigma.enabled()) {
      const float m = static_cast<float>(t) * std::max(static_cast<float>(sigma.axial(z)), sigma_floor);
      return zbuf ? m * zb / (z * z) : m;
    }
    return thr(t, z);
  }
  /// The depth step between neighbouring pixels, per pixel step, that still counts as one surface
  /// (discontinuities): thrAxial(t, z), and for a noise-free source at least the step of a surface
  /// seen at kGrazingDeg.
  float thrJump(double t, float z) const { return std::max(thrAxial(t, z), grazingStep(z)); }
  /// The same step of a surface at kGrazingDeg in the run's units (0 unless noise-free).
  float grazingStep(float z) const {
    const float m = grazing_step_per_m * z;
    return zbuf ? m * zb / (z * z) : m;
  }
};

}  // namespace mabdi
