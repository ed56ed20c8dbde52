// Step 2 of a MABDI frame without removal (ClassifyParams::mode reference for units zbuffer, or
// metric): which pixels of D are novel, and which may be grid-triangle corners.
#include "mabdi/classify.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <functional>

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
}  // namespace detail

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
    r.usable_pixels = p.corners ? detail::usableFromZbuffer(dD, W, H, p, r.usable) : 0;
    return;
  } else if (p.mode == "metric") {
    const PixelMask disc = p.corners ? detail::discontinuities(D.depth_m, W, H, p.discontinuity_m, p.scale_by_z2, true)
                                     : PixelMask();
    parallelPixels(n, [&](std::size_t i) {
      const float z = D.depth_m[i];
      if (!isValidDepth(z)) return;
      const float e = have_e ? E.depth_m[i] : kInvalidDepth;
      const double thr = p.scale_by_z2 ? p.classify_m * z * z : p.classify_m;
      const bool novel = !isValidDepth(e) || std::abs(z - e) > thr;
      r.novel[i] = novel;
      r.usable[i] = novel && p.corners && !disc[i];
    });
  } else {
    throw ConfigError("mabdi", "mode", "\"" + p.mode + "\"", "one of: reference, metric");
  }
  r.valid_pixels = D.countValid();
  r.novel_pixels = countSet(r.novel);
  r.usable_pixels = countSet(r.usable);
}

void classifyBand(const DepthImage& D, const DepthImage& E, const DepthUnits& u, double explained, double free_space,
                  int min_blob_px, int erode_px, AdaptiveClassification& out) {
  const std::size_t n = D.size();
  const bool have_e = E.size() == n;
  out.set.resize(n);
  out.removal_candidates.clear();
  out.novel_zbuf.clear();
  struct Counts {
    std::size_t unseen = 0, supporting = 0, removed = 0, new_object = 0;
  };
  const Counts c = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, n, 8192), Counts{},
      [&](const tbb::blocked_range<std::size_t>& rg, Counts acc) {
        for (std::size_t i = rg.begin(); i < rg.end(); ++i) {
          const float z = D.depth_m[i];
          const float e = have_e ? E.depth_m[i] : kInvalidDepth;
          PixelSet v = PixelSet::kInvalid;
          if (isValidDepth(z)) {
            if (!isValidDepth(e)) {
              v = PixelSet::kUnseen;
            } else {
              const float ch = u.code(e) - u.code(z);  // C = E - D
              if (std::abs(ch) <= u.thr(explained, z))
                v = PixelSet::kSupporting;
              else if (ch < -u.thr(free_space, z))
                v = PixelSet::kRemoved;
              else if (ch > 0)
                v = PixelSet::kNew;  // the map lies behind the band: something stands in front
            }
          }
          out.set[i] = v;
          acc.unseen += v == PixelSet::kUnseen;
          acc.supporting += v == PixelSet::kSupporting;
          acc.removed += v == PixelSet::kRemoved;
          acc.new_object += v == PixelSet::kNew;
        }
        return acc;
      },
      [](Counts a, const Counts& b) {
        a.unseen += b.unseen;
        a.supporting += b.supporting;
        a.removed += b.removed;
        a.new_object += b.new_object;
        return a;
      });
  out.unseen = c.unseen;
  out.supporting = c.supporting;
  out.removed = c.removed;
  out.new_object = 0;
  if (c.new_object == 0) return;
  // D_n: regions with a core of at least min_blob_px after the opening; the others speak for nothing.
  const int W = D.width_px, H = D.height_px;
  thread_local PixelMask cand_scratch;  // reused from frame to frame
  PixelMask& cand = cand_scratch;
  cand.resize(n);
  for (std::size_t i = 0; i < n; ++i) cand[i] = out.set[i] == PixelSet::kNew;
  const detail::RunComponents rc = detail::runComponents(cand, W, H);
  const std::vector<std::uint8_t> keep =
      detail::regionsWithCore(cand, W, H, rc, erode_px, static_cast<std::size_t>(std::max(1, min_blob_px)));
  for (std::size_t k = 0; k < rc.runs.size(); ++k) {
    const detail::Run& run = rc.runs[k];
    PixelSet* row = out.set.data() + static_cast<std::size_t>(run.row) * W;
    const bool kept = keep[rc.comp[k]];
    std::fill(row + run.c0, row + run.c1, kept ? PixelSet::kNew : PixelSet::kInvalid);
    if (kept) out.new_object += static_cast<std::size_t>(run.c1 - run.c0);
  }
}

void novelCorners(const AdaptiveClassification& ac, const DepthImage& D, const DepthUnits& u, double discontinuity,
                  PixelMask& usable) {
  const int W = D.width_px, H = D.height_px;
  usable.assign(D.size(), 0);
  tbb::parallel_for(tbb::blocked_range<int>(0, H, 16), [&](const tbb::blocked_range<int>& r) {
    for (int row = r.begin(); row < r.end(); ++row)
      for (int col = 0; col < W; ++col) {
        const std::size_t i = static_cast<std::size_t>(row) * W + col;
        if (ac.set[i] != PixelSet::kUnseen && ac.set[i] != PixelSet::kNew) continue;
        const float z = D.depth_m[i], c = u.code(z), t = u.thrJump(discontinuity, z);
        bool jump = false;
        if (col + 1 < W && isValidDepth(D.depth_m[i + 1])) jump = std::abs(u.code(D.depth_m[i + 1]) - c) > t;
        if (!jump && row + 1 < H && isValidDepth(D.depth_m[i + W])) jump = std::abs(u.code(D.depth_m[i + W]) - c) > t;
        usable[i] = !jump;
      }
  });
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

}  // namespace mabdi
