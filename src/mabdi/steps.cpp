#include "mabdi/steps.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <OpenMesh/Core/System/omstream.hh>
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>

#include "core/errors.hpp"
#include "sensor/noise.hpp"

namespace mabdi {
namespace detail {

PixelMask discontinuities(const std::vector<float>& img, int W, int H, double t, bool scale_by_z2,
                          bool valid_only) {
  PixelMask out(img.size(), 0);
  tbb::parallel_for(tbb::blocked_range<int>(0, H, 32), [&](const tbb::blocked_range<int>& r) {
    for (int row = r.begin(); row < r.end(); ++row) {
      for (int col = 0; col < W; ++col) {
        const std::size_t p = static_cast<std::size_t>(row) * W + col;
        const float z = img[p];
        if (valid_only && !isValidDepth(z)) continue;
        const double thr = scale_by_z2 ? t * z * z : t;
        bool jump = false;
        if (col + 1 < W) {
          const float zr = img[p + 1];
          if (!(valid_only && !isValidDepth(zr))) jump = jump || std::abs(z - zr) > thr;
        }
        if (row + 1 < H) {
          const float zd = img[p + W];
          if (!(valid_only && !isValidDepth(zd))) jump = jump || std::abs(z - zd) > thr;
        }
        out[p] = jump ? 1 : 0;
      }
    }
  });
  return out;
}

namespace {
// The reference's corners from its z-buffer image dD (known and invalid pixels at the far plane):
// d < far_plane_zbuf and no jump above discontinuity_zbuf to the right or lower neighbour, in one
// pass. Returns the number of usable pixels.
std::size_t usableFromZbuffer(const std::vector<float>& dD, int W, int H, const ClassifyParams& p, PixelMask& usable) {
  usable.assign(dD.size(), 0);
  const double t = p.discontinuity_zbuf, far_d = p.far_plane_zbuf;  // compared in double, as before
  return tbb::parallel_reduce(
      tbb::blocked_range<int>(0, H, 16), std::size_t{0},
      [&](const tbb::blocked_range<int>& r, std::size_t acc) {
        for (int row = r.begin(); row < r.end(); ++row) {
          const float* d = dD.data() + static_cast<std::size_t>(row) * W;
          const float* down = row + 1 < H ? d + W : d;  // the last row compares with itself
          std::uint8_t* u = usable.data() + static_cast<std::size_t>(row) * W;
          for (int col = 0; col < W; ++col) {
            const float v = d[col];
            const float right = col + 1 < W ? d[col + 1] : v;
            const bool ok = v < far_d && std::abs(v - right) <= t && std::abs(v - down[col]) <= t;
            u[col] = ok;
            acc += ok;
          }
        }
        return acc;
      },
      std::plus<std::size_t>());
}
}  // namespace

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
  const float* D = frame.depth.depth_m.data();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t i = rg.begin(); i < rg.end(); ++i) {
      const float z = D[i];
      if (!isValidDepth(z)) {
        max_t[i] = 0.0f;
      } else if (reference) {
        max_t[i] = detail::bandEndMetric(z, near_m, far_m, cp->classify_zbuf);
      } else {
        const double t = cp ? z + (cp->scale_by_z2 ? cp->classify_m * z * z : cp->classify_m) : std::numeric_limits<double>::infinity();
        max_t[i] = static_cast<float>(std::min(t * 1.0001 + 1e-4, 1e30));
      }
    }
  });
  map.render(frame.K, frame.T_W_C, E, want_ids, /*clip_to_range=*/false, &max_t);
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
  const float unmeasured = cast_unmeasured ? detail::freeSpaceEndMetric(near_m, far_m, classify_zbuf) : 0.0f;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t i = rg.begin(); i < rg.end(); ++i) {
      const bool measured = isValidDepth(D[i]);
      max_t[i] = measured ? detail::bandEndMetric(D[i], near_m, far_m, classify_zbuf) : unmeasured;
      cont_t[i] = measured ? far_t : 0.0f;
    }
  });
  map.render(frame.K, frame.T_W_C, E, want_ids, /*clip_to_range=*/false, &max_t, &cont_t);
}

namespace {
template <class F>
void parallelPixels(std::size_t n, F&& f) {
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) f(i);
  });
}
std::size_t countSet(const PixelMask& m) {
  std::size_t n = 0;
  for (auto v : m) n += v;
  return n;
}
}  // namespace

ClassifyResult classify(const DepthImage& D, const DepthImage& E, const Intrinsics& K,
                        const ClassifyParams& p) {
  ClassifyResult r;
  classify(D, E, K, p, r);
  return r;
}

