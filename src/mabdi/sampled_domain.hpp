#pragma once
// Private to the sampled triangulation's files (triangulate_sampled.cpp, the only includer of CGAL;
// sampled_domain.cpp): the per-pixel domain of one frame and the scans of its triangles, and the
// mask steps before it.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "mabdi/depth_units.hpp"
#include "mabdi/triangulate_sampled.hpp"

namespace mabdi::sampled_detail {

// Per-pixel flags of the domain.
enum : std::uint8_t {
  kOmega = 1,    // in the domain: novel, or the ring
  kNovel = 2,    // to be meshed
  kRing = 4,     // known, on the map's surface, next to a novel pixel
  kContour = 8,  // a domain pixel with a 4-neighbour outside the domain, outside the image, or across a discontinuity
  kVertex = 16,
};

constexpr std::int64_t kSplitSearchPx = 64;  // see Domain::scan

using Units = DepthUnits;

std::uint64_t pixelHash(std::uint64_t seed, int frame, std::size_t px);
/// 8-connected components of `mask` with fewer than min_px pixels are cleared from it (and from the
/// flags); returns the pixels left.
std::size_t dropSmallRegions(PixelMask& mask, int W, int H, int min_px);
/// A novel pixel on a depth edge of D (a 4-neighbour unmeasured, outside the image, beyond the far
/// plane or across a discontinuity) next to a pixel the map explains on its surface is the map's
/// own silhouette seen again: a pose that moves by a fraction of a pixel moves the silhouette's
/// pixel centres in and out of the map's border, so such strips of pixels would be meshed anew
/// every frame. They are cleared from `novel`, unless they touch a novel pixel that is neither on
/// an edge nor next to the map (then they are the corner of a wide new region). In parallel over
/// rows; `sil` is scratch. Returns how many.
std::size_t dropSilhouettes(const DepthImage& D, const DepthImage& E, const DepthUnits& u, const SampledParams& p,
                            float z_far, PixelMask& novel, PixelMask& sil);
/// Symmetric mean of the affine values around a novel pixel: each pair of opposite 8-neighbours
/// counts if both are measured and on the centre's surface, so a plane keeps its value exactly (in
/// z-buffer units) even at a region's border.
float smoothedAffine(const DepthImage& D, const Units& u, double disc, int col, int row, int W, int H);

inline std::int64_t floorDiv(std::int64_t a, std::int64_t b) {
  std::int64_t q = a / b;
  if ((a % b != 0) && ((a < 0) != (b < 0))) --q;
  return q;
}

// The domain of one frame and the scans of its triangles.
struct Domain {
  int W = 0, H = 0;
  const Units* u = nullptr;
  const SampledParams* p = nullptr;
  std::vector<std::uint8_t> flags;
  std::vector<float> z;  // vertex depth (metres) of domain pixels: D (smoothed) for novel, E for the ring
  std::vector<float> w;  // the affine value of z (see Units)

  float codeAt(std::size_t i) const { return u->zbuf ? w[i] : z[i]; }
  float tolAt(std::size_t i) const { return u->thrAxial(p->max_error_sigmas * p->sensor_sigma, z[i]); }

  struct Scan {
    bool valid = true;         // every pixel strictly inside is in the domain, and no edge spans a discontinuity
    bool touches_novel = false;  // a vertex or a covered pixel is novel
    float worst = 0.0f;        // largest error / tolerance over the covered novel non-vertex pixels
    std::uint32_t worst_px = 0;
    std::uint32_t novel_px = 0;  // a novel pixel strictly inside (for an invalid face), if any
    bool has_novel_px = false;
  };

  bool edgeOnOneSurface(std::uint32_t a, std::uint32_t b) const {
    const std::int64_t x0 = a % W, y0 = a / W, dx = static_cast<std::int64_t>(b % W) - x0, dy = static_cast<std::int64_t>(b / W) - y0;
    const std::int64_t steps = std::max(std::abs(dx), std::abs(dy));
    std::size_t prev = a;
    std::int64_t px = x0, py = y0;
    for (std::int64_t k = 1; k <= steps; ++k) {
      // Nearest lattice point, in integers: round(k d / steps).
      const std::int64_t x = x0 + floorDiv(2 * k * dx + steps, 2 * steps), y = y0 + floorDiv(2 * k * dy + steps, 2 * steps);
      const std::size_t i = static_cast<std::size_t>(y) * W + x;
      if (!(flags[i] & kOmega)) return false;
      const float t = u->thrJump(p->discontinuity, z[prev]) * static_cast<float>(std::abs(x - px) + std::abs(y - py));
      if (std::abs(codeAt(i) - codeAt(prev)) > t) return false;
      prev = i;
      px = x;
      py = y;
    }
    return true;
  }

