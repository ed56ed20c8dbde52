// The discrete steps of a recording's depths. A structured-light sensor measures a disparity in
// subpixel steps, so its depths z = C / d take values a constant step apart in inverse depth
// (1/C), farther apart in depth as z^2 / C; a time-of-flight sensor or a simulation's Gaussian
// noise fills every value the file can hold (its step 1 / depth_scale). Per depth bin of 0.5 m,
// the values present (each seen at least a few times) give the median step between neighbours;
// the steps are a structured light's when, in two or more bins, they span several file units and
// agree in inverse depth within 25%.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>

#include "calib/calibration.hpp"

namespace mabdi {
namespace detail {

QuantisationEstimate estimateQuantisation(const std::vector<const DepthImage*>& frames, double depth_scale) {
  QuantisationEstimate q;
  q.png_step_m = 1.0 / depth_scale;
  std::vector<std::uint32_t> count(65536, 0);
  std::size_t total = 0, invalid = 0;
  for (const DepthImage* d : frames) {
    total += d->size();
    for (float z : d->depth_m) {
      if (!isValidDepth(z)) {
        ++invalid;
        continue;
      }
      const double v = std::round(z * depth_scale);
      if (v >= 1 && v < 65536) ++count[static_cast<std::size_t>(v)];
    }
  }
  q.invalid_share = total ? static_cast<double>(invalid) / static_cast<double>(total) : 0.0;
  // The smallest step between values present (the file's own resolution: 1 for a simulation's
  // PNG, 5 for a Kinect's millimetres at 5000 units per metre).
  std::vector<int> present;
  for (int v = 1; v < 65536; ++v)
    if (count[static_cast<std::size_t>(v)] >= 3) present.push_back(v);
  if (present.size() < 2) return q;
  std::vector<int> gaps;
  for (std::size_t i = 1; i < present.size(); ++i) gaps.push_back(present[i] - present[i - 1]);
  {
    std::vector<int> g = gaps;
    std::nth_element(g.begin(), g.begin() + static_cast<std::ptrdiff_t>(g.size() / 10), g.end());
    q.value_step_units = g[g.size() / 10];  // the 10th percentile: the resolution, not the sparse ends
  }
  // Per 0.5 m bin: the median gap between values present, in depth and in inverse depth.
  std::vector<double> inv_steps;
  for (double z0 = 0.5; z0 < 10.0; z0 += 0.5) {
    const int lo = static_cast<int>(z0 * depth_scale), hi = static_cast<int>(std::min(65535.0, (z0 + 0.5) * depth_scale));
    std::size_t n = 0;
    std::vector<int> vals;
    for (int v = std::max(lo, 1); v < hi; ++v) {
      n += count[static_cast<std::size_t>(v)];
      if (count[static_cast<std::size_t>(v)] >= 3) vals.push_back(v);
    }
    if (n < 2000 || vals.size() < 8) continue;
    std::vector<double> dz, dinv;
    for (std::size_t i = 1; i < vals.size(); ++i) {
      dz.push_back(vals[i] - vals[i - 1]);
      dinv.push_back(depth_scale * (1.0 / vals[i - 1] - 1.0 / vals[i]));
    }
    std::nth_element(dz.begin(), dz.begin() + static_cast<std::ptrdiff_t>(dz.size() / 2), dz.end());
    std::nth_element(dinv.begin(), dinv.begin() + static_cast<std::ptrdiff_t>(dinv.size() / 2), dinv.end());
    const double gap_units = dz[dz.size() / 2];
    q.gap_by_depth.emplace_back(z0 + 0.25, gap_units / depth_scale);
    // Steps of several file units (beyond the file's own resolution) are the sensor's.
    if (gap_units >= 2.5 * std::max(1.0, q.value_step_units)) inv_steps.push_back(dinv[dinv.size() / 2]);
  }
  if (inv_steps.size() >= 2) {
    std::vector<double> s = inv_steps;
    std::sort(s.begin(), s.end());
    const double med = s[s.size() / 2];
    std::size_t agree = 0;
    for (double x : s) agree += std::abs(x - med) <= 0.25 * med;
    if (agree >= 2 && agree * 2 >= s.size()) {
      q.detected = true;
      q.inverse_step_per_m = med;
    }
  }
  return q;
}

void applyQuantisationFloor(NoiseEstimate& e, const QuantisationEstimate& q) {
  if (!q.detected || e.bins.empty()) return;
  bool raised = false;
  for (auto& b : e.bins) {
    const double floor = q.stepAt(b.z_m) / std::sqrt(12.0);
    if (b.sigma_m < floor) b.sigma_m = floor, raised = true;
  }
  if (raised) fitSigmaCurve(e);
}

}  // namespace detail
}  // namespace mabdi