void classify(const DepthImage& D, const DepthImage& E, const Intrinsics& K, const ClassifyParams& p,
              ClassifyResult& r) {
  const int W = D.width_px, H = D.height_px;
  const std::size_t n = D.size();
  const bool have_e = E.size() == n;
  // Buffers reused from call to call (a fresh image-sized buffer costs a page fault per page).
  r.novel.assign(n, 0);
  r.usable.assign(n, 0);
  if (p.mode == "reference") {
    // One pass gives the novel mask, the valid and novel counts, and the z-buffer image with
    // known pixels pushed to the far plane; a second gives the usable corners.
    const double zn = K.min_depth_m, zf = K.max_depth_m, thr = p.classify_zbuf;
    thread_local std::vector<float> dD_scratch;  // reused; bound to a reference before the parallel loop
    std::vector<float>& dD = dD_scratch;
    dD.resize(n);
    struct Counts {
      std::size_t valid = 0, novel = 0;
    };
    const Counts c = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, n, 8192), Counts{},
        [&](const tbb::blocked_range<std::size_t>& rg, Counts acc) {
          for (std::size_t i = rg.begin(); i < rg.end(); ++i) {
            const float z = D.depth_m[i];
            const bool valid = isValidDepth(z);
            const float dz = valid ? static_cast<float>(zbufferFromMetric(z, zn, zf)) : 1.0f;
            const float ez = have_e ? E.depth_m[i] : kInvalidDepth;
            const float de = isValidDepth(ez) ? static_cast<float>(zbufferFromMetric(ez, zn, zf)) : 1.0f;
            const bool novel = valid && std::abs(dz - de) > thr;
            r.novel[i] = novel;
            dD[i] = novel ? dz : 1.0f;
            acc.valid += valid;
            acc.novel += novel;
          }
          return acc;
        },
        [](Counts x, const Counts& y) {
          x.valid += y.valid;
          x.novel += y.novel;
          return x;
        });
    r.valid_pixels = c.valid;
    r.novel_pixels = c.novel;
    r.usable_pixels = detail::usableFromZbuffer(dD, W, H, p, r.usable);
    return;
  } else if (p.mode == "metric") {
    const PixelMask disc = detail::discontinuities(D.depth_m, W, H, p.discontinuity_m, p.scale_by_z2, true);
    parallelPixels(n, [&](std::size_t i) {
      const float z = D.depth_m[i];
      if (!isValidDepth(z)) return;
      const float e = have_e ? E.depth_m[i] : kInvalidDepth;
      const double thr = p.scale_by_z2 ? p.classify_m * z * z : p.classify_m;
      const bool novel = !isValidDepth(e) || std::abs(z - e) > thr;
      r.novel[i] = novel;
      r.usable[i] = novel && !disc[i];
    });
  } else {
    throw ConfigError("mabdi", "mode", "\"" + p.mode + "\"", "one of: reference, metric, adaptive");
  }
  r.valid_pixels = D.countValid();
  r.novel_pixels = countSet(r.novel);
  r.usable_pixels = countSet(r.usable);
}

