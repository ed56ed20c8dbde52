// Step 1 of a MABDI frame: the expected depth image E = render(M, P), with exactly the frame's camera.
#include "mabdi/expected_depth.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "sensor/noise.hpp"

namespace mabdi {
namespace detail {

float bandEndMetric(double z_m, double near_m, double far_m, double t_zbuf) {
  return BandEnd(near_m, far_m, t_zbuf)(static_cast<float>(z_m));
}

BandEnd::BandEnd(double near_m, double far_m, double t_zbuf) {
  const double a = far_m / (far_m - near_m), b = a * near_m;
  k = static_cast<float>(t_zbuf / b);
  // Beyond the far plane a no-hit (d = 1) may be supporting: such rays are unbounded.
  z_inf = a + t_zbuf > 1.0 ? static_cast<float>(b / (a + t_zbuf - 1.0)) : std::numeric_limits<float>::infinity();
}

float freeSpaceEndMetric(double near_m, double far_m, double t_zbuf) {
  return static_cast<float>(std::min(metricFromZbuffer(1.0 - t_zbuf, near_m, far_m) * 1.0001 + 1e-4, far_m));
}

}  // namespace detail

void expectedDepth(const RayScene& map, const Frame& frame, RayHits& E, bool want_ids,
                   const ClassifyParams* cp) {
  const std::size_t n = frame.depth.size();
  if (map.numObjects() == 0) {
    E.depth = DepthImage(frame.K.width_px, frame.K.height_px);
    if (want_ids) {
      E.object_id.assign(n, RayHits::kNoHit);
      E.prim_id.assign(n, RayHits::kNoHit);
    }
    return;
  }
  // One ray per measured pixel, ending just past the farthest expectation that could still call
  // the pixel known: a map surface beyond it leaves the pixel novel exactly as no surface does.
  // Filled in parallel into a buffer reused from call to call (bound to a reference first).
  thread_local std::vector<float> max_t_scratch;
  std::vector<float>& max_t = max_t_scratch;
  max_t.resize(n);
  const double near_m = frame.K.min_depth_m, far_m = frame.K.max_depth_m;
  const bool reference = cp && cp->mode == "reference";
  const detail::BandEnd band(near_m, far_m, cp ? cp->classify_zbuf : 0.0);
  const float* D = frame.depth.depth_m.data();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t i = rg.begin(); i < rg.end(); ++i) {
      const float z = D[i];
      if (!isValidDepth(z)) {
        max_t[i] = 0.0f;
      } else if (reference) {
        max_t[i] = band(z);
      } else {
        const double t = cp ? z + (cp->scale_by_z2 ? cp->classify_m * z * z : cp->classify_m) : std::numeric_limits<double>::infinity();
        max_t[i] = static_cast<float>(std::min(t * 1.0001 + 1e-4, 1e30));
      }
    }
  });
  map.render(frame.K, frame.T_W_C, E, want_ids, /*clip_to_range=*/false, &max_t);
}

void expectedDepthBand(const RayScene& map, const Frame& frame, RayHits& E, const DepthUnits& u, double explained,
                       bool want_ids) {
  const std::size_t n = frame.depth.size();
  if (map.numObjects() == 0) {
    expectedDepth(map, frame, E, want_ids);
    return;
  }
  thread_local std::vector<float> max_t_scratch, cont_t_scratch;
  std::vector<float>& max_t = max_t_scratch;
  std::vector<float>& cont_t = cont_t_scratch;
  max_t.resize(n);
  cont_t.resize(n);
  const float* D = frame.depth.depth_m.data();
  const float far_t = static_cast<float>(frame.K.max_depth_m);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t i = rg.begin(); i < rg.end(); ++i) {
      const float z = D[i];
      cont_t[i] = isValidDepth(z) ? far_t : 0.0f;
      if (!isValidDepth(z)) {
        max_t[i] = 0.0f;
        continue;
      }
      // The depth whose code is code(z) + t: in metres z + t; in z-buffer units zb / (za - d).
      const float d_end = u.code(z) + u.thr(explained, z);
      float end = u.zbuf ? (d_end < u.za ? u.zb / (u.za - d_end) : std::numeric_limits<float>::infinity()) : d_end;
      max_t[i] = std::min(end * 1.0001f + 1e-4f, 1e30f);
      cont_t[i] = std::max(cont_t[i], max_t[i]);
    }
  });
  map.render(frame.K, frame.T_W_C, E, want_ids, /*clip_to_range=*/false, &max_t, &cont_t);
}

void expectedDepthAdaptive(const RayScene& map, const Frame& frame, RayHits& E, double classify_zbuf,
                           bool cast_unmeasured, bool want_ids) {
  const std::size_t n = frame.depth.size();
  if (map.numObjects() == 0) {
    expectedDepth(map, frame, E, want_ids);
    return;
  }
  const double near_m = frame.K.min_depth_m, far_m = frame.K.max_depth_m;
  const float far_t = static_cast<float>(far_m);
  const float* D = frame.depth.depth_m.data();
  // Reused; bound to references before the parallel loop.
  thread_local std::vector<float> max_t_scratch, cont_t_scratch;
  std::vector<float>& max_t = max_t_scratch;
  std::vector<float>& cont_t = cont_t_scratch;
  max_t.resize(n);
  cont_t.resize(n);
  // A hit without a measurement matters only as a removal candidate.
  const detail::BandEnd band(near_m, far_m, classify_zbuf);
  const float unmeasured = cast_unmeasured ? detail::freeSpaceEndMetric(near_m, far_m, classify_zbuf) : 0.0f;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t i = rg.begin(); i < rg.end(); ++i) {
      const bool measured = isValidDepth(D[i]);
      max_t[i] = measured ? band(D[i]) : unmeasured;
      cont_t[i] = measured ? far_t : 0.0f;
    }
  });
  map.render(frame.K, frame.T_W_C, E, want_ids, /*clip_to_range=*/false, &max_t, &cont_t);
}
}  // namespace mabdi
