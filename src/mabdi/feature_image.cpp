// The feature image F = (|D * K_S| + |D * K_L|) * K_G of the sampled triangulation (the 2013
// proposal), on the tiles around the pixels that need it.
#include "mabdi/feature_image.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

namespace mabdi {
namespace {

constexpr int kTile = 8;  // F is computed on the tiles that hold the pixels asking for it

std::vector<std::uint8_t> dilateTiles(const std::vector<std::uint8_t>& t, int TW, int TH, int r) {
  if (r <= 0) return t;
  std::vector<std::uint8_t> out(t.size(), 0);
  for (int y = 0; y < TH; ++y)
    for (int x = 0; x < TW; ++x) {
      if (!t[static_cast<std::size_t>(y) * TW + x]) continue;
      for (int yy = std::max(0, y - r); yy <= std::min(TH - 1, y + r); ++yy)
        for (int xx = std::max(0, x - r); xx <= std::min(TW - 1, x + r); ++xx) out[static_cast<std::size_t>(yy) * TW + xx] = 1;
    }
  return out;
}

std::vector<std::uint32_t> listTiles(const std::vector<std::uint8_t>& t) {
  std::vector<std::uint32_t> v;
  for (std::size_t i = 0; i < t.size(); ++i)
    if (t[i]) v.push_back(static_cast<std::uint32_t>(i));
  return v;
}

// Runs f(pixel index, col, row) over every pixel of the listed tiles, in parallel over tiles.
template <class F>
void forTilePixels(const std::vector<std::uint32_t>& tiles, int W, int H, F&& f) {
  const int TW = (W + kTile - 1) / kTile;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, tiles.size(), 4), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t k = rg.begin(); k < rg.end(); ++k) {
      const int tx = static_cast<int>(tiles[k] % TW), ty = static_cast<int>(tiles[k] / TW);
      for (int row = ty * kTile; row < std::min(H, ty * kTile + kTile); ++row)
        for (int col = tx * kTile; col < std::min(W, tx * kTile + kTile); ++col)
          f(static_cast<std::size_t>(row) * W + col, col, row);
    }
  });
}

}  // namespace