namespace detail {

float bandEndMetric(double z_m, double near_m, double far_m, double t_zbuf) {
  const double d_lim = zbufferFromMetric(z_m, near_m, far_m) + t_zbuf;
  // Beyond the far plane a no-hit (d = 1) may be supporting: such rays are unbounded.
  const double t = d_lim < 1.0 ? metricFromZbuffer(d_lim, near_m, far_m) : std::numeric_limits<double>::infinity();
  return static_cast<float>(std::min(t * 1.0001 + 1e-4, 1e30));
}

float freeSpaceEndMetric(double near_m, double far_m, double t_zbuf) {
  return static_cast<float>(std::min(metricFromZbuffer(1.0 - t_zbuf, near_m, far_m) * 1.0001 + 1e-4, far_m));
}

RunComponents runComponents(const PixelMask& mask, int W, int H) {
  RunComponents rc;
  rc.row_begin.assign(static_cast<std::size_t>(H) + 1, 0);
  // Runs row by row (the scan skips empty stretches quickly: candidate masks are sparse).
  for (int row = 0; row < H; ++row) {
    rc.row_begin[row] = static_cast<std::uint32_t>(rc.runs.size());
    const std::uint8_t* m = mask.data() + static_cast<std::size_t>(row) * W;
    const std::uint8_t* end = m + W;
    const std::uint8_t* p = std::find(m, end, std::uint8_t{1});
    while (p != end) {
      const std::uint8_t* q = std::find(p, end, std::uint8_t{0});
      rc.runs.push_back({row, static_cast<int>(p - m), static_cast<int>(q - m)});
      p = std::find(q, end, std::uint8_t{1});
    }
  }
  rc.row_begin[H] = static_cast<std::uint32_t>(rc.runs.size());
  // Union-find over runs: a run joins each run of the row above that shares a column.
  const std::size_t nr = rc.runs.size();
  std::vector<std::uint32_t> parent(nr);
  for (std::size_t i = 0; i < nr; ++i) parent[i] = static_cast<std::uint32_t>(i);
  auto find = [&](std::uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (int row = 1; row < H; ++row) {
    std::uint32_t a = rc.row_begin[row - 1], b = rc.row_begin[row];
    const std::uint32_t a_end = rc.row_begin[row], b_end = rc.row_begin[row + 1];
    while (a < a_end && b < b_end) {
      const Run &ra = rc.runs[a], &rb = rc.runs[b];
      if (ra.c0 < rb.c1 && rb.c0 < ra.c1) {
        const std::uint32_t x = find(a), y = find(b);
        if (x != y) parent[std::max(x, y)] = std::min(x, y);
      }
      if (ra.c1 < rb.c1) ++a; else ++b;
    }
  }
  rc.comp.resize(nr);
  std::vector<std::uint32_t> label(nr, 0xFFFFFFFFu);
  for (std::size_t i = 0; i < nr; ++i) {
    const std::uint32_t root = find(static_cast<std::uint32_t>(i));
    if (label[root] == 0xFFFFFFFFu) {
      label[root] = static_cast<std::uint32_t>(rc.size_px.size());
      rc.size_px.push_back(0);
    }
    rc.comp[i] = label[root];
    rc.size_px[label[root]] += static_cast<std::uint32_t>(rc.runs[i].c1 - rc.runs[i].c0);
  }
  return rc;
}

std::vector<std::uint8_t> regionsWithCore(const PixelMask& mask, int W, int H, const RunComponents& rc, int r,
                                          std::size_t min_px) {
  std::vector<std::uint8_t> keep(rc.size_px.size(), 0);
  r = std::max(r, 0);
  // The opening by r keeps a pixel p iff some q at L1 distance <= r from p has its whole r-diamond
  // in the mask (erosion r times by the 4-neighbour cross is erosion by the L1 diamond); p then
  // lies in q's diamond, so q is in p's own region. Only regions of at least min_px pixels can
  // keep min_px, so only their pixels are tested.
  std::vector<std::pair<int, int>> diamond;
  for (int dy = -r; dy <= r; ++dy)
    for (int dx = -(r - std::abs(dy)); dx <= r - std::abs(dy); ++dx) diamond.emplace_back(dy, dx);
  auto inMask = [&](int row, int col) { return row >= 0 && col >= 0 && row < H && col < W && mask[static_cast<std::size_t>(row) * W + col]; };
  thread_local PixelMask eroded_scratch;  // 1 on eroded pixels of the tested regions; cleared after use
  PixelMask& eroded = eroded_scratch;
  if (eroded.size() != mask.size()) eroded.assign(mask.size(), 0);
  std::vector<std::size_t> core(rc.size_px.size(), 0);
  std::vector<std::size_t> set_px;
  for (std::size_t k = 0; k < rc.runs.size(); ++k) {
    if (rc.size_px[rc.comp[k]] < min_px) continue;
    const Run& run = rc.runs[k];
    for (int c = run.c0; c < run.c1; ++c) {
      bool all = true;
      for (const auto& [dy, dx] : diamond)
        if (!inMask(run.row + dy, c + dx)) {
          all = false;
          break;
        }
      if (!all) continue;
      const std::size_t i = static_cast<std::size_t>(run.row) * W + c;
      eroded[i] = 1;
      set_px.push_back(i);
    }
  }
  if (!set_px.empty()) {
    for (std::size_t k = 0; k < rc.runs.size(); ++k) {
      if (rc.size_px[rc.comp[k]] < min_px) continue;
      const Run& run = rc.runs[k];
      for (int c = run.c0; c < run.c1; ++c) {
        for (const auto& [dy, dx] : diamond) {
          const int rr = run.row + dy, cc = c + dx;
          if (rr >= 0 && cc >= 0 && rr < H && cc < W && eroded[static_cast<std::size_t>(rr) * W + cc]) {
            ++core[rc.comp[k]];
            break;
          }
        }
      }
    }
    for (std::size_t i : set_px) eroded[i] = 0;
  }
  for (std::size_t c = 0; c < keep.size(); ++c) keep[c] = core[c] >= min_px;
  return keep;
}

PixelMask keepLargeBlobs(const PixelMask& mask, int W, int H, int min_px, const PixelMask* core) {
  PixelMask out(mask.size(), 0);
  const RunComponents rc = runComponents(mask, W, H);
  std::vector<std::size_t> count(rc.size_px.begin(), rc.size_px.end());
  if (core) {
    std::fill(count.begin(), count.end(), 0);
    for (std::size_t i = 0; i < rc.runs.size(); ++i) {
      const Run& r = rc.runs[i];
      const std::uint8_t* c = core->data() + static_cast<std::size_t>(r.row) * W;
      count[rc.comp[i]] += static_cast<std::size_t>(std::count(c + r.c0, c + r.c1, std::uint8_t{1}));
    }
  }
  for (std::size_t i = 0; i < rc.runs.size(); ++i) {
    if (count[rc.comp[i]] < static_cast<std::size_t>(std::max(min_px, 0))) continue;
    const Run& r = rc.runs[i];
    std::fill(out.begin() + static_cast<std::ptrdiff_t>(r.row) * W + r.c0, out.begin() + static_cast<std::ptrdiff_t>(r.row) * W + r.c1, 1);
  }
  return out;
}

namespace {
// Overhang flags of the listed candidates (see overhangs()).
std::vector<std::uint8_t> overhangFlags(const DepthImage& D, const DepthImage& E, const Intrinsics& K, double t_zbuf,
                                        int r, const std::vector<std::uint32_t>& cand) {
  const int W = D.width_px, H = D.height_px;
  std::vector<std::uint8_t> flag(cand.size(), 0);
  if (cand.empty() || E.size() != D.size()) return flag;
  r = std::max(r, 0);
  // Supporting edge pixels can matter only within r of a candidate: the tiles holding candidates
  // and their neighbours (tiles at least r wide).
  const int T = std::max(8, r);
  const int TW = (W + T - 1) / T, TH = (H + T - 1) / T;
  std::vector<std::uint8_t> need(static_cast<std::size_t>(TW) * TH, 0);
  for (std::uint32_t p : cand) {
    const int tx = static_cast<int>(p % W) / T, ty = static_cast<int>(p / W) / T;
    for (int y = std::max(0, ty - 1); y <= std::min(TH - 1, ty + 1); ++y)
      for (int x = std::max(0, tx - 1); x <= std::min(TW - 1, tx + 1); ++x) need[static_cast<std::size_t>(y) * TW + x] = 1;
  }
  std::vector<std::uint32_t> tiles;
  for (std::size_t i = 0; i < need.size(); ++i)
    if (need[i]) tiles.push_back(static_cast<std::uint32_t>(i));
  // Per pixel of those tiles: the measured z-buffer depth if the pixel supports the map and lies
  // on a foreground edge of D (a 4-neighbour farther by more than the threshold, or unmeasured),
  // else kNone. Other pixels are never read.
  constexpr float kNone = -1e9f;
  auto zb = [&](float z) { return zbufferFloat(z, K.min_depth_m, K.max_depth_m); };  // as classifyAdaptive
  const float t = static_cast<float>(t_zbuf);
  // Reused from call to call (only the needed tiles are written and read): a fresh image-sized
  // buffer costs a page fault per touched page. Bound to a reference before the parallel loops.
  thread_local std::vector<float> support_scratch;
  std::vector<float>& support = support_scratch;
  if (support.size() < D.size()) support.resize(D.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, tiles.size(), 4), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t k = rg.begin(); k < rg.end(); ++k) {
      const int tx = static_cast<int>(tiles[k] % TW), ty = static_cast<int>(tiles[k] / TW);
      for (int row = ty * T; row < std::min(H, ty * T + T); ++row) {
        const std::size_t o = static_cast<std::size_t>(row) * W;
        for (int col = tx * T; col < std::min(W, tx * T + T); ++col) {
          float& s = support[o + col];
          s = kNone;
          const float z = D.depth_m[o + col], e = E.depth_m[o + col];
          if (!isValidDepth(z) || !isValidDepth(e)) continue;
          const float c = zb(z);
          if (std::abs(zb(e) - c) > t) continue;
          auto farther = [&](std::size_t q) {
            const float zq = D.depth_m[q];
            return !isValidDepth(zq) || zb(zq) - c > t;
          };
          if ((col > 0 && farther(o + col - 1)) || (col + 1 < W && farther(o + col + 1)) || (row > 0 && farther(o + col - W)) ||
              (row + 1 < H && farther(o + col + W)))
            s = c;
        }
      }
    }
  });
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, cand.size(), 256), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t k = rg.begin(); k < rg.end(); ++k) {
      const std::uint32_t p = cand[k];
      if (!isValidDepth(E.depth_m[p])) continue;
      const float e = zb(E.depth_m[p]);
      const int col = static_cast<int>(p % W), row = static_cast<int>(p / W);
      const int r0 = std::max(0, row - r), r1 = std::min(H - 1, row + r);
      const int c0 = std::max(0, col - r), c1 = std::min(W - 1, col + r);
      bool found = false;
      for (int rr = r0; rr <= r1 && !found; ++rr) {
        const float* sp = support.data() + static_cast<std::size_t>(rr) * W;
        for (int cc = c0; cc <= c1; ++cc)
          if (std::abs(sp[cc] - e) <= t) {
            found = true;
            break;
          }
      }
      flag[k] = found;
    }
  });
  return flag;
}

