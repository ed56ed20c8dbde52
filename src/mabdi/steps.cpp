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

PixelMask referenceUsable(const DepthImage& D, const PixelMask& novel, const Intrinsics& K, const ClassifyParams& p) {
  const std::size_t n = D.size();
  const double zn = K.min_depth_m, zf = K.max_depth_m;
  // Known pixels are pushed to the far plane before the discontinuity test (the 2016 code).
  // Scratch reused from call to call (see triangulateGrid). Bound to a reference: inside the
  // parallel loop a thread_local name would mean each worker's own (empty) instance.
  thread_local std::vector<float> dD_scratch;
  std::vector<float>& dD = dD_scratch;
  dD.resize(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i)
      dD[i] = novel[i] && isValidDepth(D.depth_m[i]) ? static_cast<float>(zbufferFromMetric(D.depth_m[i], zn, zf)) : 1.0f;
  });
  PixelMask usable;
  usableFromZbuffer(dD, D.width_px, D.height_px, p, usable);
  return usable;
}

}  // namespace detail

void expectedDepth(const RayScene& map, const Frame& frame, RayHits& E, bool want_ids,
                   const ClassifyParams* cp, bool cast_unmeasured) {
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
  std::vector<float> max_t(n, 0.0f);
  const double near_m = frame.K.min_depth_m, far_m = frame.K.max_depth_m;
  for (std::size_t i = 0; i < n; ++i) {
    const float z = frame.depth.depth_m[i];
    if (!isValidDepth(z)) {
      if (cast_unmeasured) max_t[i] = static_cast<float>(far_m);
      continue;
    }
    double t = std::numeric_limits<double>::infinity();
    if (cp && cp->mode == "reference") {
      const double d_lim = zbufferFromMetric(z, near_m, far_m) + cp->classify_zbuf;
      if (d_lim < 1.0) t = metricFromZbuffer(d_lim, near_m, far_m);  // else: no-hit (d = 1) may be known
    } else if (cp) {
      t = z + (cp->scale_by_z2 ? cp->classify_m * z * z : cp->classify_m);
    }
    max_t[i] = static_cast<float>(std::min(t * 1.0001 + 1e-4, 1e30));
  }
  map.render(frame.K, frame.T_W_C, E, want_ids, /*clip_to_range=*/false, &max_t);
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
  const int W = D.width_px, H = D.height_px;
  const std::size_t n = D.size();
  const bool have_e = E.size() == n;
  ClassifyResult r;
  r.novel.assign(n, 0);
  r.usable.assign(n, 0);
  if (p.mode == "reference") {
    // One pass gives the novel mask, the valid and novel counts, and the z-buffer image with
    // known pixels pushed to the far plane; a second gives the usable corners.
    const double zn = K.min_depth_m, zf = K.max_depth_m, thr = p.classify_zbuf;
    thread_local std::vector<float> dD_scratch;  // reused; bound to a reference as in referenceUsable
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
    return r;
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
  return r;
}

void AdaptiveClassification::recount() {
  unseen = supporting = new_object = removed = 0;
  for (PixelSet s : set) {
    unseen += s == PixelSet::kUnseen;
    supporting += s == PixelSet::kSupporting;
    new_object += s == PixelSet::kNew;
    removed += s == PixelSet::kRemoved;
  }
}

namespace detail {

PixelMask keepLargeBlobs(const PixelMask& mask, int W, int H, int min_px, const PixelMask* core) {
  PixelMask out(mask.size(), 0);
  std::vector<std::uint8_t> seen(mask.size(), 0);
  std::vector<std::uint32_t> stack, blob;
  for (std::size_t s = 0; s < mask.size(); ++s) {
    if (!mask[s] || seen[s]) continue;
    stack.assign(1, static_cast<std::uint32_t>(s));
    blob.clear();
    seen[s] = 1;
    while (!stack.empty()) {
      const std::uint32_t p = stack.back();
      stack.pop_back();
      blob.push_back(p);
      const int col = static_cast<int>(p % W), row = static_cast<int>(p / W);
      const std::uint32_t nb[4] = {p - 1, p + 1, p - static_cast<std::uint32_t>(W), p + static_cast<std::uint32_t>(W)};
      const bool ok[4] = {col > 0, col + 1 < W, row > 0, row + 1 < H};
      for (int k = 0; k < 4; ++k)
        if (ok[k] && mask[nb[k]] && !seen[nb[k]]) {
          seen[nb[k]] = 1;
          stack.push_back(nb[k]);
        }
    }
    int count = static_cast<int>(blob.size());
    if (core) {
      count = 0;
      for (auto p : blob) count += (*core)[p] ? 1 : 0;
    }
    if (count >= min_px)
      for (auto p : blob) out[p] = 1;
  }
  return out;
}

PixelMask openMask(const PixelMask& mask, int W, int H, int r) {
  // Only the rows that hold set pixels (and r rows around them) can change; they are processed in
  // parallel, each step into its own buffer.
  int first = H, last = -1;
  for (int row = 0; row < H; ++row) {
    const std::uint8_t* m = mask.data() + static_cast<std::size_t>(row) * W;
    if (std::find(m, m + W, std::uint8_t{1}) != m + W) {
      first = std::min(first, row);
      last = row;
    }
  }
  PixelMask cur(mask.size(), 0);
  if (last < 0) return cur;
  const int lo = std::max(0, first - r), hi = std::min(H - 1, last + r);
  cur = mask;
  PixelMask next(mask.size(), 0);
  auto step = [&](bool erode) {
    tbb::parallel_for(tbb::blocked_range<int>(lo, hi + 1, 16), [&](const tbb::blocked_range<int>& rg) {
      for (int row = rg.begin(); row < rg.end(); ++row) {
        const std::uint8_t* in = cur.data() + static_cast<std::size_t>(row) * W;
        const std::uint8_t* up = row > 0 ? in - W : nullptr;
        const std::uint8_t* down = row + 1 < H ? in + W : nullptr;
        std::uint8_t* o = next.data() + static_cast<std::size_t>(row) * W;
        for (int col = 0; col < W; ++col) {
          const bool l = col > 0 && in[col - 1], rr = col + 1 < W && in[col + 1], u = up && up[col], d = down && down[col];
          o[col] = erode ? (in[col] && l && rr && u && d) : (in[col] || l || rr || u || d);
        }
      }
    });
    std::swap(cur, next);
  };
  for (int i = 0; i < r; ++i) step(true);
  for (int i = 0; i < r; ++i) step(false);
  for (std::size_t i = static_cast<std::size_t>(lo) * W; i < static_cast<std::size_t>(hi + 1) * W; ++i) cur[i] = cur[i] && mask[i];
  return cur;
}

}  // namespace detail

AdaptiveClassification classifyAdaptive(const DepthImage& D, const DepthImage& E, const Intrinsics& K,
                                        const AdaptiveParams& p) {
  const int W = D.width_px, H = D.height_px;
  const std::size_t n = D.size();
  const bool have_e = E.size() == n;
  const double zn = K.min_depth_m, zf = K.max_depth_m;
  AdaptiveClassification r;
  r.set.assign(n, PixelSet::kInvalid);
  PixelMask is_new(n, 0);
  PixelMask& is_removed = r.removal_candidates;
  is_removed.assign(n, 0);
  const float far_z = static_cast<float>(zf);
  struct Any {
    std::size_t new_object = 0, removed = 0;  // candidate pixels before the blob analysis
  };
  const Any any = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, 8192), Any{},
      [&](const tbb::blocked_range<std::size_t>& rg, Any acc) {
        for (std::size_t i = rg.begin(); i < rg.end(); ++i) {
          const float z = D.depth_m[i];
          const float e = have_e ? E.depth_m[i] : kInvalidDepth;
          if (!isValidDepth(z)) {
            // Free space up to the far limit: only a removal can follow from it.
            if (p.miss_is_free_space && isValidDepth(e) && e < far_z &&
                zbufferFromMetric(e, zn, zf) < 1.0 - p.classify_zbuf) {
              is_removed[i] = 1;
              ++acc.removed;
            }
            continue;
          }
          if (!isValidDepth(e)) {
            r.set[i] = PixelSet::kUnseen;
            continue;
          }
          const double c = zbufferFromMetric(e, zn, zf) - zbufferFromMetric(z, zn, zf);  // C = E - D in z-buffer units
          if (c > p.classify_zbuf) {
            is_new[i] = 1;
            ++acc.new_object;
          } else if (c < -p.classify_zbuf) {
            is_removed[i] = 1;
            ++acc.removed;
          }
          r.set[i] = PixelSet::kSupporting;
        }
        return acc;
      },
      [](Any a, const Any& b) {
        a.new_object += b.new_object;
        a.removed += b.removed;
        return a;
      });
  // Blob analysis only where a blob could reach the minimum size (a static scene has next to
  // nothing to analyse).
  const auto min_px = static_cast<std::size_t>(std::max(p.min_blob_px, 1));
  if (any.new_object >= min_px) {
    const PixelMask big_new = detail::keepLargeBlobs(is_new, W, H, p.min_blob_px);
    for (std::size_t i = 0; i < n; ++i)
      if (big_new[i]) r.set[i] = PixelSet::kNew;
  }
  if (any.removed >= min_px) {
    // D_r regions count by their core after an opening (thin strips along silhouettes have none),
    // and are kept whole.
    const PixelMask opened = p.removal_erode_px > 0 ? detail::openMask(is_removed, W, H, p.removal_erode_px) : is_removed;
    if (static_cast<std::size_t>(std::count(opened.begin(), opened.end(), std::uint8_t{1})) >= min_px) {
      const PixelMask big_removed = detail::keepLargeBlobs(is_removed, W, H, p.min_blob_px, &opened);
      for (std::size_t i = 0; i < n; ++i)
        if (big_removed[i]) r.set[i] = PixelSet::kRemoved;
    }
  }
  r.recount();
  return r;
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
