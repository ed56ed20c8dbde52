// Step 3 of a MABDI frame, sampled: feature image, vertex sampling, greedy refinement, Delaunay
// connectivity, merged borders. The only translation unit that includes CGAL.
#include "mabdi/triangulate_sampled.hpp"
#include "mabdi/cgal_version.hpp"
#include "mabdi/sampled_domain.hpp"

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

}  // namespace

using namespace sampled_detail;

namespace {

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

std::string cgalVersion() { return CGAL_VERSION_STR; }
}  // namespace mabdi