std::vector<std::uint32_t> setPixels(const PixelMask& m) {
  std::vector<std::uint32_t> v;
  const std::uint8_t* b = m.data();
  const std::uint8_t* end = b + m.size();
  for (const std::uint8_t* p = std::find(b, end, std::uint8_t{1}); p != end; p = std::find(p + 1, end, std::uint8_t{1}))
    v.push_back(static_cast<std::uint32_t>(p - b));
  return v;
}
}  // namespace

PixelMask overhangs(const DepthImage& D, const DepthImage& E, const Intrinsics& K, double t_zbuf, int r,
                    const PixelMask& query) {
  PixelMask out(D.size(), 0);
  const std::vector<std::uint32_t> cand = setPixels(query);
  const std::vector<std::uint8_t> f = overhangFlags(D, E, K, t_zbuf, r, cand);
  for (std::size_t k = 0; k < cand.size(); ++k) out[cand[k]] = f[k];
  return out;
}

PixelMask openMaskIn(const PixelMask& mask, int W, int H, int r, int row0, int row1, int col0, int col1) {
  PixelMask out(mask.size(), 0);
  row0 = std::max(row0, 0), col0 = std::max(col0, 0), row1 = std::min(row1, H - 1), col1 = std::min(col1, W - 1);
  if (row0 > row1 || col0 > col1) return out;
  if (r <= 0) {
    for (int row = row0; row <= row1; ++row)
      std::copy(mask.begin() + static_cast<std::ptrdiff_t>(row) * W + col0, mask.begin() + static_cast<std::ptrdiff_t>(row) * W + col1 + 1,
                out.begin() + static_cast<std::ptrdiff_t>(row) * W + col0);
    return out;
  }
  // The opening inside the box depends on the mask within 2r of it: a buffer over the box grown
  // by 2r (zero outside the image, as everywhere), eroded then dilated r times. Its outer ring is
  // wrong but never reaches the box.
  const int by0 = std::max(0, row0 - 2 * r), by1 = std::min(H - 1, row1 + 2 * r);
  const int bx0 = std::max(0, col0 - 2 * r), bx1 = std::min(W - 1, col1 + 2 * r);
  const int bw = bx1 - bx0 + 1, bh = by1 - by0 + 1;
  PixelMask cur(static_cast<std::size_t>(bw) * bh), next(cur.size());
  for (int y = 0; y < bh; ++y)
    std::copy(mask.begin() + static_cast<std::ptrdiff_t>(by0 + y) * W + bx0, mask.begin() + static_cast<std::ptrdiff_t>(by0 + y) * W + bx1 + 1,
              cur.begin() + static_cast<std::ptrdiff_t>(y) * bw);
  auto step = [&](bool erode) {
    tbb::parallel_for(tbb::blocked_range<int>(0, bh, 32), [&](const tbb::blocked_range<int>& rg) {
      for (int y = rg.begin(); y < rg.end(); ++y) {
        const std::uint8_t* in = cur.data() + static_cast<std::size_t>(y) * bw;
        const std::uint8_t* up = y > 0 ? in - bw : nullptr;
        const std::uint8_t* down = y + 1 < bh ? in + bw : nullptr;
        std::uint8_t* o = next.data() + static_cast<std::size_t>(y) * bw;
        for (int x = 0; x < bw; ++x) {
          const bool l = x > 0 && in[x - 1], rr = x + 1 < bw && in[x + 1], u = up && up[x], d = down && down[x];
          o[x] = erode ? (in[x] && l && rr && u && d) : (in[x] || l || rr || u || d);
        }
      }
    });
    std::swap(cur, next);
  };
  for (int i = 0; i < r; ++i) step(true);
  for (int i = 0; i < r; ++i) step(false);
  for (int row = row0; row <= row1; ++row)
    for (int col = col0; col <= col1; ++col) {
      const std::size_t i = static_cast<std::size_t>(row) * W + col;
      out[i] = cur[static_cast<std::size_t>(row - by0) * bw + (col - bx0)] && mask[i];
    }
  return out;
}

