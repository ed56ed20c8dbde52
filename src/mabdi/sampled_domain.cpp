// The sampled triangulation's mask steps (small regions, silhouettes) and the smoothing of a novel
// pixel's value: the parts without CGAL.
#include "mabdi/sampled_domain.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <functional>
#include <queue>

#include "sensor/noise.hpp"

namespace mabdi::sampled_detail {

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

}  // namespace mabdi::sampled_detail
