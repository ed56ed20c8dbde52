// Step 3 of a MABDI frame, sampled: feature image, vertex sampling, greedy refinement, Delaunay
// connectivity, merged borders. The only translation unit that includes CGAL.
#include "mabdi/triangulate_sampled.hpp"

#include <CGAL/Delaunay_triangulation_2.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Triangulation_face_base_2.h>
#include <CGAL/Triangulation_vertex_base_with_info_2.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <limits>
#include <queue>

#include "core/timing.hpp"
#include "mabdi/depth_units.hpp"
#include "mabdi/feature_image.hpp"
#include "sensor/noise.hpp"

namespace mabdi {
namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using VertexBase = CGAL::Triangulation_vertex_base_with_info_2<std::uint32_t, Kernel>;  // info: pixel index
using Tds = CGAL::Triangulation_data_structure_2<VertexBase, CGAL::Triangulation_face_base_2<Kernel>>;
using Delaunay = CGAL::Delaunay_triangulation_2<Kernel, Tds>;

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

std::uint64_t pixelHash(std::uint64_t seed, int frame, std::size_t px) {
  return detail::splitmix64(detail::splitmix64(seed * 0x9E3779B97F4A7C15ull + static_cast<std::uint64_t>(frame)) ^
                            static_cast<std::uint64_t>(px));
}

// 8-connected components of `mask` with fewer than min_px pixels are cleared from it (and from the
// flags); returns the pixels left.
std::size_t dropSmallRegions(PixelMask& mask, int W, int H, int min_px) {
  const detail::RunComponents rc = detail::runComponents(mask, W, H, /*eight_connected=*/true);
  std::size_t left = 0;
  for (std::size_t k = 0; k < rc.runs.size(); ++k) {
    const detail::Run& r = rc.runs[k];
    if (rc.size_px[rc.comp[k]] >= static_cast<std::uint32_t>(std::max(min_px, 1))) {
      left += static_cast<std::size_t>(r.c1 - r.c0);
      continue;
    }
    std::uint8_t* m = mask.data() + static_cast<std::size_t>(r.row) * W;
    std::fill(m + r.c0, m + r.c1, std::uint8_t{0});
  }
  return left;
}

// A novel pixel on a depth edge of D (a 4-neighbour unmeasured, outside the image, beyond the far
// plane or across a discontinuity) next to a pixel the map explains on its surface is the map's
// own silhouette seen again: a pose that moves by a fraction of a pixel moves the silhouette's
// pixel centres in and out of the map's border, so such strips of pixels would be meshed anew
// every frame. They are cleared from `novel`, unless they touch a novel pixel that is neither on
// an edge nor next to the map (then they are the corner of a wide new region). In parallel over
// rows; `sil` is scratch. Returns how many.
std::size_t dropSilhouettes(const DepthImage& D, const DepthImage& E, const DepthUnits& u, const SampledParams& p,
                            float z_far, PixelMask& novel, PixelMask& sil) {
  const int W = D.width_px, H = D.height_px;
  const float* z = D.depth_m.data();
  const float* e = E.depth_m.data();
  auto explained = [&](std::size_t i) {
    return isValidDepth(z[i]) && isValidDepth(e[i]) && std::abs(u.code(z[i]) - u.code(e[i])) <= u.thr(p.explained, z[i]);
  };
  enum : std::uint8_t { kEdge = 1, kNearMap = 2 };
  sil.assign(D.size(), 0);
  auto forNovel = [&](auto&& f) {
    return tbb::parallel_reduce(
        tbb::blocked_range<int>(0, H, 8), std::size_t{0},
        [&](const tbb::blocked_range<int>& rg, std::size_t acc) {
          for (int row = rg.begin(); row < rg.end(); ++row) {
            const std::uint8_t* m = novel.data() + static_cast<std::size_t>(row) * W;
            for (const std::uint8_t* q = std::find(m, m + W, std::uint8_t{1}); q != m + W; q = std::find(q + 1, m + W, std::uint8_t{1}))
              acc += f(static_cast<int>(q - m), row);
          }
          return acc;
        },
        std::plus<std::size_t>());
  };
  const std::size_t candidates = forNovel([&](int col, int row) -> std::size_t {
    const std::size_t i = static_cast<std::size_t>(row) * W + col;
    const float c = u.code(z[i]), t = u.thrJump(p.discontinuity, z[i]);
    auto edge = [&](bool inside, std::size_t j) {
      return !inside || !isValidDepth(z[j]) || z[j] >= z_far || std::abs(u.code(z[j]) - c) > t;
    };
    const bool on_edge = edge(col > 0, i - 1) || edge(col + 1 < W, i + 1) || edge(row > 0, i - W) || edge(row + 1 < H, i + W);
    bool near_map = false;
    for (int dy = -1; dy <= 1 && !near_map; ++dy)
      for (int dx = -1; dx <= 1 && !near_map; ++dx) {
        const int rr = row + dy, cc = col + dx;
        if (rr < 0 || rr >= H || cc < 0 || cc >= W || (dx == 0 && dy == 0)) continue;
        const std::size_t j = static_cast<std::size_t>(rr) * W + cc;
        near_map = !novel[j] && explained(j) && std::abs(u.code(z[j]) - c) <= t;
      }
    sil[i] = static_cast<std::uint8_t>((on_edge ? kEdge : 0) | (near_map ? kNearMap : 0));
    return on_edge && near_map;
  });
  if (candidates == 0) return 0;
  // A candidate stays if a novel 8-neighbour lies deeper in a region (no edge, not next to the map).
  thread_local std::vector<std::uint32_t> drop_scratch;
  std::vector<std::uint32_t>& drop = drop_scratch;
  drop.clear();
  for (int row = 0; row < H; ++row) {
    const std::uint8_t* s = sil.data() + static_cast<std::size_t>(row) * W;
    for (int col = 0; col < W; ++col) {
      if (s[col] != (kEdge | kNearMap)) continue;
      bool deep = false;
      for (int dy = -1; dy <= 1 && !deep; ++dy)
        for (int dx = -1; dx <= 1 && !deep; ++dx) {
          const int rr = row + dy, cc = col + dx;
          if (rr < 0 || rr >= H || cc < 0 || cc >= W) continue;
          const std::size_t j = static_cast<std::size_t>(rr) * W + cc;
          deep = novel[j] && sil[j] == 0;
        }
      if (!deep) drop.push_back(static_cast<std::uint32_t>(row * W + col));
    }
  }
  for (std::uint32_t i : drop) novel[i] = 0;
  return drop.size();
}

// Floor division for integers (b != 0).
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

// Symmetric mean of the affine values around a novel pixel: each pair of opposite 8-neighbours
// counts if both are measured and on the centre's surface, so a plane keeps its value exactly (in
// z-buffer units) even at a region's border.
float smoothedAffine(const DepthImage& D, const Units& u, double disc, int col, int row, int W, int H) {
  const std::size_t i = static_cast<std::size_t>(row) * W + col;
  const float z0 = D.depth_m[i];
  const float c0 = u.code(z0), w0 = u.affine(z0);
  const float t = u.thrJump(disc, z0);
  float sum = w0;
  int n = 1;
  static constexpr int kPairs[4][2] = {{1, 0}, {0, 1}, {1, 1}, {1, -1}};
  for (const auto& d : kPairs) {
    const int c1 = col + d[0], r1 = row + d[1], c2 = col - d[0], r2 = row - d[1];
    if (c1 < 0 || c1 >= W || c2 < 0 || c2 >= W || r1 < 0 || r1 >= H || r2 < 0 || r2 >= H) continue;
    const float za = D.depth_m[static_cast<std::size_t>(r1) * W + c1], zb = D.depth_m[static_cast<std::size_t>(r2) * W + c2];
    if (!isValidDepth(za) || !isValidDepth(zb)) continue;
    if (std::abs(u.code(za) - c0) > t || std::abs(u.code(zb) - c0) > t) continue;
    sum += u.affine(za) + u.affine(zb);
    n += 2;
  }
  return sum / static_cast<float>(n);
}

}  // namespace