PixelMask openMask(const PixelMask& mask, int W, int H, int r) {
  // Only the rows that hold set pixels can be set after an opening.
  int first = H, last = -1;
  for (int row = 0; row < H; ++row) {
    const std::uint8_t* m = mask.data() + static_cast<std::size_t>(row) * W;
    if (std::find(m, m + W, std::uint8_t{1}) != m + W) {
      first = std::min(first, row);
      last = row;
    }
  }
  return openMaskIn(mask, W, H, r, first, last, 0, W - 1);
}

}  // namespace detail

AdaptiveClassification classifyAdaptive(const DepthImage& D, const DepthImage& E, const Intrinsics& K,
                                        const AdaptiveParams& p) {
  AdaptiveClassification r;
  classifyAdaptive(D, E, K, p, r);
  return r;
}

void classifyAdaptive(const DepthImage& D, const DepthImage& E, const Intrinsics& K, const AdaptiveParams& p,
                      AdaptiveClassification& r) {
  const int W = D.width_px, H = D.height_px;
  const std::size_t n = D.size();
  const bool have_e = E.size() == n;
  const double zn = K.min_depth_m, zf = K.max_depth_m;
  r.unseen = r.supporting = r.new_object = r.removed = 0;
  r.set.resize(n);  // every element is written below (buffers reused from call to call)
  r.novel_zbuf.resize(n);
  thread_local PixelMask is_new_scratch;  // bound to a reference before the parallel loop
  PixelMask& is_new = is_new_scratch;
  is_new.resize(n);
  PixelMask& is_removed = r.removal_candidates;
  is_removed.resize(n);
  const float far_z = static_cast<float>(zf);
  struct Any {
    std::size_t new_object = 0, removed = 0;  // candidate pixels before the blob analysis
    std::size_t unseen = 0, supporting = 0;   // D_u, and the measured pixels with a hit
  };
  // zbuffer(z) = za - zb / z; the pass is branch-free and in float (vectorised).
  const float za = static_cast<float>(zf / (zf - zn)), zb = static_cast<float>(zf / (zf - zn) * zn);
  const float thr = static_cast<float>(p.classify_zbuf), free_lim = 1.0f - thr;
  const bool free_space = p.miss_is_free_space;
  Any any = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, 8192), Any{},
      [&](const tbb::blocked_range<std::size_t>& rg, Any acc) {
        const float* dp = D.depth_m.data();
        const float* ep = have_e ? E.depth_m.data() : nullptr;
        std::size_t n_new = 0, n_rem = 0, n_uns = 0, n_sup = 0;
        for (std::size_t i = rg.begin(); i < rg.end(); ++i) {
          const float z = dp[i];
          const float e = ep ? ep[i] : kInvalidDepth;
          const bool vz = z > 0.0f, ve = e > 0.0f;
          const float de = za - zb / (ve ? e : 1.0f);
          const float dz = za - zb / (vz ? z : 1.0f);
          const float c = de - dz;  // C = E - D in z-buffer units
          const bool is_n = vz && ve && c > thr;
          // The corners' input (reference rule): D where novel (D_u, or D_n until the blob test
          // says otherwise), the far plane elsewhere.
          r.novel_zbuf[i] = vz && (!ve || is_n) ? dz : 1.0f;
          // Without a measurement, free space up to the far limit: only a removal can follow.
          const bool is_r = vz ? (ve && c < -thr) : (free_space && ve && e < far_z && de < free_lim);
          is_new[i] = is_n;
          is_removed[i] = is_r;
          r.set[i] = vz ? (ve ? PixelSet::kSupporting : PixelSet::kUnseen) : PixelSet::kInvalid;
          n_new += is_n;
          n_rem += is_r;
          n_uns += vz && !ve;
          n_sup += vz && ve;
        }
        acc.new_object += n_new;
        acc.removed += n_rem;
        acc.unseen += n_uns;
        acc.supporting += n_sup;
        return acc;
      },
      [](Any a, const Any& b) {
        a.new_object += b.new_object;
        a.removed += b.removed;
        a.unseen += b.unseen;
        a.supporting += b.supporting;
        return a;
      });
  r.unseen = any.unseen;
  r.supporting = any.supporting;
  const auto min_px = static_cast<std::size_t>(std::max(p.min_blob_px, 1));
  auto fillRun = [&](const detail::Run& run, PixelSet v) {
    PixelSet* row = r.set.data() + static_cast<std::size_t>(run.row) * W;
    std::fill(row + run.c0, row + run.c1, v);
  };
  // Blob analysis only when there are candidates (a static scene has few).
  if (any.new_object > 0) {
    // D_n regions below the blob size are supporting: back to the far plane for the corners.
    const detail::RunComponents rc = detail::runComponents(is_new, W, H);
    for (std::size_t k = 0; k < rc.runs.size(); ++k) {
      const detail::Run& run = rc.runs[k];
      if (rc.size_px[rc.comp[k]] < min_px) {
        float* z = r.novel_zbuf.data() + static_cast<std::size_t>(run.row) * W;
        std::fill(z + run.c0, z + run.c1, 1.0f);
        continue;
      }
      fillRun(run, PixelSet::kNew);
      r.new_object += static_cast<std::size_t>(run.c1 - run.c0);
    }
    r.supporting -= r.new_object;
  }
  if (any.removed >= min_px) {
    // D_r regions count by their core after an opening (thin strips along silhouettes have none),
    // and are kept whole. The core lies inside its region, so only regions of at least min_px
    // pixels are opened (within their bounding box).
    auto keptRegions = [&](const PixelMask& mask, const detail::RunComponents& rc) {
      return detail::regionsWithCore(mask, W, H, rc, p.removal_erode_px, min_px);
    };
    detail::RunComponents rc = detail::runComponents(is_removed, W, H);
    std::vector<std::uint8_t> keep = keptRegions(is_removed, rc);
    if (p.removal_edge_guard_px > 0 && std::find(keep.begin(), keep.end(), std::uint8_t{1}) != keep.end()) {
      // The D_r evidence: the candidates that do not overhang a silhouette (the map's rim
      // continuing a surface the sensor sees right next to it). Evidence regions lie inside
      // candidate regions and their cores inside candidate cores, so only the candidates of
      // regions kept so far are tested. Remembered patches still take every candidate
      // (removal_candidates).
      std::vector<std::uint32_t> cand;
      for (std::size_t k = 0; k < rc.runs.size(); ++k) {
        if (!keep[rc.comp[k]]) continue;
        const detail::Run& run = rc.runs[k];
        for (int c = run.c0; c < run.c1; ++c) cand.push_back(static_cast<std::uint32_t>(run.row * W + c));
      }
      const std::vector<std::uint8_t> over = detail::overhangFlags(D, E, K, p.classify_zbuf, p.removal_edge_guard_px, cand);
      if (std::find(over.begin(), over.end(), std::uint8_t{1}) != over.end()) {
        thread_local PixelMask evidence_scratch;  // reused (a fresh copy costs page faults)
        PixelMask& evidence = evidence_scratch;
        evidence = is_removed;
        for (std::size_t k = 0; k < cand.size(); ++k)
          if (over[k]) evidence[cand[k]] = 0;
        rc = detail::runComponents(evidence, W, H);
        keep = keptRegions(evidence, rc);
      }
    }
    for (std::size_t k = 0; k < rc.runs.size(); ++k) {
      if (!keep[rc.comp[k]]) continue;
      const detail::Run& run = rc.runs[k];
      const float* d = D.depth_m.data() + static_cast<std::size_t>(run.row) * W;
      for (int c = run.c0; c < run.c1; ++c) r.supporting -= isValidDepth(d[c]) ? 1 : 0;  // was D_s
      fillRun(run, PixelSet::kRemoved);
      r.removed += static_cast<std::size_t>(run.c1 - run.c0);
    }
  }
}

