#pragma once
// The steps of one MABDI frame as free functions over plain data (../shared/MABDI.md):
//   1. expectedDepth   E = render(M, P) with exactly the frame's camera
//   2. classify        which pixels of D are novel; which may be triangle corners
//   3. triangulateGrid triangles on the image grid over the usable pixels, back-projected
//   4. appendSurface   append S to the global OpenMesh mesh M
// The append-everything baseline uses the same triangulation with nothing classified.
#include <cstdint>
#include <string>
#include <vector>

#include "core/mesh.hpp"
#include "core/types.hpp"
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
};

struct ClassifyResult {
  PixelMask novel;   // valid pixels of D that the map does not explain
  PixelMask usable;  // pixels that may be triangle corners (novel, valid, not on a discontinuity)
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
}  // namespace detail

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

/// Step 2. `E` may be empty (no map yet: every valid pixel is novel).
ClassifyResult classify(const DepthImage& D, const DepthImage& E, const Intrinsics& K,
                        const ClassifyParams& p);
/// The same into `out`, reusing its buffers.
void classify(const DepthImage& D, const DepthImage& E, const Intrinsics& K, const ClassifyParams& p,
              ClassifyResult& out);

// ---- adaptive mode (the 2013 proposal): four sets and removals --------------------------------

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
/// Metric end of the band of a measured depth z: the farthest expected depth that still calls the
/// pixel supporting (z-buffer z + t_zbuf), with a little slack; infinity when the band reaches the
/// far plane (there, no hit may be supporting too).
float bandEndMetric(double z_m, double near_m, double far_m, double t_zbuf);
/// Metric end of a ray through a pixel without a measurement (free space): a hit beyond it could
/// not be a removal candidate (z-buffer value 1 - t_zbuf), with the same slack; at most far_m.
float freeSpaceEndMetric(double near_m, double far_m, double t_zbuf);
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
RunComponents runComponents(const PixelMask& mask, int W, int H);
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

/// Usable corners for the append-everything baseline: valid pixels off discontinuities
/// (metric test on D).
PixelMask validNonDiscontinuous(const DepthImage& D, double discontinuity_m, bool scale_by_z2,
                                std::size_t* usable = nullptr);

/// Step 3: every 2x2 block gives (p, p+1, p+W) and (p+1, p+W+1, p+W), p = row*W + col; a triangle
/// is kept iff its three pixels are usable. Unreferenced vertices are dropped. World frame.
/// If `tri_pixel` is given it receives, per triangle, the index p of its 2x2 block's top-left pixel.
TriangleMesh triangulateGrid(const DepthImage& D, const PixelMask& usable, const Intrinsics& K,
                             const Isometry3d& T_W_C, std::vector<std::uint32_t>* tri_pixel = nullptr);

/// A piece of a surface: its triangles (local vertex indices) and, per triangle, its index in the
/// surface it came from.
struct SurfacePatch {
  TriangleMesh mesh;
  std::vector<std::uint32_t> source_face;
};
/// Split a grid surface into spatially compact patches by square image tiles of `tile_px` pixels,
/// so every patch gets a tight bounding box in the map's BVH.
std::vector<SurfacePatch> splitByImageTiles(const TriangleMesh& S, const std::vector<std::uint32_t>& tri_pixel,
                                            int width_px, int tile_px);

/// Step 4: append S to M; returns the number of faces added (always S's face count: a face that
/// OpenMesh cannot link non-manifoldly is added on its own copies of its vertices). `faces`, if
/// given, receives the handle of each triangle of S.
std::size_t appendSurface(OmMesh& M, const TriangleMesh& S, std::vector<OmMesh::FaceHandle>* faces = nullptr);

}  // namespace mabdi
