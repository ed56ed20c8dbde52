#pragma once
// Stage 0 of a MABDI frame on a real sensor: clean the depth image before anything is classified
// or meshed (SurfelMeshing's and ElasticFusion's input stages, ../shared/MABDI.md):
//   * depth edges: neighbours whose depths differ by more than a surface at the steepest kept angle
//     and the noise can explain are on two surfaces; the far pixel of each such pair (the mixed,
//     "flying" ones between them lie behind the nearer surface) and those within `erode_px` of it on
//     its surface are dropped (or both sides, with erode_both_sides);
//   * isolated pixels: fewer than `min_neighbours` of the 8 neighbours measured on the same surface;
//   * grazing views: the angle between the ray and the surface normal (from the depth gradient,
//     optionally of a bilateral-smoothed copy) above `max_angle_deg`;
//   * optionally, a weight per pixel that falls off towards the image periphery.
// A free function over plain data; the counts of what it drops go to the frame's counters.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/types.hpp"

namespace mabdi {

struct CleanParams {
  /// Steepest surface kept (and the slope the edge test allows), degrees from the ray
  /// (SurfelMeshing drops views past 85 degrees).
  double max_angle_deg = 85.0;
  /// The edge test's allowance for noise: this many sigmas of the difference of two pixels,
  /// sqrt(2) sigma_axial(z).
  double edge_sigmas = 3.0;
  /// The steepest slope the edge test allows between two neighbours, degrees (a neighbour of a
  /// pixel at depth z on a surface at angle a lies (z / f) tan(a) deeper).
  double edge_slope_deg = 75.0;
  int erode_px = 2;          // drop pixels within this many pixels (Chebyshev) of a depth edge
  /// Drop and erode both sides of an edge; false: only its far side (the mixed pixels and the
  /// background next to an object; the object's own rim, the nearer side, is kept).
  bool erode_both_sides = false;
  int min_neighbours = 5;    // of the 8 neighbours measured on the same surface; 0: no test
  /// Normals for the grazing test from a bilateral-smoothed copy of the depth with this spatial
  /// sigma in pixels (and a range sigma of 5% of the depth); 0: from the raw depth.
  double bilateral_px = 0;
  int normal_px = 2;         // the depth gradient over +-this many pixels
  /// Weight of a pixel at r pixels from the image centre: 1 / (1 + (r / periphery_px)^10)
  /// (ScalableFusion's growth of sigma, squared); 0: every weight 1 (no image is made).
  double periphery_px = 0;
};

struct CleanStats {
  std::size_t edge_px = 0;      // on a depth edge (the mixed pixels among them)
  std::size_t eroded_px = 0;    // within erode_px of one
  std::size_t isolated_px = 0;
  std::size_t grazing_px = 0;
  std::size_t kept_px = 0;
};

namespace detail {
constexpr std::uint8_t kNearSide = 1, kFarSide = 2;
/// Where a measured pixel differs from a measured 4-neighbour by more than the edge test allows:
/// kNearSide if it is the nearer of such a pair, kFarSide if the farther (both may be set).
std::vector<std::uint8_t> depthEdges(const DepthImage& D, const Intrinsics& K, const SigmaModel& sigma,
                                     const CleanParams& p);
/// The same into `edge` (its buffer reused).
void depthEdgesInto(const DepthImage& D, const Intrinsics& K, const SigmaModel& sigma, const CleanParams& p,
                    std::vector<std::uint8_t>& edge);
/// An edge-preserving smoothed copy of D: a separable bilateral filter (rows, then columns) with
/// spatial sigma `sigma_px` and range sigma 5% of the depth; unmeasured pixels stay unmeasured.
DepthImage bilateral(const DepthImage& D, double sigma_px);
}  // namespace detail

/// Temporal agreement (SurfelMeshing keeps a pixel only where the neighbouring frames agree within
/// 2% of its depth; this is the causal half, the frame before): every pixel set in `mask` whose
/// measurement, seen from the previous frame's camera, does not land on a measurement of the
/// previous frame within `tolerance` (a fraction of the depth) is cleared. Returns how many.
std::size_t keepAgreeing(const DepthImage& D, const Intrinsics& K, const Isometry3d& T_W_C, const DepthImage& prev_D,
                         const Intrinsics& prev_K, const Isometry3d& prev_T_W_C, double tolerance, std::vector<std::uint8_t>& mask);

/// Cleans `D` into `out` (same size; dropped pixels unmeasured). `weight`, when periphery_px > 0
/// and given, receives one weight per pixel.
CleanStats cleanInput(const DepthImage& D, const Intrinsics& K, const SigmaModel& sigma, const CleanParams& p,
                      DepthImage& out, std::vector<float>* weight = nullptr);

}  // namespace mabdi