void novelUsable(const AdaptiveClassification& ac, int W, int H, const ClassifyParams& p, PixelMask& usable) {
  detail::usableFromZbuffer(ac.novel_zbuf, W, H, p, usable);
}

PixelMask validNonDiscontinuous(const DepthImage& D, double discontinuity_m, bool scale_by_z2,
                                std::size_t* usable) {
  PixelMask m = detail::discontinuities(D.depth_m, D.width_px, D.height_px, discontinuity_m, scale_by_z2, true);
  std::size_t n = 0;
  for (std::size_t i = 0; i < D.size(); ++i) {
    const bool ok = isValidDepth(D.depth_m[i]) && !m[i];
    m[i] = ok;
    n += ok;
  }
  if (usable) *usable = n;
  return m;
}

TriangleMesh triangulateGrid(const DepthImage& D, const PixelMask& usable, const Intrinsics& K,
                             const Isometry3d& T_W_C, std::vector<std::uint32_t>* tri_pixel) {
  const int W = D.width_px, H = D.height_px;
  TriangleMesh S;
  if (W < 2 || H < 2) return S;
  // Only the columns between a row's first and last usable pixel are visited (late MABDI frames
  // have a few novel slivers only); rows without one are skipped.
  std::vector<int> col_lo(H, W), col_hi(H, -1);
  for (int row = 0; row < H; ++row) {
    const std::uint8_t* u = usable.data() + static_cast<std::size_t>(row) * W;
    const std::uint8_t* first = std::find(u, u + W, std::uint8_t{1});
    if (first == u + W) continue;
    int last = W - 1;
    while (!u[last]) --last;
    col_lo[row] = static_cast<int>(first - u);
    col_hi[row] = last;
  }
  auto rowUsable = [&](int row) { return col_hi[row] >= 0; };
  auto pairUsable = [&](int row) { return rowUsable(row) && rowUsable(row + 1); };
  // Columns c of the 2x2 blocks (c, c + 1) of rows (row, row + 1) that can hold a triangle.
  auto pairCols = [&](int row, int& c0, int& c1) {
    c0 = std::max(0, std::min(col_lo[row], col_lo[row + 1]) - 1);
    c1 = std::min(W - 2, std::max(col_hi[row], col_hi[row + 1]));
  };
  // Pass 1: triangles kept and the pixels they reference.
  // Per-thread scratch, reused from call to call: fresh image-sized buffers every frame cost page
  // faults and cache misses that dominate a frame with few novel pixels.
  // The buffers are moved out of the scratch into locals (which the compiler can keep in
  // registers, unlike a reference to a thread_local) and handed back at the end.
  thread_local std::vector<std::uint8_t> tri_ok_scratch;
  thread_local std::vector<std::uint32_t> vid_scratch;
  std::vector<std::uint8_t> tri_ok = std::move(tri_ok_scratch);  // bit0: upper, bit1: lower
  std::vector<std::uint32_t> vid = std::move(vid_scratch);
  struct GiveBack {
    std::vector<std::uint8_t>& a;
    std::vector<std::uint32_t>& b;
    ~GiveBack() {
      tri_ok_scratch = std::move(a);
      vid_scratch = std::move(b);
    }
  } give_back{tri_ok, vid};
  tri_ok.assign(static_cast<std::size_t>(W - 1) * (H - 1), 0);
  vid.assign(D.size(), 0);
  std::size_t n_tris = 0;
  for (int row = 0; row + 1 < H; ++row) {
    if (!pairUsable(row)) continue;
    const std::uint8_t* u0 = usable.data() + static_cast<std::size_t>(row) * W;
    const std::uint8_t* u1 = u0 + W;
    int c0, c1;
    pairCols(row, c0, c1);
    for (int col = c0; col <= c1; ++col) {
      const bool a = u0[col], b = u0[col + 1], c = u1[col], d = u1[col + 1];
      const std::uint8_t t = static_cast<std::uint8_t>((a && b && c ? 1 : 0) | (b && d && c ? 2 : 0));
      if (!t) continue;
      tri_ok[static_cast<std::size_t>(row) * (W - 1) + col] = t;
      const std::size_t p = static_cast<std::size_t>(row) * W + col;
      if (t & 1) vid[p] = vid[p + 1] = vid[p + W] = 1, ++n_tris;
      if (t & 2) vid[p + 1] = vid[p + W + 1] = vid[p + W] = 1, ++n_tris;
    }
  }
  // Pass 2: compact the referenced pixels into vertices, back-projected to the world.
  const Eigen::Matrix3d R = T_W_C.linear();
  const Vec3d t_W = T_W_C.translation();
  std::uint32_t next = 0;
  // Every vertex is a usable pixel, so it lies within its row's usable span.
  for (int row = 0; row < H; ++row) {
    if (!rowUsable(row)) continue;
    const std::size_t base = static_cast<std::size_t>(row) * W;
    for (std::size_t p = base + col_lo[row]; p <= base + col_hi[row]; ++p)
      if (vid[p]) vid[p] = ++next;  // 1-based while counting
  }
  S.vertices_W.resize(next);
  S.triangles.reserve(n_tris);
  if (tri_pixel) {
    tri_pixel->clear();
    tri_pixel->reserve(n_tris);
  }
  for (int row = 0; row < H; ++row) {
    if (!rowUsable(row)) continue;
    for (int col = col_lo[row]; col <= col_hi[row]; ++col) {
      const std::size_t p = static_cast<std::size_t>(row) * W + col;
      if (!vid[p]) continue;
      const double z = D.depth_m[p];
      S.vertices_W[vid[p] - 1] = (R * (K.ray_C(col, row) * z) + t_W).cast<float>();
    }
  }
  for (int row = 0; row + 1 < H; ++row) {
    if (!pairUsable(row)) continue;
    int c0, c1;
    pairCols(row, c0, c1);
    for (int col = c0; col <= c1; ++col) {
      const std::uint8_t t = tri_ok[static_cast<std::size_t>(row) * (W - 1) + col];
      if (!t) continue;
      const std::size_t p = static_cast<std::size_t>(row) * W + col;
      if (t & 1) S.triangles.push_back({vid[p] - 1, vid[p + 1] - 1, vid[p + W] - 1});
      if (t & 2) S.triangles.push_back({vid[p + 1] - 1, vid[p + W + 1] - 1, vid[p + W] - 1});
      if (tri_pixel) {
        if (t & 1) tri_pixel->push_back(static_cast<std::uint32_t>(p));
        if (t & 2) tri_pixel->push_back(static_cast<std::uint32_t>(p));
      }
    }
  }
  return S;
}

