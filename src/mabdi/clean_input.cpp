// Stage 0 of a MABDI frame on a real sensor: the input cleaning (mabdi/clean_input.hpp).
#include "mabdi/clean_input.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>

namespace mabdi {
namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

template <class F>
void parallelRows(int H, F&& f) {
  tbb::parallel_for(tbb::blocked_range<int>(0, H, 8), [&](const tbb::blocked_range<int>& r) {
    for (int row = r.begin(); row < r.end(); ++row) f(row);
  });
}

// The largest depth difference the edge test lets two 4-neighbours at depth z have.
struct EdgeAllowance {
  double slope;  // tan(edge_slope) / f
  double k;      // edge_sigmas sqrt(2)
  const SigmaModel& sigma;
  float operator()(float z) const { return static_cast<float>(z * slope + k * sigma.axial(z)); }
};

EdgeAllowance allowanceOf(const Intrinsics& K, const SigmaModel& sigma, const CleanParams& p) {
  return {std::tan(p.edge_slope_deg * kDeg) / std::min(K.fx, K.fy), p.edge_sigmas * std::sqrt(2.0), sigma};
}

// Chebyshev dilation of a mask by r pixels (a row pass, then a column pass).
void dilateInto(const std::vector<std::uint8_t>& m, int W, int H, int r, std::vector<std::uint8_t>& out) {
  if (r <= 0) {
    out = m;
    return;
  }
  thread_local std::vector<std::uint8_t> rows_scratch;  // reused from frame to frame
  std::vector<std::uint8_t>& rows = rows_scratch;
  rows.assign(m.size(), 0);
  out.assign(m.size(), 0);
  parallelRows(H, [&](int row) {
    const std::uint8_t* in = m.data() + static_cast<std::size_t>(row) * W;
    std::uint8_t* o = rows.data() + static_cast<std::size_t>(row) * W;
    for (int col = 0; col < W; ++col) {
      if (!in[col]) continue;
      std::fill(o + std::max(0, col - r), o + std::min(W, col + r + 1), std::uint8_t{1});
    }
  });
  parallelRows(H, [&](int row) {
    std::uint8_t* o = out.data() + static_cast<std::size_t>(row) * W;
    for (int rr = std::max(0, row - r); rr <= std::min(H - 1, row + r); ++rr) {
      const std::uint8_t* in = rows.data() + static_cast<std::size_t>(rr) * W;
      for (int col = 0; col < W; ++col) o[col] |= in[col];
    }
  });
}

}  // namespace