// ---- the stages of one sampled triangulation ----------------------------------------------------

namespace {

using PointList = std::vector<std::pair<Kernel::Point_2, std::uint32_t>>;

// Buffers reused from call to call (each thread its own; bound to references before parallel code).
struct Scratch {
  PixelMask novel, sil, inner;
  std::vector<std::uint8_t> side;  // prune_contours: the sides of each contour pixel that are apart
  std::vector<std::uint8_t> covered, row_used;
  std::vector<std::uint32_t> vid;
  detail::FeatureWork fw;
  Domain dom;
};

// One call's inputs.
struct Ctx {
  const DepthImage& D;
  const DepthImage& E;
  const Intrinsics& K;
  const SampledParams& p;
  Units u;
  int W, H;
  std::size_t n;
  bool have_e;
  Scratch& s;
};

// The novel pixels to mesh: measured, in front of the far plane, not on the map's silhouette, in
// regions of at least min_region_px. Marks the rows that can hold domain pixels.
void selectNovel(Ctx& c, const PixelMask& novel_in, SampledStats& st) {
  PixelMask& novel = c.s.novel;
  novel.resize(c.n);
  // The far plane as a metric depth (z-buffer units only): d < far_plane <=> z < z_far.
  const float z_far = c.u.zbuf ? static_cast<float>(metricFromZbuffer(c.p.far_plane, c.K.min_depth_m, c.K.max_depth_m))
                               : std::numeric_limits<float>::infinity();
  const float* z = c.D.depth_m.data();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, c.n, 16384), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t i = rg.begin(); i < rg.end(); ++i) novel[i] = novel_in[i] && z[i] > 0.0f && z[i] < z_far;
  });
  if (c.have_e) st.silhouette_px = dropSilhouettes(c.D, c.E, c.u, c.p, z_far, novel, c.s.sil);
  st.novel_px = dropSmallRegions(novel, c.W, c.H, c.p.min_region_px);
  std::vector<std::uint8_t>& row_used = c.s.row_used;
  row_used.assign(c.H, 0);
  for (int row = 0; row < c.H; ++row) {
    const std::uint8_t* m = novel.data() + static_cast<std::size_t>(row) * c.W;
    if (std::find(m, m + c.W, std::uint8_t{1}) == m + c.W) continue;
    for (int r = std::max(0, row - 1); r <= std::min(c.H - 1, row + 1); ++r) row_used[r] = 1;
  }
}