std::vector<SurfacePatch> splitByImageTiles(const TriangleMesh& S, const std::vector<std::uint32_t>& tri_pixel,
                                            int width_px, int tile_px) {
  std::vector<SurfacePatch> out;
  if (S.empty()) return out;
  const int tiles_x = (width_px + tile_px - 1) / tile_px;
  std::vector<int> patch_of_tile;
  std::vector<std::uint32_t> local(S.vertices_W.size(), 0);
  std::vector<int> local_owner(S.vertices_W.size(), -1);
  for (std::size_t f = 0; f < S.triangles.size(); ++f) {
    const std::uint32_t p = tri_pixel[f];
    const int tile = static_cast<int>((p / width_px) / tile_px) * tiles_x + static_cast<int>((p % width_px) / tile_px);
    if (tile >= static_cast<int>(patch_of_tile.size())) patch_of_tile.resize(tile + 1, -1);
    if (patch_of_tile[tile] < 0) {
      patch_of_tile[tile] = static_cast<int>(out.size());
      out.emplace_back();
    }
    const int pi = patch_of_tile[tile];
    SurfacePatch& patch = out[pi];
    std::array<std::uint32_t, 3> t{};
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t v = S.triangles[f][k];
      if (local_owner[v] != pi) {  // vertices on a tile border are copied into each patch
        local_owner[v] = pi;
        local[v] = static_cast<std::uint32_t>(patch.mesh.vertices_W.size());
        patch.mesh.vertices_W.push_back(S.vertices_W[v]);
      }
      t[k] = local[v];
    }
    patch.mesh.triangles.push_back(t);
    patch.source_face.push_back(static_cast<std::uint32_t>(f));
  }
  return out;
}

