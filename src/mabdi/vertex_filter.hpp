#pragma once
// Step 4 of a MABDI frame, the supporting set's update by a 1-D Kalman filter along the ray
// (vertex_update "kalman"; ScalableFusion's vertex update, ../shared/MABDI.md): the compact
// alternative to the quadrics of vertex_update.hpp: 36 bytes a vertex with its link, against 80.
//
// Every supporting measurement (stride_px apart) gives the residual r = D - E along the optical
// axis at its hit point; each vertex of the hit face takes it with its barycentric weight. Per
// vertex and frame the residuals average to m over a barycentric mass n; the frame's measurement of
// the vertex's depth has the variance R = sigma_axial^2 / n + sigma_pose^2 (the sensor's noise
// averages over the pixels, the pose's error is the whole frame's). With the vertex's variance P,
// the gain is K = P / (P + R): the vertex moves by K m along the camera's ray through it, and P
// becomes (1 - K) P. A vertex starts with the variance of the pixel that made it, sigma(z)^2.
// It stays within max_move_sigmas sigma0 of where it was made (the signed sum of its moves), and
// moves shorter than min_move_sigmas sigma0 are not made (their information is kept in P).
#include <cstddef>
#include <vector>

#include "core/types.hpp"
#include "mabdi/depth_units.hpp"
#include "mabdi/map_update.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

struct VertexFilterParams : ModeThresholds {
  // ModeThresholds: a measurement supports the map where |D - E| <= explained (units or sigmas).
  int stride_px = 2;
  /// Measurements out to this band (the run's units or sigmas) refine the vertices too, with the
  /// Huber weight explained / |D - E| beyond the supporting band: a surface made from a frame whose
  /// pose was off is drawn back to what the other frames see. 0: the supporting band only.
  double refine_band = 0;
  double max_move_sigmas = 3.0;
  double min_move_sigmas = 0.05;
};

struct VertexFilterStats {
  std::size_t measurements = 0;
  std::size_t vertices_touched = 0;
  std::size_t vertices_moved = 0;
  std::size_t vertices_clamped = 0;
  double mean_move_m = 0;
  std::size_t patches_updated = 0;
  double gather_ms = 0, accumulate_ms = 0, solve_ms = 0, move_ms = 0;
};

namespace detail {
/// The Kalman step of one vertex: prior variance P, the frame's mean residual m with variance R.
/// Returns the move along the ray and updates P.
inline double kalmanStep(double& P, double m, double R) {
  const double K = P / (P + R);
  P = (1.0 - K) * P;
  return K * m;
}
/// sigma of a vertex's own measurement at depth z: the whole sigma (sensor and pose), or the
/// mode's axial sigma without a sensor model.
double filterSigma(const VertexFilterParams& p, const Intrinsics& K, double z_m);
}  // namespace detail

/// The first observation of each vertex of a new surface (only its sigma is used here).
std::vector<FirstObservation> filterFirstObservations(const Frame& frame, const TriangleMesh& S,
                                                      const VertexFilterParams& p);

/// The update of one frame (E with ids and barycentrics). `weight`, if given, weighs each pixel's
/// measurement (the input cleaning's periphery weight).
VertexFilterStats filterVertices(MeshMap& map, const Frame& frame, const RayHits& E, const VertexFilterParams& p, int stamp,
                                 const std::vector<float>* weight = nullptr);

}  // namespace mabdi