// Runs f(i, col, row) for every pixel of the rows that can hold domain pixels, in parallel.
template <class F>
void forUsedRows(const Ctx& c, F&& f) {
  const std::vector<std::uint8_t>& row_used = c.s.row_used;
  tbb::parallel_for(tbb::blocked_range<int>(0, c.H, 8), [&](const tbb::blocked_range<int>& rg) {
    for (int row = rg.begin(); row < rg.end(); ++row) {
      if (!row_used[row]) continue;
      for (int col = 0; col < c.W; ++col) f(static_cast<std::size_t>(row) * c.W + col, col, row);
    }
  });
}

// A known pixel joins the domain when the map explains it (|D - E| within the threshold) and a
// novel 8-neighbour lies on its surface; its vertex is the map's own point, at E.
bool joinsTheRing(const Ctx& c, std::size_t i, int col, int row) {
  const PixelMask& novel = c.s.novel;
  const int W = c.W, H = c.H;
  // Next to a novel pixel at all? (bytes only; most pixels are not)
  const int c0 = std::max(col - 1, 0), c1 = std::min(col + 1, W - 1);
  const std::uint8_t* mid = novel.data() + (i - static_cast<std::size_t>(col));
  const std::uint8_t* up = row > 0 ? mid - W : nullptr;
  const std::uint8_t* down = row + 1 < H ? mid + W : nullptr;
  bool near = false;
  for (int cc = c0; cc <= c1; ++cc) near = near || mid[cc] || (up && up[cc]) || (down && down[cc]);
  if (!near) return false;
  const float zd = c.D.depth_m[i], ze = c.E.depth_m[i];
  if (!isValidDepth(zd) || !isValidDepth(ze)) return false;
  const float ce = c.u.code(ze);
  if (std::abs(c.u.code(zd) - ce) > c.u.thr(c.p.explained, zd)) return false;
  const float t = std::max(c.u.thr(c.p.discontinuity, ze), c.u.grazingStep(ze));
  for (int rr = std::max(row - 1, 0); rr <= std::min(row + 1, H - 1); ++rr)
    for (int cc = std::max(col - 1, 0); cc <= std::min(col + 1, W - 1); ++cc) {
      const std::size_t q = static_cast<std::size_t>(rr) * W + cc;
      if (novel[q] && std::abs(c.s.dom.codeAt(q) - ce) <= t) return true;
    }
  return false;
}

