// The clock offset between a recording's depth and its poses. A depth frame stamped t was taken
// when the camera was at the pose of time t + offset; with the wrong offset, two frames are moved
// into each other by poses of the wrong instants, and they disagree wherever the camera's motion
// changed between them (a constant velocity and turn rate shifts both poses alike, and hides the
// offset). The agreement (the share of frame i's pixels within tau of frame j's depth) is measured
// for offsets every clock_step_ms over +-clock_range_ms on pairs 0.07, 0.17 and 0.33 s apart, then
// every millisecond around the best, where a smooth score's peak is refined by a parabola. The peak is clear when it
// lies inside the range and rises above both ends of the curve by min_peak_prominence.
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "calib/calibration.hpp"

namespace mabdi {
namespace detail {

double medianSpacing(const std::vector<StampedPose>& track) {
  std::vector<double> d;
  for (std::size_t i = 1; i < track.size(); ++i) d.push_back(track[i].timestamp_s - track[i - 1].timestamp_s);
  if (d.empty()) return 0.0;
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
  return d[d.size() / 2];
}

bool smoothedPose(const std::vector<StampedPose>& track, double t, double sigma_s, double max_gap_s, Isometry3d& T) {
  if (!(sigma_s > 0)) return interpolatePose(track, t, max_gap_s, T);
  Isometry3d lin;
  if (!interpolatePose(track, t, max_gap_s, lin)) return false;  // inside the track, no wide gap
  auto lo = std::lower_bound(track.begin(), track.end(), t - 3 * sigma_s, [](const StampedPose& p, double v) { return p.timestamp_s < v; });
  auto hi = std::upper_bound(track.begin(), track.end(), t + 3 * sigma_s, [](double v, const StampedPose& p) { return v < p.timestamp_s; });
  const Eigen::Matrix3d R0 = lin.linear();
  double s0 = 0, s1 = 0, s2 = 0;
  Vec3d p0 = Vec3d::Zero(), p1 = Vec3d::Zero(), r0 = Vec3d::Zero(), r1 = Vec3d::Zero();
  for (auto it = lo; it != hi; ++it) {
    const double dt = it->timestamp_s - t, w = std::exp(-0.5 * dt * dt / (sigma_s * sigma_s));
    const Eigen::AngleAxisd aa(R0.transpose() * it->T_W_C.linear());
    const Vec3d r = aa.axis() * aa.angle();
    s0 += w, s1 += w * dt, s2 += w * dt * dt;
    p0 += w * it->T_W_C.translation(), p1 += w * dt * it->T_W_C.translation();
    r0 += w * r, r1 += w * dt * r;
  }
  const double det = s0 * s2 - s1 * s1;
  if (!(s0 > 0) || !(det > 1e-12 * s0 * s2)) {
    T = lin;
    return true;
  }
  // The local line's value at t (dt = 0): (s2 sum w x - s1 sum w dt x) / det.
  const Vec3d p = (s2 * p0 - s1 * p1) / det, r = (s2 * r0 - s1 * r1) / det;
  T = Isometry3d::Identity();
  T.translation() = p;
  T.linear() = R0 * (r.norm() > 0 ? Eigen::AngleAxisd(r.norm(), r.normalized()).toRotationMatrix() : Eigen::Matrix3d::Identity());
  return true;
}

}  // namespace detail

namespace {

// Frame pairs (indices into the frames) about `gap_s` apart, at most `max_pairs` of them, evenly
// over the recording, whose poses exist at every offset of the search.
std::vector<std::pair<int, int>> clockPairs(const FramePairs& fp, double gap_s, int max_pairs, double range_s, double max_pose_gap_s) {
  const auto& f = *fp.frames;
  std::vector<std::pair<int, int>> all;
  for (std::size_t a = 0; a < f.size(); ++a) {
    int best = -1;
    double best_err = 0.5 * gap_s;
    for (std::size_t b = a + 1; b < f.size(); ++b) {
      const double err = std::abs(f[b].timestamp_s - f[a].timestamp_s - gap_s);
      if (err < best_err) best_err = err, best = static_cast<int>(b);
      if (f[b].timestamp_s - f[a].timestamp_s > 1.5 * gap_s) break;
    }
    if (best < 0) continue;
    Isometry3d T;
    bool ok = true;
    for (int k : {static_cast<int>(a), best})
      for (double s : {-range_s, range_s, 0.0})
        ok = ok && interpolatePose(*fp.track, f[static_cast<std::size_t>(k)].timestamp_s + s, max_pose_gap_s, T);
    if (ok) all.emplace_back(static_cast<int>(a), best);
  }
  if (static_cast<int>(all.size()) <= max_pairs) return all;
  std::vector<std::pair<int, int>> out;
  for (int i = 0; i < max_pairs; ++i) out.push_back(all[static_cast<std::size_t>(i) * all.size() / static_cast<std::size_t>(max_pairs)]);
  return out;
}

}  // namespace

namespace {

// Per offset: the share of pixels within tau (the agreement the report shows) and a smooth score,
// 1 - mean e^2 / (e^2 + tau^2), whose peak the millisecond search refines (a share within tau moves
// in steps as pixels cross it). The poses at shifted times from a local line through the track (a
// Gaussian kernel one row spacing wide), not by interpolation between two rows: interpolating
// averages two rows' errors between the rows and none at a row, so white pose error would pull the
// peak between rows.
double agreementAt(const FramePairs& fp, const std::vector<std::pair<int, int>>& pairs, double kernel_s, double offset_ms,
                   const CalibrationParams& p, double* smooth) {
  const auto& f = *fp.frames;
  std::vector<std::size_t> within(pairs.size(), 0), total(pairs.size(), 0);
  std::vector<double> loss(pairs.size(), 0.0);
  const double tau2 = p.agreement_tau_m * p.agreement_tau_m;
  tbb::parallel_for(std::size_t(0), pairs.size(), [&](std::size_t k) {
    const auto [a, b] = pairs[k];
    Isometry3d Ta, Tb;
    if (!detail::smoothedPose(*fp.track, f[static_cast<std::size_t>(a)].timestamp_s + offset_ms / 1000.0, kernel_s, p.max_pose_gap_s, Ta) ||
        !detail::smoothedPose(*fp.track, f[static_cast<std::size_t>(b)].timestamp_s + offset_ms / 1000.0, kernel_s, p.max_pose_gap_s, Tb))
      return;
    std::vector<detail::PairSample> s;
    detail::pairSamples(f[static_cast<std::size_t>(a)].depth, Ta, f[static_cast<std::size_t>(b)].depth, Tb, fp.K,
                        std::max(p.pair_stride_px, 8), false, s);
    total[k] = s.size();
    for (const auto& x : s) {
      within[k] += std::abs(x.e_z_m) <= p.agreement_tau_m;
      const double e2 = static_cast<double>(x.e_z_m) * x.e_z_m;
      loss[k] += e2 / (e2 + tau2);
    }
  });
  std::size_t w = 0, t = 0;
  double l = 0;
  for (std::size_t k = 0; k < pairs.size(); ++k) w += within[k], t += total[k], l += loss[k];
  if (smooth) *smooth = t ? 1.0 - l / static_cast<double>(t) : 0.0;
  return t ? static_cast<double>(w) / static_cast<double>(t) : 0.0;
}

// The curve's figures: the agreement at 0 and at the peak, the peak over both ends of the coarse
// curve, the width at half the height over its lowest point, and whether the peak is clear.
void describePeak(const std::vector<std::pair<double, double>>& coarse, const CalibrationParams& p, ClockEstimate& c) {
  const auto& fine = c.curve;
  std::size_t bi = 0;
  for (std::size_t i = 0; i < fine.size(); ++i)
    if (fine[i].second > fine[bi].second) bi = i;
  c.peak_agreement = fine[bi].second;
  for (const auto& [ms, a] : fine)
    if (std::abs(ms) < 1e-9) c.agreement_at_zero = a;
  const double ends = std::max(coarse.front().second, coarse.back().second);
  double lowest = std::numeric_limits<double>::max();
  for (const auto& x : coarse) lowest = std::min(lowest, x.second);
  c.prominence = c.peak_agreement - ends;
  const double half = c.peak_agreement - 0.5 * (c.peak_agreement - lowest);
  double lo = fine.front().first, hi = fine.back().first;
  for (std::size_t i = bi; i-- > 0;)
    if (fine[i].second < half) {
      lo = fine[i].first;
      break;
    }
  for (std::size_t i = bi; i < fine.size(); ++i)
    if (fine[i].second < half) {
      hi = fine[i].first;
      break;
    }
  c.width_ms = hi - lo;
  c.clear_peak = std::abs(c.peak_ms) < p.clock_range_ms - p.clock_step_ms + 1e-9 && c.prominence >= p.min_peak_prominence;
}

}  // namespace

ClockEstimate estimateClockOffset(const FramePairs& fp, const NoiseEstimate& /*noise*/, const CalibrationParams& p) {
  ClockEstimate c;
  const double range_s = p.clock_range_ms / 1000.0;
  std::vector<std::pair<int, int>> pairs;
  for (double g : p.clock_gaps_s) {
    const auto some = clockPairs(fp, g, 16, range_s, p.max_pose_gap_s);
    pairs.insert(pairs.end(), some.begin(), some.end());
  }
  c.pairs = static_cast<int>(pairs.size());
  if (pairs.empty()) return c;
  const double kernel_s = detail::medianSpacing(*fp.track);
  std::vector<std::pair<double, double>> curve;
  for (double ms = -p.clock_range_ms; ms <= p.clock_range_ms + 1e-9; ms += p.clock_step_ms)
    curve.emplace_back(ms, agreementAt(fp, pairs, kernel_s, ms, p, nullptr));
  const double coarse = std::max_element(curve.begin(), curve.end(), [](const auto& x, const auto& y) { return x.second < y.second; })->first;
  std::vector<std::pair<double, double>> fine, score;
  for (double ms = coarse - p.clock_step_ms + 1; ms <= coarse + p.clock_step_ms - 1 + 1e-9; ms += 1.0)
    if (std::abs(ms) <= p.clock_range_ms + 1e-9) {
      double sm = 0;
      fine.emplace_back(ms, agreementAt(fp, pairs, kernel_s, ms, p, &sm));
      score.emplace_back(ms, sm);
    }
  std::size_t si = 0;
  for (std::size_t i = 0; i < score.size(); ++i)
    if (score[i].second > score[si].second) si = i;
  c.peak_ms = score[si].first;
  if (si > 0 && si + 1 < score.size()) {
    // A parabola through the best millisecond of the smooth score and its neighbours.
    const double y0 = score[si - 1].second, y1 = score[si].second, y2 = score[si + 1].second;
    const double den = y0 - 2 * y1 + y2;
    if (den < 0) c.peak_ms += std::clamp(0.5 * (y0 - y2) / den, -0.5, 0.5);
  }
  fine.insert(fine.end(), curve.begin(), curve.end());
  std::sort(fine.begin(), fine.end());
  fine.erase(std::unique(fine.begin(), fine.end(), [](const auto& x, const auto& y) { return std::abs(x.first - y.first) < 1e-9; }),
             fine.end());
  c.curve = fine;
  describePeak(curve, p, c);
  return c;
}

}  // namespace mabdi
