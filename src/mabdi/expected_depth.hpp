#pragma once
// Step 1 of a MABDI frame: the expected depth image E = render(M, P), ray-cast with exactly the
// frame's camera.
#include <limits>

#include "core/types.hpp"
#include "mabdi/classify.hpp"
#include "mabdi/depth_units.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

/// Step 1: ray-cast the map with the frame's camera, one ray per pixel that has a measurement
/// (the others get no expectation). With classification parameters `cp`, each ray ends just past
/// the farthest expectation that could still make its pixel known (D + threshold); a map surface
/// beyond that is reported as no hit, which classifies the pixel exactly as that surface would
/// (novel), so the result of classify() is unchanged and rays stop early. Without `cp`, rays are
/// unbounded. Object/primitive ids are filled when asked.
void expectedDepth(const RayScene& map, const Frame& frame, RayHits& E, bool want_ids = false,
                   const ClassifyParams* cp = nullptr);

/// Adaptive step 1: the exact first hit of every measured pixel's ray up to the far limit (the
/// expected image is rendered within the sensor's range, as the reference's OpenGL far plane clips
/// it; a band that reaches beyond, as expectedDepth's, is cast to its end): D_n must be told from
/// D_u. Each ray is cast to the end of its band first and goes on to the far limit only if it met
/// nothing there (RayScene::render's continuation), so supporting rays stay short. With
/// `cast_unmeasured`, pixels without a measurement get a ray too, as far as a hit could be a
/// free-space removal candidate (z-buffer value below 1 - `classify_zbuf`). Ids (object and
/// primitive) are filled only with `want_ids`; otherwise E's id arrays are left as they were.
void expectedDepthAdaptive(const RayScene& map, const Frame& frame, RayHits& E, double classify_zbuf,
                           bool cast_unmeasured, bool want_ids = true);

/// The evidence pipeline's step 1: the first hit of each measured pixel's ray, cast to just past the
/// farthest expectation that still supports it (|D - E| <= `explained` through `u`, the mode's
/// units or sigmas of its sensor model) and, if it met nothing there, on to the far limit (a hit
/// beyond the band: something new stands in front of the map). Ids, and barycentrics when
/// E.fill_barycentrics, are filled with `want_ids`.
void expectedDepthBand(const RayScene& map, const Frame& frame, RayHits& E, const DepthUnits& u, double explained,
                       bool want_ids);

namespace detail {
/// Metric end of the band of a measured depth z: the farthest expected depth that still calls the
/// pixel supporting (z-buffer z + t_zbuf), with a little slack; infinity when the band reaches the
/// far plane (there, no hit may be supporting too).
float bandEndMetric(double z_m, double near_m, double far_m, double t_zbuf);
/// The same band end in closed form for many pixels: with d = a - b/z, the band's edge d(z) + t is
/// at z / (1 - t z / b), one float division a pixel; it reaches the far plane from z_inf on.
struct BandEnd {
  float k = 0, z_inf = 0;  // t / b, and b / (a + t - 1)
  BandEnd(double near_m, double far_m, double t_zbuf);
  float operator()(float z_m) const {
    return z_m < z_inf ? z_m / (1.0f - k * z_m) * 1.0001f + 1e-4f : std::numeric_limits<float>::infinity();
  }
};
/// Metric end of a ray through a pixel without a measurement (free space): a hit beyond it could
/// not be a removal candidate (z-buffer value 1 - t_zbuf), with the same slack; at most far_m.
float freeSpaceEndMetric(double near_m, double far_m, double t_zbuf);
}  // namespace detail

}  // namespace mabdi
