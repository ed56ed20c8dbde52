// The axial noise sigma(z) of a recording, from its pixels' scatter about local planes.
//
// A planar patch has an inverse depth linear in the pixel coordinates, so each w x w window is
// fitted as 1/z = a + b du + c dv (least squares on a symmetric grid: closed form) and its pixels'
// residuals z - 1/(a + b du + c dv) are the axial noise plus whatever the patch is not planar by.
// Windows with a pixel missing are skipped; windows whose robust scatter exceeds
// edge_window_factor times the median of their depth bin (an edge, a mixed pixel, a curve) are
// left out; the rest pool their residuals per depth bin, and a bin's sigma is 1.4826 times their
// median absolute value, corrected for the three fitted parameters (sqrt(n / (n - 3))).
#include <algorithm>
#include <cmath>
#include <limits>

#include "calib/calibration.hpp"

namespace mabdi {
namespace detail {

double robustSigma(std::vector<double> v) {
  if (v.empty()) return 0.0;
  for (double& x : v) x = std::abs(x);
  auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return 1.4826 * *mid;
}

std::vector<PlaneWindow> planeWindows(const DepthImage& depth, const Intrinsics& K, const CalibrationParams& p) {
  std::vector<PlaneWindow> out;
  const int h = p.window_px / 2, n = (2 * h + 1) * (2 * h + 1);
  double suu = 0;
  for (int d = -h; d <= h; ++d) suu += d * d;
  suu *= (2 * h + 1);  // sum over the window of du^2 (= of dv^2)
  std::vector<float> w(static_cast<std::size_t>(n)), r(static_cast<std::size_t>(n));
  std::vector<float> absr(static_cast<std::size_t>(n));
  for (int cv = h; cv + h < depth.height_px; cv += p.window_stride_px)
    for (int cu = h; cu + h < depth.width_px; cu += p.window_stride_px) {
      bool ok = true;
      double sw = 0, swu = 0, swv = 0;
      int i = 0;
      for (int dv = -h; dv <= h && ok; ++dv)
        for (int du = -h; du <= h; ++du, ++i) {
          const float z = depth.at(cu + du, cv + dv);
          if (!isValidDepth(z)) {
            ok = false;
            break;
          }
          w[static_cast<std::size_t>(i)] = 1.0f / z;
          sw += w[static_cast<std::size_t>(i)];
          swu += du * static_cast<double>(w[static_cast<std::size_t>(i)]);
          swv += dv * static_cast<double>(w[static_cast<std::size_t>(i)]);
        }
      if (!ok) continue;
      const double a = sw / n, b = swu / suu, c = swv / suu;
      if (!(a > 0)) continue;
      i = 0;
      PlaneWindow win;
      win.residuals_m.resize(static_cast<std::size_t>(n));
      for (int dv = -h; dv <= h; ++dv)
        for (int du = -h; du <= h; ++du, ++i) {
          const double fit = a + b * du + c * dv;
          const float z = depth.at(cu + du, cv + dv);
          const float res = fit > 0 ? static_cast<float>(z - 1.0 / fit) : std::numeric_limits<float>::max();
          win.residuals_m[static_cast<std::size_t>(i)] = res;
          absr[static_cast<std::size_t>(i)] = std::abs(res);
        }
      auto mid = absr.begin() + n / 2;
      std::nth_element(absr.begin(), mid, absr.end());
      win.sigma_m = static_cast<float>(1.4826 * *mid);
      win.z_m = static_cast<float>(1.0 / a);
      // The plane in normalised coordinates x = (u - cx) / fx: 1/z = a' + b' x + c' y, whose
      // normal is (b', c', a'); the angle to the centre's ray.
      const double x0 = (cu - K.cx) / K.fx, y0 = (cv - K.cy) / K.fy;
      const double bp = b * K.fx, cp = c * K.fy, ap = a - bp * x0 - cp * y0;
      const Vec3d nrm(bp, cp, ap), ray(x0, y0, 1.0);
      const double cosv = std::abs(nrm.dot(ray)) / (nrm.norm() * ray.norm());
      win.theta_rad = static_cast<float>(std::acos(std::clamp(cosv, 0.0, 1.0)));
      // dz/du = -z^2 dw/du.
      const double z2 = win.z_m * static_cast<double>(win.z_m);
      win.grad2_m2 = static_cast<float>(z2 * z2 * (b * b + c * c));
      out.push_back(std::move(win));
    }
  return out;
}

void fitSigmaCurve(NoiseEstimate& e) {
  e.c0_m = e.c2_per_m = e.z0_m = 0;
  e.fit_rms_rel = 0;
  if (e.bins.empty()) return;
  // Weights: every bin alike, in relative terms (a bin of a few hundred windows already measures
  // its sigma to a few per cent; what differs between bins is how well the curve fits them, which
  // the model must do over the whole range).
  std::vector<double> wt;
  for (const auto& b : e.bins) wt.push_back(1.0 / (b.sigma_m * b.sigma_m));
  const double zmin = e.bins.front().z_m;
  double best_sse = std::numeric_limits<double>::max();
  auto solve = [&](double z0, double& c0, double& c2) {
    double s00 = 0, s01 = 0, s11 = 0, t0 = 0, t1 = 0;
    for (std::size_t i = 0; i < e.bins.size(); ++i) {
      const double x = (e.bins[i].z_m - z0) * (e.bins[i].z_m - z0), y = e.bins[i].sigma_m;
      s00 += wt[i];
      s01 += wt[i] * x;
      s11 += wt[i] * x * x;
      t0 += wt[i] * y;
      t1 += wt[i] * x * y;
    }
    const double det = s00 * s11 - s01 * s01;
    c0 = c2 = -1;
    if (e.bins.size() >= 2 && det > 1e-12 * s00 * s11) {
      c0 = (s11 * t0 - s01 * t1) / det;
      c2 = (s00 * t1 - s01 * t0) / det;
    }
    if (c0 < 0 || c2 < 0) {  // the boundary: c0 = 0 or c2 = 0, whichever fits better
      const double c2_only = s11 > 0 ? std::max(0.0, t1 / s11) : 0.0, c0_only = t0 / s00;
      double sse_a = 0, sse_b = 0;
      for (std::size_t i = 0; i < e.bins.size(); ++i) {
        const double x = (e.bins[i].z_m - z0) * (e.bins[i].z_m - z0), y = e.bins[i].sigma_m;
        sse_a += wt[i] * (c2_only * x - y) * (c2_only * x - y);
        sse_b += wt[i] * (c0_only - y) * (c0_only - y);
      }
      if (sse_a < sse_b) c0 = 0, c2 = c2_only;
      else c0 = c0_only, c2 = 0;
    }
    double sse = 0;
    for (std::size_t i = 0; i < e.bins.size(); ++i) {
      const double x = (e.bins[i].z_m - z0) * (e.bins[i].z_m - z0);
      sse += wt[i] * (c0 + c2 * x - e.bins[i].sigma_m) * (c0 + c2 * x - e.bins[i].sigma_m);
    }
    return sse;
  };
  // z0 = 0 (the disparity law: sigma grows as z^2 from the sensor) unless a z0 in (0, the nearest
  // bin] fits the bins clearly better (a fifth less weighted error): the range a recording covers
  // rarely tells a shifted parabola from a floor plus z^2.
  double sse0 = 0;
  {
    double c0, c2;
    sse0 = solve(0.0, c0, c2);
    e.c0_m = c0, e.c2_per_m = c2, e.z0_m = 0;
  }
  best_sse = sse0;
  double bc0 = e.c0_m, bc2 = e.c2_per_m, bz0 = 0;
  for (double z0 = 0.02; z0 <= zmin + 1e-9; z0 += 0.02) {
    double c0, c2;
    const double sse = solve(z0, c0, c2);
    if (sse < best_sse - 1e-15) best_sse = sse, bc0 = c0, bc2 = c2, bz0 = z0;
  }
  if (best_sse < 0.8 * sse0) e.c0_m = bc0, e.c2_per_m = bc2, e.z0_m = bz0;
  if (e.c2_per_m == 0) e.z0_m = 0;
  double s = 0;
  for (const auto& b : e.bins) s += std::pow((e.at(b.z_m) - b.sigma_m) / b.sigma_m, 2);
  e.fit_rms_rel = std::sqrt(s / static_cast<double>(e.bins.size()));
}

namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

// The angle bins of the angle check: 0-30, 30-45, 45-60, 60-75 degrees.
int angleBin(double theta_rad) {
  const double d = theta_rad / kDeg;
  return d < 30 ? 0 : d < 45 ? 1 : d < 60 ? 2 : d < 75 ? 3 : -1;
}

}  // namespace

namespace {

// The windows of every frame by depth bin: those up to max_angle_deg (the axial fit's), and the
// steeper ones (the angle check's).
struct Pool {
  std::vector<float> sigmas;
  std::vector<const PlaneWindow*> windows;
};
struct Pools {
  std::vector<std::vector<PlaneWindow>> all;  // owns the windows
  std::vector<Pool> flat, steep;
  std::vector<double> median;  // each flat bin's median scatter (0: too few windows)
};

void poolWindows(const std::vector<const DepthImage*>& frames, const Intrinsics& K, const CalibrationParams& p, Pools& out) {
  const int nbins = static_cast<int>(std::ceil(std::max(K.max_depth_m, 1.0) / p.bin_m)) + 1;
  out.all.reserve(frames.size());
  for (const DepthImage* d : frames) out.all.push_back(planeWindows(*d, K, p));
  out.flat.assign(static_cast<std::size_t>(nbins), {});
  out.steep.assign(static_cast<std::size_t>(nbins), {});
  out.median.assign(static_cast<std::size_t>(nbins), 0.0);
  for (const auto& ws : out.all)
    for (const auto& w : ws) {
      const int b = static_cast<int>(w.z_m / p.bin_m);
      if (b < 0 || b >= nbins) continue;
      Pool& pool = w.theta_rad <= p.max_angle_deg * kDeg ? out.flat[static_cast<std::size_t>(b)] : out.steep[static_cast<std::size_t>(b)];
      pool.sigmas.push_back(w.sigma_m);
      pool.windows.push_back(&w);
    }
}

// One bin: its windows kept (not edges or curves), split at their median gradient; each half's
// pooled residuals' robust variance and mean squared gradient; and the bin's own lateral^2.
struct Half {
  double var = 0, grad2 = 0;
  std::size_t n = 0;
};
struct BinFit {
  double z = 0;
  int windows = 0;
  Half lo, hi;
  double lateral2 = -1;  // px^2; < 0: none
};

bool fitBin(const Pool& pool, const CalibrationParams& p, double& median, BinFit& bf) {
  if (static_cast<int>(pool.windows.size()) < p.min_bin_windows) return false;
  std::vector<float> s = pool.sigmas;
  std::nth_element(s.begin(), s.begin() + static_cast<std::ptrdiff_t>(s.size() / 2), s.end());
  median = s[s.size() / 2];
  std::vector<const PlaneWindow*> kept;
  for (const PlaneWindow* w : pool.windows)
    if (w->sigma_m <= p.edge_window_factor * median) kept.push_back(w);
  if (static_cast<int>(kept.size()) < p.min_bin_windows) return false;
  std::sort(kept.begin(), kept.end(), [](const PlaneWindow* a, const PlaneWindow* c) { return a->grad2_m2 < c->grad2_m2; });
  const int n_win = p.window_px * p.window_px;
  const double dof = std::sqrt(static_cast<double>(n_win) / (n_win - 3));
  double zsum = 0;
  for (const PlaneWindow* w : kept) zsum += w->z_m;
  bf.z = zsum / static_cast<double>(kept.size());
  bf.windows = static_cast<int>(kept.size());
  for (int h = 0; h < 2; ++h) {
    const std::size_t lo = h == 0 ? 0 : kept.size() / 2, hi = h == 0 ? kept.size() / 2 : kept.size();
    std::vector<double> res;
    double g = 0;
    for (std::size_t i = lo; i < hi; ++i) {
      for (float r : kept[i]->residuals_m) res.push_back(r);
      g += kept[i]->grad2_m2;
    }
    Half& half = h == 0 ? bf.lo : bf.hi;
    const double sig = robustSigma(res) * dof;
    half.var = sig * sig;
    half.grad2 = hi > lo ? g / static_cast<double>(hi - lo) : 0.0;
    half.n = res.size();
  }
  // The bin's lateral^2: the windows' own variances against (z / z_bin)^4 (the axial's growth over
  // the bin: windows deeper in it are noisier and steeper alike) and their gradient's square, least
  // squares without an intercept; where the gradients differ enough to tell.
  if (bf.hi.grad2 > 1.5 * bf.lo.grad2 && bf.hi.grad2 > 0) {
    double s11 = 0, s12 = 0, s22 = 0, t1 = 0, t2 = 0;
    for (const PlaneWindow* w : kept) {
      const double x1 = std::pow(w->z_m / bf.z, 4), x2 = w->grad2_m2, y = static_cast<double>(w->sigma_m) * w->sigma_m;
      s11 += x1 * x1, s12 += x1 * x2, s22 += x2 * x2, t1 += x1 * y, t2 += x2 * y;
    }
    const double det = s11 * s22 - s12 * s12;
    if (det > 1e-12 * s11 * s22) bf.lateral2 = (s11 * t2 - s12 * t1) / det;
  }
  return true;
}

// The angle check: each window's sigma over what the model and the lateral error expect of it, by
// view angle, as a ratio to the 0-30 degree bin's; supported when the 60-75 degree bin exceeds it
// by a third (with enough windows in both).
void angleCheck(const Pools& pools, const CalibrationParams& p, NoiseEstimate& e) {
  std::vector<double> sum(4, 0.0);
  std::vector<int> n(4, 0);
  const double L2 = e.lateral_px * e.lateral_px;
  for (std::size_t b = 0; b < pools.flat.size(); ++b) {
    const double med = pools.median[b];
    if (med <= 0) continue;
    for (const Pool* pool : {&pools.flat[b], &pools.steep[b]})
      for (const PlaneWindow* w : pool->windows) {
        const int a = angleBin(w->theta_rad);
        if (a < 0 || w->sigma_m > 2 * p.edge_window_factor * med) continue;
        const double expect = std::sqrt(std::pow(e.at(w->z_m), 2) + L2 * w->grad2_m2);
        sum[static_cast<std::size_t>(a)] += w->sigma_m / std::max(1e-6, expect);
        ++n[static_cast<std::size_t>(a)];
      }
  }
  const double base = n[0] ? sum[0] / n[0] : 0.0;
  for (int a = 0; a < 4; ++a) {
    const double r = n[static_cast<std::size_t>(a)] ? sum[static_cast<std::size_t>(a)] / n[static_cast<std::size_t>(a)] : 0.0;
    e.angle_ratio.push_back(base > 0 ? r / base : 0.0);
    e.angle_windows.push_back(n[static_cast<std::size_t>(a)]);
  }
  e.angle_term_supported = n[3] >= p.min_bin_windows && n[0] >= p.min_bin_windows && e.angle_ratio[3] > 1.33;
}

}  // namespace

NoiseEstimate estimateNoise(const std::vector<const DepthImage*>& frames, const Intrinsics& K, const CalibrationParams& p) {
  NoiseEstimate e;
  Pools pools;
  poolWindows(frames, K, p, pools);
  std::vector<BinFit> fits;
  for (std::size_t b = 0; b < pools.flat.size(); ++b) {
    BinFit bf;
    if (fitBin(pools.flat[b], p, pools.median[b], bf)) fits.push_back(bf);
  }
  // The lateral error: the bins' median estimate, at least 0.
  std::vector<double> lat;
  for (const auto& bf : fits)
    if (bf.lateral2 > -0.5) lat.push_back(bf.lateral2);
  double L = 0;
  if (!lat.empty()) {
    std::nth_element(lat.begin(), lat.begin() + static_cast<std::ptrdiff_t>(lat.size() / 2), lat.end());
    L = std::max(0.0, lat[lat.size() / 2]);
  }
  e.lateral_px = std::sqrt(L);
  for (const auto& bf : fits) {
    // The axial variance: the flatter half's, less its lateral share.
    const double var = bf.lo.var - L * bf.lo.grad2;
    if (!(var > 0)) continue;  // a noise-free recording: no scatter to measure
    NoiseBin nb;
    nb.z_m = bf.z;
    nb.sigma_m = nb.measured_m = std::sqrt(var);
    nb.windows = bf.windows;
    nb.residuals = bf.lo.n + bf.hi.n;
    e.bins.push_back(nb);
    e.windows += bf.windows;
  }
  if (!e.bins.empty()) {
    e.z_min_m = (std::floor(e.bins.front().z_m / p.bin_m)) * p.bin_m;
    e.z_max_m = (std::floor(e.bins.back().z_m / p.bin_m) + 1) * p.bin_m;
  }
  fitSigmaCurve(e);
  if (e.valid()) angleCheck(pools, p, e);
  return e;
}

}  // namespace detail
}  // namespace mabdi