namespace detail {

std::vector<std::uint8_t> depthEdges(const DepthImage& D, const Intrinsics& K, const SigmaModel& sigma,
                                     const CleanParams& p) {
  std::vector<std::uint8_t> edge;
  depthEdgesInto(D, K, sigma, p, edge);
  return edge;
}

void depthEdgesInto(const DepthImage& D, const Intrinsics& K, const SigmaModel& sigma, const CleanParams& p,
                    std::vector<std::uint8_t>& edge) {
  const int W = D.width_px, H = D.height_px;
  const EdgeAllowance allow = allowanceOf(K, sigma, p);
  edge.assign(D.size(), 0);
  // The side of a jump each pixel is on: kNearSide for the nearer pixel of the pair, kFarSide for the
  // farther. Right neighbours in one pass by row (a row's pairs touch its own bytes only); lower
  // neighbours in two: mark each pixel by how it differs from the one below it, then each row takes
  // its own marks and those of the row above.
  auto sides = [&](float a, float b, std::uint8_t& sa, std::uint8_t& sb) {
    if (!(a > 0) || !(b > 0) || !(std::abs(a - b) > allow(std::min(a, b)))) return;
    sa |= a < b ? kNearSide : kFarSide;
    sb |= a < b ? kFarSide : kNearSide;
  };
  parallelRows(H, [&](int row) {
    const float* z = D.depth_m.data() + static_cast<std::size_t>(row) * W;
    std::uint8_t* e = edge.data() + static_cast<std::size_t>(row) * W;
    for (int col = 0; col + 1 < W; ++col) sides(z[col], z[col + 1], e[col], e[col + 1]);
  });
  // down[i]: the sides of pixel i against the one below it (low bits) and of the one below against it.
  thread_local std::vector<std::uint8_t> down_scratch;  // reused from frame to frame
  std::vector<std::uint8_t>& down = down_scratch;
  down.assign(D.size(), 0);
  parallelRows(H - 1, [&](int row) {
    const float* z = D.depth_m.data() + static_cast<std::size_t>(row) * W;
    std::uint8_t* d = down.data() + static_cast<std::size_t>(row) * W;
    for (int col = 0; col < W; ++col) {
      std::uint8_t sa = 0, sb = 0;
      sides(z[col], z[col + W], sa, sb);
      d[col] = static_cast<std::uint8_t>(sa | (sb << 4));
    }
  });
  parallelRows(H, [&](int row) {
    std::uint8_t* e = edge.data() + static_cast<std::size_t>(row) * W;
    const std::uint8_t* d = down.data() + static_cast<std::size_t>(row) * W;
    const std::uint8_t* up = row > 0 ? d - W : nullptr;
    for (int col = 0; col < W; ++col) e[col] |= static_cast<std::uint8_t>((d[col] & 0x0F) | (up ? up[col] >> 4 : 0));
  });
}

DepthImage bilateral(const DepthImage& D, double sigma_px) {
  const int W = D.width_px, H = D.height_px;
  const int r = std::max(1, static_cast<int>(std::ceil(2.0 * sigma_px)));
  std::vector<float> ws(static_cast<std::size_t>(r) + 1);
  for (int k = 0; k <= r; ++k) ws[k] = static_cast<float>(std::exp(-0.5 * k * k / (sigma_px * sigma_px)));
  // One pass along rows (dc = 1) or columns (dc = W) of `in` into `out`.
  auto pass = [&](const DepthImage& in, DepthImage& out, bool along_rows) {
    parallelRows(H, [&](int row) {
      for (int col = 0; col < W; ++col) {
        const float z = in.at(col, row);
        if (!(z > 0)) {
          out.at(col, row) = kInvalidDepth;
          continue;
        }
        const float inv_range = 1.0f / (2.0f * (0.05f * z) * (0.05f * z));
        float sw = ws[0], sz = ws[0] * z;
        for (int k = -r; k <= r; ++k) {
          if (k == 0) continue;
          const int c = along_rows ? col + k : col, rr = along_rows ? row : row + k;
          if (c < 0 || rr < 0 || c >= W || rr >= H) continue;
          const float zk = in.at(c, rr);
          if (!(zk > 0)) continue;
          const float w = ws[std::abs(k)] * std::exp(-(zk - z) * (zk - z) * inv_range);
          sw += w;
          sz += w * zk;
        }
        out.at(col, row) = sz / sw;
      }
    });
  };
  DepthImage tmp(W, H), out(W, H);
  pass(D, tmp, true);
  pass(tmp, out, false);
  return out;
}

}  // namespace detail

std::size_t keepAgreeing(const DepthImage& D, const Intrinsics& K, const Isometry3d& T_W_C, const DepthImage& prev_D,
                         const Intrinsics& prev_K, const Isometry3d& prev_T_W_C, double tolerance, std::vector<std::uint8_t>& mask) {
  const Isometry3d T_P_C = prev_T_W_C.inverse() * T_W_C;  // this camera into the previous one
  const int W = D.width_px, H = D.height_px;
  std::size_t cleared = 0;
  for (int row = 0; row < H; ++row)
    for (int col = 0; col < W; ++col) {
      const std::size_t i = static_cast<std::size_t>(row) * W + col;
      if (!mask[i]) continue;
      const float z = D.depth_m[i];
      bool agrees = false;
      if (z > 0) {
        const Vec3d p = T_P_C * (K.ray_C(col, row) * static_cast<double>(z));
        if (p.z() > 0) {
          const int c = static_cast<int>(std::floor(prev_K.fx * p.x() / p.z() + prev_K.cx + 0.5));
          const int r = static_cast<int>(std::floor(prev_K.fy * p.y() / p.z() + prev_K.cy + 0.5));
          if (c >= 0 && r >= 0 && c < prev_D.width_px && r < prev_D.height_px) {
            const float zp = prev_D.at(c, r);
            agrees = zp > 0 && std::abs(zp - p.z()) <= tolerance * p.z();
          }
        }
      }
      if (!agrees) {
        mask[i] = 0;
        ++cleared;
      }
    }
  return cleared;
}