  enum class ScanMode {
    kKeep,    // validity, and whether it touches a novel pixel (stops at the first pixel outside)
    kRefine,  // also the largest error of a valid face; for an invalid one, a novel pixel strictly inside
  };
  // Scans the triangle of pixels a, b, c (counterclockwise in (col, row)). `covered`, if given,
  // receives the novel non-vertex pixels inside or on the edges.
  // Stays whole: one raster walk over the triangle, its edge steps and running worst kept in registers.
  Scan scan(std::uint32_t a, std::uint32_t b, std::uint32_t c, ScanMode mode, std::vector<std::uint32_t>* covered = nullptr) const {
    Scan s;
    const bool refine = mode == ScanMode::kRefine;
    const std::uint32_t id[3] = {a, b, c};
    std::int64_t x[3], y[3];
    for (int k = 0; k < 3; ++k) {
      x[k] = id[k] % W;
      y[k] = id[k] / W;
      s.touches_novel = s.touches_novel || (flags[id[k]] & kNovel);
    }
    // No edge may leave the domain or span a discontinuity: the pixels along it (one per step of
    // its longer axis, rounded) are domain pixels, each on the surface of the one before.
    for (int k = 0; k < 3 && s.valid; ++k) s.valid = edgeOnOneSurface(id[k], id[(k + 1) % 3]);
    // An invalid face is searched for a novel pixel to split it only while it is small: large ones
    // bridge gaps between regions and hold none (searching them cost more than the pixels gained).
    const std::int64_t area2 = (x[1] - x[0]) * (y[2] - y[0]) - (y[1] - y[0]) * (x[2] - x[0]);
    const bool split_search = refine && area2 <= 2 * kSplitSearchPx;
    if (!s.valid && !split_search) return s;
    if (area2 <= 0) {
      s.valid = false;
      return s;
    }
    const std::int64_t ymin = std::max<std::int64_t>(0, std::min({y[0], y[1], y[2]}));
    const std::int64_t ymax = std::min<std::int64_t>(H - 1, std::max({y[0], y[1], y[2]}));
    const double inv_area = 1.0 / static_cast<double>(area2);
    for (std::int64_t yy = ymin; yy <= ymax; ++yy) {
      // Each edge (i -> j) keeps e(x) = (xj - xi)(yy - yi) - (yj - yi)(x - xi) >= 0 (inside or on
      // it); strictly inside where > 0. Exact in integers.
      std::int64_t lo = 0, hi = W - 1, slo = 0, shi = W - 1;
      bool empty = false;
      for (int k = 0; k < 3 && !empty; ++k) {
        const int l = (k + 1) % 3;
        const std::int64_t dy = y[l] - y[k];
        const std::int64_t C = (x[l] - x[k]) * (yy - y[k]) + dy * x[k];  // e(x) = C - dy x
        if (dy > 0) {
          hi = std::min(hi, floorDiv(C, dy));
          shi = std::min(shi, -floorDiv(-C, dy) - 1);  // x < C / dy
        } else if (dy < 0) {
          lo = std::max(lo, -floorDiv(C, -dy));  // x >= C / dy: ceil(C / dy) = -floor(C / -dy)
          slo = std::max(slo, floorDiv(C, dy) + 1);
        } else if (C < 0) {
          empty = true;
        } else if (C == 0) {
          slo = W;  // on the edge's line: nothing strictly inside this row
        }
      }
      if (empty || lo > hi) continue;
      const std::size_t row0 = static_cast<std::size_t>(yy) * W;
      // Strictly inside: never a vertex (a Delaunay face holds none), so an inner domain pixel.
      for (std::int64_t xx = std::max(slo, lo); xx <= std::min(shi, hi); ++xx) {
        const std::uint8_t f = flags[row0 + xx];
        if (!(f & kOmega)) {
          s.valid = false;
          if (!split_search || s.has_novel_px) return s;
        }
        if ((f & kNovel) && !s.has_novel_px) {
          s.touches_novel = s.has_novel_px = true;
          s.novel_px = static_cast<std::uint32_t>(row0 + xx);
          if (!s.valid) return s;  // an invalid face to split: this pixel goes in
        }
      }
      if (!s.valid || (!refine && !covered && s.touches_novel)) continue;
      // Inside or on an edge: a novel pixel on an edge (between two ring vertices, say) counts too.
      // The weights are linear along the row: l0 = l0_0 + dl0 xx, l1 likewise.
      const double l0_0 = static_cast<double>((x[2] - x[1]) * (yy - y[1]) + (y[2] - y[1]) * x[1]) * inv_area;
      const double l1_0 = static_cast<double>((x[0] - x[2]) * (yy - y[2]) + (y[0] - y[2]) * x[2]) * inv_area;
      const double dl0 = -static_cast<double>(y[2] - y[1]) * inv_area, dl1 = -static_cast<double>(y[0] - y[2]) * inv_area;
      for (std::int64_t xx = lo; xx <= hi; ++xx) {
        const std::size_t i = row0 + xx;
        if ((flags[i] & (kNovel | kVertex)) != kNovel) continue;
        s.touches_novel = true;
        if (covered) covered->push_back(static_cast<std::uint32_t>(i));
        if (!refine) continue;
        // The interpolated affine value (exact over the rendered triangle) and its error.
        const double l0 = l0_0 + dl0 * static_cast<double>(xx), l1 = l1_0 + dl1 * static_cast<double>(xx);
        const double wi = l0 * w[a] + l1 * w[b] + (1.0 - l0 - l1) * w[c];
        const double err = u->zbuf ? std::abs(w[i] - wi) : std::abs(z[i] - 1.0 / wi);
        const float ratio = static_cast<float>(err / tolAt(i));
        if (ratio > s.worst) {
          s.worst = ratio;
          s.worst_px = static_cast<std::uint32_t>(i);
        }
      }
    }
    return s;
  }
};

}  // namespace mabdi::sampled_detail