std::size_t appendSurface(OmMesh& M, const TriangleMesh& S, std::vector<OmMesh::FaceHandle>* faces) {
  if (faces) faces->clear();
  if (S.empty()) return 0;
  // OpenMesh prints every refused add_face; the fallback below handles them, so keep it quiet.
  static const bool quiet = [] {
    omerr().disable();
    return true;
  }();
  (void)quiet;
  std::vector<OmMesh::VertexHandle> vh(S.vertices_W.size());
  for (std::size_t i = 0; i < S.vertices_W.size(); ++i) {
    const Vec3f& v = S.vertices_W[i];
    vh[i] = M.add_vertex(OmMesh::Point(v.x(), v.y(), v.z()));
  }
  std::size_t added = 0;
  for (const auto& t : S.triangles) {
    auto f = M.add_face(vh[t[0]], vh[t[1]], vh[t[2]]);
    if (!f.is_valid()) {
      // Non-manifold configuration for OpenMesh: give this face its own vertices.
      OmMesh::VertexHandle c[3];
      for (int k = 0; k < 3; ++k) c[k] = M.add_vertex(M.point(vh[t[k]]));
      f = M.add_face(c[0], c[1], c[2]);
    }
    added += f.is_valid() ? 1 : 0;
    if (faces) faces->push_back(f);
  }
  return added;
}

}  // namespace mabdi
