#pragma once
// Step 3 of a MABDI frame, sampled (the 2013 proposal, "How will it work?"): the triangulation T of
// the novel part of D from a few vertices instead of every pixel.
//   1. where more vertices are needed: the feature image F = (|D * K_S| + |D * K_L|) * K_G, with
//      K_S and K_L Laplacian stencils at a small and a large spacing and K_G a Gaussian, over the
//      novel pixels only, in the run's units (z-buffer values, or metres);
//   2. the vertices: the outline of every region and both sides of every depth discontinuity,
//      always; inside, pixels drawn with a probability that grows with F above its noise floor,
//      at a floor density; optionally refined by greedy insertion (the pixel of largest error goes
//      in until every triangle is within a noise-tied tolerance of the depths it covers);
//   3. the connectivity: a 2D Delaunay triangulation of the vertices on the image plane (CGAL,
//      confined to triangulate_sampled.cpp); triangles that leave the domain or span a depth
//      discontinuity are dropped, the rest back-projected with the frame's camera.
// Novel pixels on a depth edge of D next to the map's explained surface are that surface's own
// silhouette seen again from a new pose (its pixel centres move in and out of the map's border by
// a fraction of a pixel): they are not meshed.
// Merged boundaries: the domain is the novel pixels plus a one-pixel ring of the known pixels
// around them whose expected depth E explains D (the map's own surface, seen there). Ring vertices
// take their depth from E, so the new surface starts on the map's surface and no crack is left
// between them; triangles with ring vertices only (the map's surface again) are dropped.
#include <cstdint>
#include <vector>

#include "core/mesh.hpp"
#include "core/types.hpp"
#include "mabdi/classify.hpp"
#include "mabdi/depth_units.hpp"

namespace mabdi {

struct SampledParams : ModeThresholds {
  // ModeThresholds: the units of every depth value and threshold below (z-buffer values in
  // units zbuffer, metres in units metric); `explained` makes a known pixel part of
  // the ring, `sensor_sigma` sets F's noise floor and the refinement tolerance.
  double far_plane = 0.99;      // z-buffer units: novel pixels at or beyond it are not meshed
  // The feature image F.
  int feature_small_px = 1;        // spacing of K_S (a 5-point Laplacian)
  int feature_large_px = 4;        // spacing of K_L
  double feature_sigma_px = 1.5;   // K_G
  /// Sampling probability of an inner novel pixel: sample_floor + sample_gain * max(0, F / F_noise
  /// - 1.5), at most 1, where F_noise is F's mean response to the sensor noise alone (sensor_sigma).
  double sample_floor = 0.002;
  double sample_gain = 0.05;
  /// Greedy refinement: insert the worst pixel until every triangle lies within
  /// max_error_sigmas * sensor_sigma of the depths it covers (the vertex depths: smoothed ones
  /// with smooth_vertices, so that noise does not drive the count). 0: no refinement.
  double max_error_sigmas = 1.5;
  int max_refine_vertices = 200000;  // a bound on the insertions of one frame
  /// A vertex takes the mean of D over the symmetric pairs of its 8 neighbours on the same surface
  /// (exact on planes in z-buffer units; noise down by up to 3x); false: D at the pixel.
  bool smooth_vertices = true;
  /// Novel regions (8-connected) smaller than this are not meshed (outliers of the sensor).
  int min_region_px = 4;
  /// Join new regions to the map: the ring of known pixels around them enters the domain.
  bool join_borders = true;
  /// Contour pixels in the middle of a straight run of their region's outline are no vertices
  /// (the refinement puts back what the depths need): a thin strip costs a few faces, not one a pixel.
  bool prune_contours = false;
  std::uint64_t seed = 1;
};

struct SampledStats {
  std::size_t silhouette_px = 0;     // novel pixels on the map's silhouette, seen again: not meshed
  std::size_t novel_px = 0;          // pixels to mesh (after the silhouette and region size filters)
  std::size_t ring_px = 0;           // known pixels joined to them
  std::size_t forced_vertices = 0;   // outline and discontinuity sides
  std::size_t sampled_vertices = 0;  // drawn from F
  std::size_t inserted_vertices = 0; // greedy refinement
  std::size_t delaunay_faces = 0;
  std::size_t kept_faces = 0;
  std::size_t uncovered_px = 0;      // novel pixels no kept triangle covers (nor a vertex of one)
  double select_ms = 0, feature_ms = 0, domain_ms = 0, sample_ms = 0, delaunay_ms = 0, refine_ms = 0, filter_ms = 0;
};

namespace detail {
/// The feature image F at the pixels of `where` (0 elsewhere), from D in the units of `p`: pairs of
/// Laplacian taps that are unmeasured, outside the image or across a discontinuity are left out,
/// and the Gaussian counts unmeasured pixels as 0.
std::vector<float> featureImage(const DepthImage& D, const Intrinsics& K, const PixelMask& where, const SampledParams& p);
/// F's mean response to the sensor noise alone (sensor_sigma), in F's units.
double featureNoiseFloor(const SampledParams& p, double sigma);
}  // namespace detail

/// Step 3 (sampled): the triangulation of the `novel` pixels of D (valid, to be added), joined to the
/// map where E (may be empty: no map) explains the known pixels around them. World frame.
/// `tri_pixel`, if given, receives per triangle the pixel of its centroid; `vertex_pixel`, per
/// vertex, its pixel. Deterministic for a given seed and frame index.
TriangleMesh triangulateSampled(const DepthImage& D, const DepthImage& E, const PixelMask& novel, const Intrinsics& K,
                                const Isometry3d& T_W_C, const SampledParams& p, int frame_index,
                                std::vector<std::uint32_t>* tri_pixel = nullptr, SampledStats* stats = nullptr,
                                std::vector<std::uint32_t>* vertex_pixel = nullptr);

}  // namespace mabdi