namespace {

// Only the far surface is eroded: a candidate within erode_px of a dropped edge pixel stays unless
// one of them lies on its surface (within the allowance per pixel step).
void keepNearSide(const DepthImage& D, const std::vector<std::uint8_t>& edge, const CleanParams& p, const EdgeAllowance& allow,
                  std::vector<std::uint8_t>& near_edge) {
  const int W = D.width_px, H = D.height_px;
  parallelRows(H, [&](int row) {
    for (int col = 0; col < W; ++col) {
      const std::size_t i = static_cast<std::size_t>(row) * W + col;
      if (!near_edge[i] || edge[i]) continue;
      const float z = D.depth_m[i];
      bool on_far = false;
      for (int dr = -p.erode_px; dr <= p.erode_px && !on_far; ++dr)
        for (int dc = -p.erode_px; dc <= p.erode_px && !on_far; ++dc) {
          const int c = col + dc, rr = row + dr;
          if (c < 0 || rr < 0 || c >= W || rr >= H) continue;
          const std::size_t q = static_cast<std::size_t>(rr) * W + c;
          on_far = edge[q] && std::abs(D.depth_m[q] - z) <= allow(z) * static_cast<float>(std::max(std::abs(dr), std::abs(dc)));
        }
      near_edge[i] = on_far;
    }
  });
}

// The grazing test: a surface at angle a to the ray changes the depth by about (z / f) tan(a) per
// pixel; where the depth changes by less than half that for the steepest kept angle, along both
// axes, the view cannot be grazing and the normal is not needed.
struct GrazingTest {
  GrazingTest(const DepthImage& depth, const Intrinsics& camera, const CleanParams& p)
      : Z(depth), K(camera), W(depth.width_px), H(depth.height_px), rn(std::max(1, p.normal_px)),
        min_cos(static_cast<float>(std::cos(std::min(p.max_angle_deg, 90.0) * kDeg))),
        steep_per_px(0.5f * static_cast<float>(std::tan(std::min(p.max_angle_deg, 89.9) * kDeg) / std::max(camera.fx, camera.fy))) {}
  bool mayBeSteep(int col, int row, float z) const {
    const float lim = steep_per_px * z * static_cast<float>(rn);
    auto steep = [&](int dc, int dr) {
      const int c1 = col + dc * rn, r1 = row + dr * rn, c0 = col - dc * rn, r0 = row - dr * rn;
      const float a = c1 >= 0 && r1 >= 0 && c1 < W && r1 < H ? Z.at(c1, r1) : 0.0f;
      const float b = c0 >= 0 && r0 >= 0 && c0 < W && r0 < H ? Z.at(c0, r0) : 0.0f;
      if (a > 0 && b > 0) return std::abs(a - b) > 2.0f * lim;
      if (a > 0) return std::abs(a - z) > lim;
      if (b > 0) return std::abs(b - z) > lim;
      return false;
    };
    return steep(1, 0) || steep(0, 1);
  }
  bool grazing(int col, int row, float z, float allowance) const {
    if (!mayBeSteep(col, row, z)) return false;
    const float c = viewCosine(Z, K, col, row, rn, allowance);
    return c >= 0 && c < min_cos;
  }
  const DepthImage& Z;
  const Intrinsics& K;
  int W, H, rn;
  float min_cos, steep_per_px;
};

// Whether a measured pixel with fewer than min_neighbours 8-neighbours on its surface is isolated.
bool isolated(const DepthImage& D, int col, int row, float z, float lim, int min_neighbours) {
  int n = 0;
  for (int dr = -1; dr <= 1; ++dr)
    for (int dc = -1; dc <= 1; ++dc) {
      if (!dr && !dc) continue;
      const int c = col + dc, rr = row + dr;
      if (c < 0 || rr < 0 || c >= D.width_px || rr >= D.height_px) continue;
      const float zk = D.at(c, rr);
      n += zk > 0 && std::abs(zk - z) <= (dr && dc ? 2.0f * lim : lim);
    }
  return n < min_neighbours;
}

void peripheryWeights(const Intrinsics& K, int W, int H, double periphery_px, std::vector<float>& weight) {
  weight.resize(static_cast<std::size_t>(W) * H);
  parallelRows(H, [&](int row) {
    for (int col = 0; col < W; ++col) {
      const double r = std::hypot(col - K.cx, row - K.cy) / periphery_px;
      const double g = 1.0 + std::pow(r, 10.0);
      weight[static_cast<std::size_t>(row) * W + col] = static_cast<float>(1.0 / (g * g));
    }
  });
}

}  // namespace