// Contour pruning: a contour pixel in the middle of a straight run of the contour (its two
// neighbours along a row, a column or a diagonal are contour pixels of its surface with the same
// sides apart) is no vertex: the chord between the run's ends covers the same pixels. The greedy
// refinement puts back whichever the depths need, and splits any face that leaves the domain.
void pruneStraightContours(Ctx& c) {
  Domain& dom = c.s.dom;
  std::vector<std::uint8_t>& flags = dom.flags;
  const std::vector<std::uint8_t>& side = c.s.side;
  std::vector<std::uint8_t> straight(c.n, 0);
  forUsedRows(c, [&](std::size_t i, int col, int row) {
    if (!(flags[i] & kContour)) return;
    const float cd = dom.codeAt(i), t = c.u.thrJump(c.p.discontinuity, dom.z[i]);
    auto same = [&](int dc, int dr) {
      const int c1 = col + dc, r1 = row + dr, c0 = col - dc, r0 = row - dr;
      if (c1 < 0 || c0 < 0 || r1 < 0 || r0 < 0 || c1 >= c.W || c0 >= c.W || r1 >= c.H || r0 >= c.H) return false;
      const std::size_t a = static_cast<std::size_t>(r1) * c.W + c1, b = static_cast<std::size_t>(r0) * c.W + c0;
      return (flags[a] & kContour) && (flags[b] & kContour) && side[a] == side[i] && side[b] == side[i] &&
             std::abs(dom.codeAt(a) - cd) <= t && std::abs(dom.codeAt(b) - cd) <= t;
    };
    straight[i] = same(1, 0) || same(0, 1) || same(1, 1) || same(1, -1);
  });
  forUsedRows(c, [&](std::size_t i, int, int) {
    if (straight[i]) flags[i] &= static_cast<std::uint8_t>(~kVertex);
  });
}

// The domain: the novel pixels with their vertex depths, the ring, and the contour.
void buildDomain(Ctx& c) {
  Domain& dom = c.s.dom;
  dom.W = c.W;
  dom.H = c.H;
  dom.u = &c.u;
  dom.p = &c.p;
  dom.flags.assign(c.n, 0);
  if (dom.z.size() != c.n) {
    dom.z.assign(c.n, 0.0f);
    dom.w.assign(c.n, 0.0f);
  }
  std::vector<std::uint8_t>& flags = dom.flags;
  const PixelMask& novel = c.s.novel;
  forUsedRows(c, [&](std::size_t i, int col, int row) {
    if (!novel[i]) return;
    flags[i] = kOmega | kNovel;
    dom.w[i] = c.p.smooth_vertices ? smoothedAffine(c.D, c.u, c.p.discontinuity, col, row, c.W, c.H) : c.u.affine(c.D.depth_m[i]);
    dom.z[i] = c.u.depthFromAffine(dom.w[i]);
  });
  if (c.p.join_borders && c.have_e)
    forUsedRows(c, [&](std::size_t i, int col, int row) {
      if (novel[i] || !joinsTheRing(c, i, col, row)) return;
      flags[i] = kOmega | kRing;
      dom.z[i] = c.E.depth_m[i];
      dom.w[i] = c.u.affine(dom.z[i]);
    });
  // The contour: domain pixels with a 4-neighbour outside the domain or the image, or across a
  // discontinuity. All of them are vertices, so every pixel strictly inside a Delaunay triangle
  // is an inner domain pixel.
  std::vector<std::uint8_t>& side = c.s.side;  // per contour pixel: which 4-neighbours are apart
  if (c.p.prune_contours) side.assign(c.n, 0);
  forUsedRows(c, [&](std::size_t i, int col, int row) {
    if (!(flags[i] & kOmega)) return;
    const float cd = dom.codeAt(i), t = c.u.thrJump(c.p.discontinuity, dom.z[i]);
    auto apart = [&](bool inside, std::size_t q) { return !inside || !(flags[q] & kOmega) || std::abs(dom.codeAt(q) - cd) > t; };
    const std::uint8_t sides = static_cast<std::uint8_t>((apart(col > 0, i - 1) ? 1 : 0) | (apart(col + 1 < c.W, i + 1) ? 2 : 0) |
                                                         (apart(row > 0, i - c.W) ? 4 : 0) | (apart(row + 1 < c.H, i + c.W) ? 8 : 0));
    if (!sides) return;
    flags[i] |= kContour | kVertex;
    if (c.p.prune_contours) side[i] = sides;
  });
  if (c.p.prune_contours) pruneStraightContours(c);
}

