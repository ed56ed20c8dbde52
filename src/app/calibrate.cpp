// `mabdi-bench calibrate DATASET`: the recording's own sensor (calib/calibration.hpp).
#include <cstdio>
#include <iostream>

#include "app/commands.hpp"
#include "calib/calibration.hpp"

namespace mabdi {

int printCalibration(const std::string& dataset, const std::string& camera, bool as_json, bool no_cache) {
  bool cached = false;
  const SensorCalibration c = calibrateDataset(dataset, camera, {}, !no_cache, &cached);
  if (as_json) {
    std::cout << c.toJson().dump() << "\n";
    return 0;
  }
  const SigmaModel m = c.model();
  std::printf("calibration of %s (%d frames, %.2f s%s)\n", dataset.c_str(), c.frames_used, c.seconds, cached ? ", cached" : "");
  std::printf("  noise:    sigma(z) = %.5f + %.5f (z - %.2f)^2 m over %.2f-%.2f m (%d windows, fit residual %.1f%%)\n", m.c0_m,
              m.c2_per_m, m.z0_m, c.noise.z_min_m, c.noise.z_max_m, c.noise.windows, 100 * c.noise.fit_rms_rel);
  std::printf("            sigma at 1 / 2 / 3 m: %.2f / %.2f / %.2f mm; lateral %.2f px (with it, at 45 degrees: %.2f / %.2f / %.2f mm)\n",
              m.axialOnly(1) * 1000, m.axialOnly(2) * 1000, m.axialOnly(3) * 1000, c.noise.lateral_px, m.axial(1) * 1000,
              m.axial(2) * 1000, m.axial(3) * 1000);
  std::printf("  steps:    %s; invalid pixels %.1f%%\n",
              c.quantisation.detected ? ("disparity steps: " + std::to_string(c.quantisation.stepAt(2) * 1000) + " mm at 2 m").c_str()
                                      : "no disparity steps (the file's own)",
              100 * c.quantisation.invalid_share);
  std::printf("  poses:    white %.2f mm, %.3f deg; walk steps %.2f mm, %.3f deg (%d pairs one frame apart)\n", c.pose.t_m * 1000,
              c.pose.rot_rad * 180 / SigmaModel::kPi, c.pose.walk_t_m * 1000, c.pose.walk_rot_rad * 180 / SigmaModel::kPi, c.pose.pairs);
  std::printf("            timing %.1f / %.1f ms (move / turn); per motion %.4f m/m, %.4f rad/rad, %.4f m/rad\n", c.pose.time_t_s * 1000,
              c.pose.time_rot_s * 1000, c.pose.t_per_move, c.pose.rot_per_turn, c.pose.t_per_turn);
  std::printf("            against the map (frames up to %d apart, %.2f s): %.2f mm, %.3f deg, %.1f ms\n", c.pose.turnover_frames,
              c.pose.turnover_s, m.pose_t_m * 1000, m.pose_rot_rad * 180 / SigmaModel::kPi, m.pose_time_s * 1000);
  if (c.clock.clear_peak)
    std::printf("  clock:    %+.1f ms (agreement within 1 cm %.3f, %.3f at 0; peak %.3f over the ends)\n", c.clock.peak_ms,
                c.clock.peak_agreement, c.clock.agreement_at_zero, c.clock.prominence);
  else
    std::printf("  clock:    no clear peak (best %+.1f ms, %.3f over the ends; %d pairs): no offset applied\n", c.clock.peak_ms,
                c.clock.prominence, c.clock.pairs);
  return 0;
}

}  // namespace mabdi