CleanStats cleanInput(const DepthImage& D, const Intrinsics& K, const SigmaModel& sigma, const CleanParams& p,
                      DepthImage& out, std::vector<float>* weight) {
  const int W = D.width_px, H = D.height_px;
  CleanStats st;
  // Image-sized buffers reused from frame to frame (a fresh one costs a page fault per page).
  thread_local std::vector<std::uint8_t> sides_scratch, edge_scratch, near_scratch, why_scratch;
  std::vector<std::uint8_t>& sides = sides_scratch;
  detail::depthEdgesInto(D, K, sigma, p, sides);
  const EdgeAllowance allow = allowanceOf(K, sigma, p);
  // The pixels dropped as the edge itself: the far side of every jump (a mixed pixel is farther than
  // the surface in front of it), or both sides. Then those within erode_px of them, on their surface
  // (far side), or all of them.
  const std::uint8_t drop_sides = p.erode_both_sides ? (detail::kNearSide | detail::kFarSide) : detail::kFarSide;
  std::vector<std::uint8_t>& edge = edge_scratch;
  edge.resize(D.size());
  for (std::size_t i = 0; i < D.size(); ++i) edge[i] = (sides[i] & drop_sides) != 0;
  std::vector<std::uint8_t>& near_edge = near_scratch;
  dilateInto(edge, W, H, p.erode_px, near_edge);
  if (!p.erode_both_sides && p.erode_px > 0) keepNearSide(D, edge, p, allow, near_edge);
  const DepthImage smoothed = p.bilateral_px > 0 ? detail::bilateral(D, p.bilateral_px) : DepthImage();
  const GrazingTest graze(p.bilateral_px > 0 ? smoothed : D, K, p);
  const bool angle_test = p.max_angle_deg < 90.0;
  out.width_px = W;
  out.height_px = H;
  out.depth_m.assign(D.size(), kInvalidDepth);
  // Why each pixel goes: 1 edge, 2 eroded, 3 isolated, 4 grazing (the first that applies).
  std::vector<std::uint8_t>& why = why_scratch;
  why.assign(D.size(), 0);
  parallelRows(H, [&](int row) {
    for (int col = 0; col < W; ++col) {
      const std::size_t i = static_cast<std::size_t>(row) * W + col;
      const float z = D.depth_m[i];
      if (!(z > 0)) continue;
      why[i] = edge[i] ? 1
               : near_edge[i] ? 2
               : p.min_neighbours > 0 && isolated(D, col, row, z, allow(z), p.min_neighbours) ? 3
               : angle_test && graze.grazing(col, row, z, allow(z)) ? 4
                                                                    : 0;
      if (why[i] == 0) out.depth_m[i] = z;
    }
  });
  for (std::size_t i = 0; i < why.size(); ++i) {
    switch (why[i]) {
      case 1: ++st.edge_px; break;
      case 2: ++st.eroded_px; break;
      case 3: ++st.isolated_px; break;
      case 4: ++st.grazing_px; break;
      default: st.kept_px += out.depth_m[i] > 0; break;
    }
  }
  if (weight && p.periphery_px > 0) peripheryWeights(K, W, H, p.periphery_px, *weight);
  return st;
}

}  // namespace mabdi