// The feature image F at the inner novel pixels (those a draw can make vertices).
void featureAtInnerPixels(Ctx& c) {
  PixelMask& inner = c.s.inner;
  inner.assign(c.n, 0);
  const std::vector<std::uint8_t>& flags = c.s.dom.flags;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, c.n, 16384), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t i = rg.begin(); i < rg.end(); ++i) inner[i] = (flags[i] & (kNovel | kContour)) == kNovel;
  });
  detail::computeFeature(c.D, c.K, inner, c.p, c.u, c.s.fw);
}

// Inner novel pixels are drawn with a probability that grows with F above its noise floor; returns
// every vertex (the contour and the drawn pixels) in raster order.
PointList drawVertices(Ctx& c, int frame_index, SampledStats& st) {
  std::vector<std::uint8_t>& flags = c.s.dom.flags;
  const std::vector<float>& F = c.s.fw.F;
  const double noise_unit = detail::featureNoiseFloor(c.p, 1.0);
  forUsedRows(c, [&](std::size_t i, int, int) {
    if ((flags[i] & (kNovel | kContour)) != kNovel) return;
    const double f_noise = noise_unit * c.u.thrAxial(c.p.sensor_sigma, c.D.depth_m[i]);
    const double excess = f_noise > 0 ? F[i] / f_noise - 1.5 : (F[i] > 0 ? 1e9 : 0.0);
    const double prob = std::min(1.0, c.p.sample_floor + c.p.sample_gain * std::max(0.0, excess));
    const double draw = static_cast<double>(pixelHash(c.p.seed, frame_index, i) >> 11) * 0x1.0p-53;
    if (draw < prob) flags[i] |= kVertex;
  });
  PointList pts;
  for (int row = 0; row < c.H; ++row) {
    if (!c.s.row_used[row]) continue;
    for (int col = 0; col < c.W; ++col) {
      const std::size_t i = static_cast<std::size_t>(row) * c.W + col;
      const std::uint8_t f = flags[i];
      if (f & kRing) ++st.ring_px;
      if (!(f & kVertex)) continue;
      pts.emplace_back(Kernel::Point_2(col, row), static_cast<std::uint32_t>(i));
      (f & kContour ? st.forced_vertices : st.sampled_vertices) += 1;
    }
  }
  return pts;
}

std::uint32_t pix(Delaunay::Face_handle f, int k) { return f->vertex(k)->info(); }

// Greedy refinement: the pixel of largest error goes in until every face is within tolerance (the
// faces an insertion makes are exactly those around the new vertex, so only they are scanned).
void refine(Ctx& c, Delaunay& dt, SampledStats& st) {
  if (!(c.p.max_error_sigmas > 0) || dt.dimension() != 2) return;
  Domain& dom = c.s.dom;
  struct Entry {
    float key;
    std::uint32_t px;
    Delaunay::Vertex_handle v[3];
    bool operator<(const Entry& o) const { return key < o.key || (key == o.key && px > o.px); }
  };
  std::priority_queue<Entry> heap;
  auto consider = [&](Delaunay::Face_handle f) {
    if (dt.is_infinite(f)) return;
    const Domain::Scan s = dom.scan(pix(f, 0), pix(f, 1), pix(f, 2), Domain::ScanMode::kRefine);
    // A valid face goes in by its worst error; an invalid one with novel pixels strictly inside
    // (which no kept face would cover) must be split whatever their error.
    if (s.valid && s.worst > 1.0f)
      heap.push({s.worst, s.worst_px, {f->vertex(0), f->vertex(1), f->vertex(2)}});
    else if (!s.valid && s.has_novel_px)
      heap.push({1e6f, s.novel_px, {f->vertex(0), f->vertex(1), f->vertex(2)}});
  };
  for (auto f = dt.finite_faces_begin(); f != dt.finite_faces_end(); ++f) consider(f);
  while (!heap.empty() && st.inserted_vertices < static_cast<std::size_t>(c.p.max_refine_vertices)) {
    const Entry e = heap.top();
    heap.pop();
    Delaunay::Face_handle f;
    if (!dt.is_face(e.v[0], e.v[1], e.v[2], f)) continue;  // split since
    if (dom.flags[e.px] & kVertex) continue;
    const Delaunay::Vertex_handle v = dt.insert(Kernel::Point_2(e.px % c.W, e.px / c.W), f);
    v->info() = e.px;
    dom.flags[e.px] |= kVertex;
    ++st.inserted_vertices;
    Delaunay::Face_circulator fc = dt.incident_faces(v), done = fc;
    do consider(fc); while (++fc != done);
  }
}

