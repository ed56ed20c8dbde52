// The crack pixels of the map as one frame sees it (see cracks.hpp and results/README.md).
#include "mabdi/cracks.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <cmath>
#include <functional>

#include "mabdi/depth_units.hpp"

namespace mabdi {

std::size_t countCrackPixels(const DepthImage& D, const DepthImage& E, const Intrinsics& K, const CrackParams& p,
                             PixelMask* cracks) {
  const int W = D.width_px, H = D.height_px;
  if (cracks) cracks->assign(D.size(), 0);
  if (E.size() != D.size()) return 0;
  const DepthUnits u(p, K);
  const float* z = D.depth_m.data();
  const float* e = E.depth_m.data();
  auto explained = [&](std::size_t i) {
    return isValidDepth(z[i]) && isValidDepth(e[i]) && std::abs(u.code(z[i]) - u.code(e[i])) <= u.thr(p.explained, z[i]);
  };
  const int reach = std::max(p.reach_px, 1);
  static constexpr int kDirs[4][2] = {{1, 0}, {0, 1}, {1, 1}, {1, -1}};
  return tbb::parallel_reduce(
      tbb::blocked_range<int>(0, H, 8), std::size_t{0},
      [&](const tbb::blocked_range<int>& rg, std::size_t acc) {
        for (int row = rg.begin(); row < rg.end(); ++row) {
          for (int col = 0; col < W; ++col) {
            const std::size_t i = static_cast<std::size_t>(row) * W + col;
            if (!isValidDepth(z[i])) continue;
            const float c = u.code(z[i]);
            // Through the map: no hit, or a hit behind D beyond the threshold.
            if (isValidDepth(e[i]) && u.code(e[i]) - c <= u.thr(p.explained, z[i])) continue;
            const float t = u.thrJump(p.discontinuity, z[i]);
            // Walks from the pixel in one direction over unexplained pixels of its surface; true at
            // an explained one within reach.
            auto side = [&](int dx, int dy) {
              for (int k = 1; k <= reach; ++k) {
                const int cc = col + k * dx, rr = row + k * dy;
                if (cc < 0 || cc >= W || rr < 0 || rr >= H) return false;
                const std::size_t q = static_cast<std::size_t>(rr) * W + cc;
                if (!isValidDepth(z[q]) || std::abs(u.code(z[q]) - c) > t * static_cast<float>(k)) return false;
                if (explained(q)) return true;
              }
              return false;
            };
            bool crack = false;
            for (const auto& d : kDirs)
              if (side(d[0], d[1]) && side(-d[0], -d[1])) {
                crack = true;
                break;
              }
            if (!crack) continue;
            ++acc;
            if (cracks) (*cracks)[i] = 1;
          }
        }
        return acc;
      },
      std::plus<std::size_t>());
}

}  // namespace mabdi
