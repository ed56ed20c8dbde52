#pragma once
// Step 2 of a MABDI frame: which pixels of D the map does not explain.
//   * reference / metric (the 2016 thesis): novel pixels, and the grid triangulation's corners;
//   * adaptive (the 2013 proposal): the four sets D_u, D_s, D_n, D_r, with blob analysis.
#include <cstdint>
#include <string>
#include <vector>

#include "core/types.hpp"
#include "mabdi/depth_units.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

/// Per-pixel flags, row-major, 1 = set.
using PixelMask = std::vector<std::uint8_t>;

/// How pixels are classified and which may be triangle corners.
struct ClassifyParams {
  /// "reference": the 2016 implementation, thresholds in normalised z-buffer units
  /// d = f/(f-n)(1 - n/z) with the sensor's n..f, applied after known pixels are pushed to the far
  /// plane (so novel regions lose their one-pixel right/lower border). "metric": thresholds in
  /// metres, known pixels simply masked.
  std::string mode = "reference";
  double classify_zbuf = 0.01;        // reference: novel if |dD - dE| > this
  double discontinuity_zbuf = 0.01;   // reference: |d - d_right| or |d - d_down| > this
  double far_plane_zbuf = 0.99;       // reference: d >= this is invalid
  double classify_m = 0.01;           // metric: novel if |D - E| > classify_m (x z^2 if scaled)
  double discontinuity_m = 0.01;      // metric: neighbour |dz| > discontinuity_m (x z^2 if scaled)
  bool scale_by_z2 = true;            // metric: thresholds multiplied by z^2 (z in m)
  bool corners = true;                // also find the grid triangulation's corners (`usable`)
};

struct ClassifyResult {
  PixelMask novel;   // valid pixels of D that the map does not explain
  PixelMask usable;  // pixels that may be grid-triangle corners (novel, valid, not on a discontinuity); all 0 without `corners`
  std::size_t valid_pixels = 0;
  std::size_t novel_pixels = 0;
  std::size_t usable_pixels = 0;
};

namespace detail {
/// Pixels whose absolute difference to the right or lower neighbour exceeds the threshold
/// (threshold(z) = t, or t z^2 when scaled). With `valid_only`, pairs with an invalid pixel are
/// not compared (metric mode); otherwise every value is compared (reference mode on d images).
PixelMask discontinuities(const std::vector<float>& img, int W, int H, double t, bool scale_by_z2,
                          bool valid_only);
/// The reference's corners from its z-buffer image dD (known and invalid pixels at the far plane):
/// d < far_plane_zbuf and no jump above discontinuity_zbuf to the right or lower neighbour.
/// Returns the number of usable pixels.
std::size_t usableFromZbuffer(const std::vector<float>& dD, int W, int H, const ClassifyParams& p, PixelMask& usable);
}  // namespace detail

/// Step 2. `E` may be empty (no map yet: every valid pixel is novel).
ClassifyResult classify(const DepthImage& D, const DepthImage& E, const Intrinsics& K,
                        const ClassifyParams& p);
/// The same into `out`, reusing its buffers.
void classify(const DepthImage& D, const DepthImage& E, const Intrinsics& K, const ClassifyParams& p,
              ClassifyResult& out);

// ---- with removal (the 2013 proposal): four sets and removals ----------------------------------

enum class PixelSet : std::uint8_t { kInvalid = 0, kUnseen, kSupporting, kNew, kRemoved };

struct AdaptiveParams {
  double classify_zbuf = 0.01;   // |dD - dE| above this (z-buffer units, as the reference) is a change
  int min_blob_px = 100;         // connected D_n / D_r regions smaller than this count as supporting
  int removal_erode_px = 2;      // D_r is opened by this many pixels first (drops thin silhouette strips)
  /// D_r candidates that overhang (detail::overhangs) a supporting pixel at most this many pixels
  /// away are no evidence of a removal: a map's rim, seen from a new pose, stands over the
  /// background next to a silhouette. They stay candidates for remembered patches. 0 disables.
  int removal_edge_guard_px = 5;
  /// A pixel without a measurement is free space up to the far limit (true for the simulator; a
  /// real sensor also fails on dark or specular surfaces): map surface in front of it is D_r.
  bool miss_is_free_space = false;
};

struct AdaptiveClassification {
  std::vector<PixelSet> set;     // per pixel
  PixelMask removal_candidates;  // per pixel: E in front of D by more than the threshold, before blobs
  /// Pixels per set; whoever changes `set` afterwards (promotions, removals) keeps them in step.
  std::size_t unseen = 0, supporting = 0, new_object = 0, removed = 0;
  /// Per pixel: D in z-buffer units where the pixel is novel (D_u or D_n), 1 (the far plane)
  /// elsewhere: the input of the corner rule (novelUsable). Kept in step the same way.
  std::vector<float> novel_zbuf;
};