// The faces inside the domain that touch a novel pixel, back-projected with the frame's camera.
TriangleMesh keepFaces(Ctx& c, const Delaunay& dt, const Isometry3d& T_W_C, std::vector<std::uint32_t>* tri_pixel,
                       std::vector<std::uint32_t>* vertex_pixel, SampledStats& st) {
  TriangleMesh S;
  const Domain& dom = c.s.dom;
  std::vector<std::uint8_t>& covered = c.s.covered;
  covered.assign(c.n, 0);
  std::vector<std::uint32_t>& vid = c.s.vid;  // 1-based output vertex of a pixel; zero between calls
  if (vid.size() != c.n) vid.assign(c.n, 0);
  std::vector<std::uint32_t> used, covered_px;  // the output vertices' pixels, in order
  const Eigen::Matrix3d R = T_W_C.linear();
  const Vec3d t_W = T_W_C.translation();
  auto vertexOf = [&](std::uint32_t px) {
    if (!vid[px]) {
      used.push_back(px);
      vid[px] = static_cast<std::uint32_t>(used.size());
      S.vertices_W.push_back((R * (c.K.ray_C(px % c.W, px / c.W) * static_cast<double>(dom.z[px])) + t_W).cast<float>());
    }
    return vid[px] - 1;
  };
  if (dt.dimension() == 2) {
    for (auto f = dt.finite_faces_begin(); f != dt.finite_faces_end(); ++f) {
      ++st.delaunay_faces;
      const std::uint32_t a = pix(f, 0), b = pix(f, 1), d = pix(f, 2);
      covered_px.clear();
      const Domain::Scan s = dom.scan(a, b, d, Domain::ScanMode::kKeep, &covered_px);
      if (!s.valid || !s.touches_novel) continue;
      for (std::uint32_t i : covered_px) covered[i] = 1;
      for (std::uint32_t v : {a, b, d}) covered[v] = 1;
      S.triangles.push_back({vertexOf(a), vertexOf(b), vertexOf(d)});
      if (tri_pixel) {
        const std::uint32_t cx = (a % c.W + b % c.W + d % c.W + 1) / 3, cy = (a / c.W + b / c.W + d / c.W + 1) / 3;
        tri_pixel->push_back(cy * static_cast<std::uint32_t>(c.W) + cx);
      }
    }
  }
  for (std::uint32_t px : used) vid[px] = 0;
  if (vertex_pixel) *vertex_pixel = std::move(used);
  st.kept_faces = S.triangles.size();
  for (int row = 0; row < c.H; ++row) {
    if (!c.s.row_used[row]) continue;
    for (std::size_t i = static_cast<std::size_t>(row) * c.W, e = i + c.W; i < e; ++i) st.uncovered_px += c.s.novel[i] && !covered[i];
  }
  return S;
}

}  // namespace

TriangleMesh triangulateSampled(const DepthImage& D, const DepthImage& E, const PixelMask& novel, const Intrinsics& K,
                                const Isometry3d& T_W_C, const SampledParams& p, int frame_index,
                                std::vector<std::uint32_t>* tri_pixel, SampledStats* stats,
                                std::vector<std::uint32_t>* vertex_pixel) {
  thread_local Scratch scratch;
  Ctx c{D, E, K, p, Units(p, K), D.width_px, D.height_px, D.size(), E.size() == D.size(), scratch};
  SampledStats st;
  TriangleMesh S;
  if (tri_pixel) tri_pixel->clear();
  if (vertex_pixel) vertex_pixel->clear();
  auto t0 = Clock::now();
  auto lap = [&](double& ms) {
    ms = msSince(t0);
    t0 = Clock::now();
  };
  selectNovel(c, novel, st);
  lap(st.select_ms);
  if (st.novel_px > 0) {
    buildDomain(c);
    lap(st.domain_ms);
    featureAtInnerPixels(c);
    lap(st.feature_ms);
    const PointList pts = drawVertices(c, frame_index, st);
    lap(st.sample_ms);
    Delaunay dt;
    dt.insert(pts.begin(), pts.end());  // spatially sorted inside
    lap(st.delaunay_ms);
    refine(c, dt, st);
    lap(st.refine_ms);
    S = keepFaces(c, dt, T_W_C, tri_pixel, vertex_pixel, st);
    lap(st.filter_ms);
  }
  if (stats) *stats = st;
  return S;
}

}  // namespace mabdi
