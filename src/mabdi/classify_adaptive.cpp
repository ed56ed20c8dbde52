// Step 2 of a MABDI frame with removal.method immediate (the 2013 proposal): the four sets D_u, D_s, D_n, D_r, with
// blob analysis of the changes.
#include "mabdi/classify.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <functional>

#include "sensor/noise.hpp"

namespace mabdi {
namespace detail {

RunComponents runComponents(const PixelMask& mask, int W, int H, bool eight_connected) {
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
  // Eight-connected: a run of the row above reaches one column further on each side.
  const int reach = eight_connected ? 1 : 0;
  for (int row = 1; row < H; ++row) {
    std::uint32_t a = rc.row_begin[row - 1], b = rc.row_begin[row];
    const std::uint32_t a_end = rc.row_begin[row], b_end = rc.row_begin[row + 1];
    while (a < a_end && b < b_end) {
      const Run &ra = rc.runs[a], &rb = rc.runs[b];
      if (ra.c0 - reach < rb.c1 && rb.c0 < ra.c1 + reach) {
        const std::uint32_t x = find(a), y = find(b);
        if (x != y) parent[std::max(x, y)] = std::min(x, y);
      }
      if (ra.c1 + reach < rb.c1) ++a; else ++b;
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

namespace {

// The fill of one run of pixels of r.set with `v`.
void fillRun(AdaptiveClassification& r, int W, const detail::Run& run, PixelSet v) {
  PixelSet* row = r.set.data() + static_cast<std::size_t>(run.row) * W;
  std::fill(row + run.c0, row + run.c1, v);
}

// D_n regions below the blob size are supporting: back to the far plane for the corners; the
// others are new.
void keepNewBlobs(AdaptiveClassification& r, const PixelMask& is_new, int W, int H, std::size_t min_px) {
  const detail::RunComponents rc = detail::runComponents(is_new, W, H);
  for (std::size_t k = 0; k < rc.runs.size(); ++k) {
    const detail::Run& run = rc.runs[k];
    if (rc.size_px[rc.comp[k]] < min_px) {
      float* z = r.novel_zbuf.data() + static_cast<std::size_t>(run.row) * W;
      std::fill(z + run.c0, z + run.c1, 1.0f);
      continue;
    }
    fillRun(r, W, run, PixelSet::kNew);
    r.new_object += static_cast<std::size_t>(run.c1 - run.c0);
  }
  r.supporting -= r.new_object;
}

// D_r regions count by their core after an opening (thin strips along silhouettes have none),
// and are kept whole. The core lies inside its region, so only regions of at least min_px pixels
// are opened (within their bounding box).
void keepRemovalRegions(AdaptiveClassification& r, const DepthImage& D, const DepthImage& E, const Intrinsics& K,
                        const AdaptiveParams& p, std::size_t min_px) {
  const int W = D.width_px, H = D.height_px;
  const PixelMask& is_removed = r.removal_candidates;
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
    fillRun(r, W, run, PixelSet::kRemoved);
    r.removed += static_cast<std::size_t>(run.c1 - run.c0);
  }
}

}  // namespace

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
  // Blob analysis only when there are candidates (a static scene has few).
  if (any.new_object > 0) keepNewBlobs(r, is_new, W, H, min_px);
  if (any.removed >= min_px) keepRemovalRegions(r, D, E, K, p, min_px);
}

void novelUsable(const AdaptiveClassification& ac, int W, int H, const ClassifyParams& p, PixelMask& usable) {
  detail::usableFromZbuffer(ac.novel_zbuf, W, H, p, usable);
}

std::size_t promoteRemembered(AdaptiveClassification& ac, const RayHits& E, const std::vector<std::uint8_t>& remembered,
                              PixelMask& promoted) {
  promoted.clear();
  if (remembered.empty()) return 0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < ac.set.size(); ++i) {
    const std::uint32_t obj = E.object_id[i];
    if (!ac.removal_candidates[i] || ac.set[i] == PixelSet::kRemoved || obj >= remembered.size() || !remembered[obj])
      continue;
    if (promoted.empty()) promoted.assign(ac.set.size(), 0);
    ac.supporting -= ac.set[i] == PixelSet::kSupporting;  // else unmeasured (free space)
    ++ac.removed;
    ac.set[i] = PixelSet::kRemoved;
    promoted[i] = 1;
    ++n;
  }
  return n;
}

}  // namespace mabdi