namespace detail {
/// The z-buffer value of a metric depth in float, as classifyAdaptive computes it (bit for bit).
inline float zbufferFloat(float z_m, double near_m, double far_m) {
  return static_cast<float>(far_m / (far_m - near_m)) - static_cast<float>(far_m / (far_m - near_m) * near_m) / z_m;
}
/// A mask's 4-connected components as row runs: run i covers columns [c0, c1) of its row and
/// belongs to component comp[i]; runs are in raster order, those of row y at
/// [row_begin[y], row_begin[y + 1]).
struct Run {
  int row, c0, c1;
};
struct RunComponents {
  std::vector<Run> runs;
  std::vector<std::uint32_t> comp;     // per run
  std::vector<std::uint32_t> size_px;  // per component
  std::vector<std::uint32_t> row_begin;
};
/// With `eight_connected`, diagonal neighbours join too.
RunComponents runComponents(const PixelMask& mask, int W, int H, bool eight_connected = false);
/// Per region of `rc` (the components of `mask`): 1 if at least `min_px` of its pixels survive
/// the opening of `mask` by `r` (openMask), computed on the region's own pixels only.
std::vector<std::uint8_t> regionsWithCore(const PixelMask& mask, int W, int H, const RunComponents& rc, int r,
                                          std::size_t min_px);
/// Keep only the 4-connected components of `mask` with at least `min_px` pixels; with `core`, the
/// pixels counted are those of the component that are also in `core` (whole components are kept).
PixelMask keepLargeBlobs(const PixelMask& mask, int W, int H, int min_px, const PixelMask* core = nullptr);
/// Overhang test of D_r candidates: the pixels of `query` whose expected depth E lies within
/// `t_zbuf` of the measured depth of a supporting pixel (|dE - dD| <= t_zbuf) at most `r` pixels
/// away (Chebyshev): the map surface there continues a surface the sensor sees next to it, as a
/// map's rim does where it overhangs a silhouette seen from a new pose. Other pixels give 0.
PixelMask overhangs(const DepthImage& D, const DepthImage& E, const Intrinsics& K, double t_zbuf, int r,
                    const PixelMask& query);
/// Morphological opening (erode then dilate, 4-neighbourhood) by `r` pixels, within `mask`.
PixelMask openMask(const PixelMask& mask, int W, int H, int r);
/// The same opening, computed (and set) only inside rows [row0, row1] x columns [col0, col1].
PixelMask openMaskIn(const PixelMask& mask, int W, int H, int r, int row0, int row1, int col0, int col1);
}  // namespace detail

/// Adaptive step 3's corners: the reference's corner rule (usable = d < far_plane_zbuf and no
/// right/lower jump above discontinuity_zbuf) on `ac.novel_zbuf`, the image of the novel pixels
/// (D_u and D_n) with every other pixel pushed to the far plane.
void novelUsable(const AdaptiveClassification& ac, int W, int H, const ClassifyParams& p, PixelMask& usable);

/// The proposal's four sets for the valid pixels of D, from E: D_u (no hit), D_s (|dD - dE| within
/// the threshold), D_n (E behind D: something new in front), D_r (E in front of D: the known
/// surface is gone). Blob analysis demotes small D_n / D_r regions to D_s.
AdaptiveClassification classifyAdaptive(const DepthImage& D, const DepthImage& E, const Intrinsics& K,
                                        const AdaptiveParams& p);
/// The same into `out`, reusing its buffers.
void classifyAdaptive(const DepthImage& D, const DepthImage& E, const Intrinsics& K, const AdaptiveParams& p,
                      AdaptiveClassification& out);

// ---- evidence pipeline (mabdi/evidence.hpp): bounded rays, no blob analysis --------------------

/// The sets of the measured pixels of D against E (expectedDepthBand): D_s where |D - E| <=
/// `explained`, D_r (a conflict: the sensor sees through the map) where E lies in front of D by
/// more than `free_space`, D_u where no ray hit anything (unmapped), D_n where the map lies behind
/// the band (something stands in front of it): D_n regions count only if at least `min_blob_px`
/// of their pixels survive an opening by `erode_px` (detail::regionsWithCore; speckle and thin
/// strips of noise or pose error are no new object); the rest, and a pixel between the two
/// thresholds, are kInvalid (they speak for nothing and add nothing). Thresholds through `u`
/// (the run's units, or sigmas of its sensor model). novel_zbuf is not filled.
void classifyBand(const DepthImage& D, const DepthImage& E, const DepthUnits& u, double explained, double free_space,
                  int min_blob_px, int erode_px, AdaptiveClassification& out);
/// Grid corners of the novel pixels (D_u and D_n of `ac`): novel, and no jump above
/// `discontinuity` to a measured right or lower neighbour (borders kept, as in the metric mode).
void novelCorners(const AdaptiveClassification& ac, const DepthImage& D, const DepthUnits& u, double discontinuity,
                  PixelMask& usable);

/// Usable corners for the append-everything baseline: valid pixels off discontinuities
/// (metric test on D).
PixelMask validNonDiscontinuous(const DepthImage& D, double discontinuity_m, bool scale_by_z2,
                                std::size_t* usable = nullptr);

/// D_r candidates demoted by the blob analysis whose rays hit a `remembered` map object (one flag per
/// object, see MeshMap::rememberedPatches) become D_r again; `promoted` marks them (left empty if
/// none). Returns how many.
std::size_t promoteRemembered(AdaptiveClassification& ac, const RayHits& E, const std::vector<std::uint8_t>& remembered,
                              PixelMask& promoted);

}  // namespace mabdi