namespace detail {

void computeFeature(const DepthImage& D, const Intrinsics& K, const PixelMask& where, const SampledParams& p, const DepthUnits& u,
                    FeatureWork& fw) {
  const int W = D.width_px, H = D.height_px;
  const std::size_t n = D.size();
  const int TW = (W + kTile - 1) / kTile, TH = (H + kTile - 1) / kTile;
  std::vector<std::uint8_t> need_f(static_cast<std::size_t>(TW) * TH, 0);
  for (int row = 0; row < H; ++row) {
    const std::uint8_t* m = where.data() + static_cast<std::size_t>(row) * W;
    for (int col = 0; col < W; col += kTile) {
      const int end = std::min(W, col + kTile);
      if (std::find(m + col, m + end, std::uint8_t{1}) != m + end) need_f[static_cast<std::size_t>(row / kTile) * TW + col / kTile] = 1;
    }
  }
  const int rg = std::max(1, static_cast<int>(std::ceil(3.0 * p.feature_sigma_px)));
  const int rl = std::max(p.feature_small_px, p.feature_large_px);
  const auto need_l = dilateTiles(need_f, TW, TH, (rg + kTile - 1) / kTile);
  const auto need_c = dilateTiles(need_l, TW, TH, (rl + kTile - 1) / kTile);
  if (fw.code.size() != n) fw.code.assign(n, 0.0f);
  if (fw.lap.size() != n) fw.lap.assign(n, 0.0f);
  fw.F.assign(n, 0.0f);
  std::vector<float>& code = fw.code;
  std::vector<float>& lap = fw.lap;
  std::vector<float>& F = fw.F;
  const float* z = D.depth_m.data();
  forTilePixels(listTiles(need_c), W, H, [&](std::size_t i, int, int) { code[i] = isValidDepth(z[i]) ? u.code(z[i]) : 0.0f; });
  // A stencil pair counts only if both taps are measured and on the surface of the centre.
  auto laplacian = [&](std::size_t i, int col, int row, int s) {
    const float c = code[i];
    const float t = u.thrJump(p.discontinuity, z[i]) * static_cast<float>(s);
    float sum = 0.0f;
    auto pair = [&](bool inside, std::size_t a, std::size_t b) {
      if (!inside || !isValidDepth(z[a]) || !isValidDepth(z[b])) return;
      if (std::abs(code[a] - c) > t || std::abs(code[b] - c) > t) return;
      sum += code[a] + code[b] - 2.0f * c;
    };
    const std::size_t ss = static_cast<std::size_t>(s), sw = ss * static_cast<std::size_t>(W);
    pair(col - s >= 0 && col + s < W, i - ss, i + ss);
    pair(row - s >= 0 && row + s < H, i - sw, i + sw);
    return std::abs(sum) / static_cast<float>(s * s);
  };
  forTilePixels(listTiles(need_l), W, H, [&](std::size_t i, int col, int row) {
    lap[i] = isValidDepth(z[i]) ? laplacian(i, col, row, p.feature_small_px) + laplacian(i, col, row, p.feature_large_px) : 0.0f;
  });
  // K_G: a separable Gaussian (zero where D is unmeasured), per tile with a margin of rg rows.
  std::vector<float> g(static_cast<std::size_t>(2 * rg) + 1);
  float gsum = 0.0f;
  for (int k = -rg; k <= rg; ++k) gsum += g[k + rg] = static_cast<float>(std::exp(-0.5 * k * k / (p.feature_sigma_px * p.feature_sigma_px)));
  for (float& v : g) v /= gsum;
  const std::vector<std::uint32_t> f_tiles = listTiles(need_f);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, f_tiles.size(), 2), [&](const tbb::blocked_range<std::size_t>& rgn) {
    std::vector<float> hbuf;  // the horizontal pass over the tile's rows and rg rows above and below
    for (std::size_t k = rgn.begin(); k < rgn.end(); ++k) {
      const int x0 = static_cast<int>(f_tiles[k] % TW) * kTile, y0 = static_cast<int>(f_tiles[k] / TW) * kTile;
      const int x1 = std::min(W, x0 + kTile), y1 = std::min(H, y0 + kTile);
      const int hy0 = std::max(0, y0 - rg), hy1 = std::min(H, y1 + rg), tw = x1 - x0;
      hbuf.assign(static_cast<std::size_t>(hy1 - hy0) * tw, 0.0f);
      for (int row = hy0; row < hy1; ++row) {
        const float* l = lap.data() + static_cast<std::size_t>(row) * W;
        float* h = hbuf.data() + static_cast<std::size_t>(row - hy0) * tw;
        for (int col = x0; col < x1; ++col) {
          float acc = 0.0f;
          for (int d = std::max(-rg, -col); d <= std::min(rg, W - 1 - col); ++d) acc += g[d + rg] * l[col + d];
          h[col - x0] = acc;
        }
      }
      for (int row = y0; row < y1; ++row)
        for (int col = x0; col < x1; ++col) {
          const std::size_t i = static_cast<std::size_t>(row) * W + col;
          if (!where[i]) continue;
          float acc = 0.0f;
          for (int rr = std::max(hy0, row - rg); rr <= std::min(hy1 - 1, row + rg); ++rr)
            acc += g[rr - row + rg] * hbuf[static_cast<std::size_t>(rr - hy0) * tw + (col - x0)];
          F[i] = acc;
        }
    }
  });
}



double featureNoiseFloor(const SampledParams& p, double sigma) {
  // A 5-point Laplacian of white noise has sigma sqrt(20) (divided by s^2 at spacing s); its mean
  // absolute value is sqrt(2/pi) times that, and the Gaussian keeps the mean.
  const double k = std::sqrt(2.0 / M_PI) * std::sqrt(20.0) * sigma;
  const double s = p.feature_small_px, l = p.feature_large_px;
  return k * (1.0 / (s * s) + 1.0 / (l * l));
}

std::vector<float> featureImage(const DepthImage& D, const Intrinsics& K, const PixelMask& where, const SampledParams& p) {
  FeatureWork fw;
  computeFeature(D, K, where, p, DepthUnits(p, K), fw);
  return fw.F;
}

}  // namespace detail
}  // namespace mabdi
