#pragma once
// Step 4 of a MABDI frame, the supporting set's update (the 2013 proposal's "D_s: adapt position of
// each vertex with QEM"): every measurement the map explains refines the vertices of the face its
// ray hits, through probabilistic quadrics (Trettner and Kobbelt, "Fast and Robust QEF
// Minimization using Probabilistic Quadrics", Eurographics 2020).
//
// A measurement is the plane through its back-projected point p with the normal n of D around its
// pixel. With n ~ N(n, sigma_n^2 I) and p ~ N(p, Sigma_p), the expected squared distance of x to
// the plane is the quadric x^T A x - 2 b^T x + c with
//     A = n n^T + sigma_n^2 I,    b = A p,    c = p^T A p + tr(A Sigma_p),
// which sums like any quadric and stays invertible when every plane is parallel (sigma_n > 0). Its
// minimiser A^{-1} b does not depend on Sigma_p.
//
// Per vertex v of the hit face, with weight lambda_k w (its barycentric weight times the inverse
// of the sensor's axial variance at that depth), the plane enters through the vertex's foot point
// on it, taken as the hit point's: a = v - n n^T (h - p), with h the point the expected ray hit.
// On a flat face the two agree; v's own distance n^T (v - p) would multiply the normal's error by
// the distance from v to the hit (tens of pixels on a sampled map's faces), while h and p lie on
// one ray, so n^T (h - p) = (E - D) n^T ray. Anchored there, the sigma_n^2 I term holds the vertex
// in place along the surface (with p itself as anchor, every boundary vertex would drift inwards,
// towards the measurements over its faces), and a face that is off by r everywhere moves its
// vertices by r, not more: each vertex averages the offsets over its faces.
//
// The first observation, the measurement that created the vertex, enters as one such plane through
// the vertex's own position x0, with the normal of D at its pixel and the weight of its depth: it
// adds A0 = w0 (n0 n0^T + sigma_n0^2 I) and nothing to g (its anchor is x0), so a vertex seen
// once stays at x0, and one more measurement of equal weight and normal at offset d along n moves
// it to d / 2.
//
// The move bound: x0 is the measured point of a sensor with axial sigma s0 at that depth, so the
// true surface lies within 3 s0 of x0 along the ray with probability 0.997, and every later estimate
// averages measurements with the same or smaller error. A minimiser farther than max_move_sigmas
// s0 (3) from x0 is the work of measurements of another surface that passed the supporting band
// (5 sigma wide at the thesis' threshold); the vertex is moved to the sphere of that radius about
// x0 instead. Moves shorter than min_move_sigmas s0 (0.05) are not made at all, in either copy.
#include <cstddef>
#include <vector>

#include "core/types.hpp"
#include "mabdi/depth_units.hpp"
#include "mabdi/map_update.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

struct VertexUpdateParams : ModeThresholds {
  // ModeThresholds: a measurement supports the map where |D - E| <= explained; sensor_sigma is
  // the noise in the run's units.
  int normal_px = 3;            // the normal of D from the inverse-depth gradient over +-normal_px
  int stride_px = 2;            // every stride_px-th pixel of each row and column is a measurement
  double max_move_sigmas = 3.0;
  double min_move_sigmas = 0.05;
  /// The least normal sigma (rad) a measurement's quadric uses. The sigma_n^2 I term is what holds
  /// a vertex along the surface; a tilted measured normal leaks its offset into a tangential move
  /// by about tilt / (sqrt(N) sigma_n^2) after N measurements, so the quadric may not trust D's
  /// normal more than this.
  double min_sigma_n = 1.0;
};

struct VertexUpdateStats {
  std::size_t measurements = 0;     // supporting pixels used
  std::size_t vertices_touched = 0; // vertices that gathered a measurement
  std::size_t vertices_moved = 0;
  std::size_t vertices_clamped = 0; // moved to the bound instead of their minimiser
  double mean_move_m = 0;
  std::size_t patches_updated = 0;  // Embree objects refitted
  double gather_ms = 0, accumulate_ms = 0, solve_ms = 0, move_ms = 0;
};

namespace detail {
/// The axial noise sigma (m) of a depth z under the mode's sigma: z-buffer values have d'(z) =
/// (fn/(f-n)) / z^2, so sigma_z = sigma_d z^2 (f-n)/(fn); metres: sigma (times z^2 when scaled).
double axialSigma(const VertexUpdateParams& p, const Intrinsics& K, double z_m);
/// The normal of D at a pixel, in the camera frame, facing the camera, from the gradient of 1/z over
/// +-r pixels (three rows or columns averaged): on a plane n^T X = c, 1/z = (n_x u' + n_y v' + n_z)/c
/// with u' = (u - cx)/fx, so n is (fx dw/du, fy dw/dv, w - u' fx dw/du - v' fy dw/dv). False if a
/// tap is unmeasured or off the pixel's surface. `sigma_n2` receives the normal's variance for an
/// axial noise sigma_z: 2 sigma_z^2 / (3 (2 r z / f)^2), at most 1.
/// `inv_z`, if given, holds 1/z of every pixel (0 where unmeasured), computed once for a frame.
bool depthNormal(const DepthImage& D, const Intrinsics& K, int col, int row, int r, const VertexUpdateParams& p,
                 double sigma_z, Vec3d& n_C, double& sigma_n2, const float* inv_z = nullptr);
/// The same with the run's units built once by the caller.
bool depthNormalIn(const DepthImage& D, const Intrinsics& K, const DepthUnits& u, int col, int row, int r,
                   const VertexUpdateParams& p, double sigma_z, Vec3d& n_C, double& sigma_n2, const float* inv_z);
/// Adds the probabilistic plane quadric (normal n, anchor a, normal variance sigma_n2) with weight
/// w to a vertex's state (relative to its x0).
void addPlane(VertexState& s, const Vec3d& n, const Vec3d& a_W, double sigma_n2, double w);
/// The same with the anchor given relative to the vertex's x0 (d = a - x0).
void addPlaneAt(VertexState& s, const Vec3d& n, const Vec3d& d, double sigma_n2, double w);
/// What updateVertices adds per face and vertex: the sums A = sum w (n n^T + sigma_n^2 I) and rn =
/// sum w (1 + sigma_n^2) r n of planes anchored at the vertex's foot points (offset - n r): equal
/// to addPlaneAt for each of them with d = offset - n r.
void addFootPointSums(VertexState& s, const float A[6], const float rn[3]);
/// The minimiser of a vertex's quadric, x0 if the quadric is empty or singular.
Vec3d minimiser(const VertexState& s);
}  // namespace detail

/// The first observation of each vertex of a new surface S from its pixel (`vertex_pixel`, one per
/// vertex), for MeshMap::add.
std::vector<FirstObservation> firstObservations(const Frame& frame, const TriangleMesh& S,
                                                const std::vector<std::uint32_t>& vertex_pixel, const VertexUpdateParams& p);

/// The update of one frame: the supporting measurements (the map explains D within `explained`) of
/// every stride_px-th pixel refine the vertices of the faces their rays hit (E with ids and
/// barycentrics), and the vertices whose minimiser moved far enough move in both copies.
/// `stamp` tells this update from the last (the mapper's frame counter).
VertexUpdateStats updateVertices(MeshMap& map, const Frame& frame, const RayHits& E, const VertexUpdateParams& p, int stamp);

}  // namespace mabdi
