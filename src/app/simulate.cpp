// `mabdi-bench simulate SCENE`: a simulated sequence written in the TUM RGB-D layout, as a recording
// would be (depth.txt, depth/, groundtruth.txt, camera.json; the true poses beside them when the
// handed ones carry an error).
#include <filesystem>
#include <iostream>

#include "app/commands.hpp"
#include "core/errors.hpp"
#include "core/png_io.hpp"
#include "harness/config/suite.hpp"
#include "harness/outputs/export.hpp"
#include "harness/run/frame_source.hpp"
#include "sensor/depth_sensor.hpp"

namespace mabdi {
namespace fs = std::filesystem;

int simulate(const std::string& scene_name, int frames, const std::string& noise, std::uint64_t seed,
             const std::string& pose_error, bool pose_walk, double clock_offset_ms, const std::string& out) {
  // The run as a suite would give it (the same checks, the same frames as `run`).
  json run = {{"name", "simulate"}, {"scene", scene_name}, {"noise", noise}, {"seed", seed}};
  if (frames > 0) run["frames"] = frames;
  if (pose_walk && pose_error.empty())
    throw ConfigError("--pose-walk", "--pose-error", "none", "--pose-walk with --pose-error \"T_MM,ROT_DEG\" (the walk's steps)");
  if (!pose_error.empty() || clock_offset_ms != 0) {
    if (pose_walk || clock_offset_ms != 0) {
      SigmaModel m;
      if (!pose_error.empty()) applySensorNames(m, "", pose_error, "--pose-error");
      run["pose_error"] = {{"model", pose_walk ? "walk" : "white"},
                           {"clock_offset_ms", clock_offset_ms},
                           {"t_mm", m.pose_t_m * 1000.0},
                           {"rot_deg", m.pose_rot_rad * 180.0 / SigmaModel::kPi},
                           {"time_ms", m.pose_time_s * 1000.0}};
    } else {
      run["pose_error"] = pose_error;
    }
  }
  const SuiteSpec suite = parseSuite({{"name", "simulate"}, {"methods", {{"append", json::object()}}}, {"runs", {run}}}, "simulate");
  std::unique_ptr<FrameSource> source = makeFrameSource(suite.runs.at(0));
  const Intrinsics K = source->intrinsics();
  TumWriter writer(out, K);
  const int n = source->numFrames();
  const int preview = n / 2;
  for (int k = 0; k < n; ++k) {
    const Frame f = source->frame(k, nullptr);
    writer.write(f);
    if (k == preview)
      writePngRgb8((fs::path(out) / "preview.png").string(), f.depth.width_px, f.depth.height_px,
                   depthPreviewRgb(f.depth, K.min_depth_m, K.max_depth_m));
  }
  writer.close();
  // groundtruth.txt holds the poses handed over (what a reader of the sequence gets); with a pose
  // error, the true ones go to groundtruth_true.txt.
  const std::vector<Isometry3d> truth = source->truePoses();
  if (suite.runs[0].pose_noise.enabled()) {
    std::vector<StampedPose> true_poses;
    for (int k = 0; k < n; ++k) true_poses.push_back({writer.timestamp(k), truth[k]});
    writeTumTrajectory((fs::path(out) / "groundtruth_true.txt").string(), true_poses);
  }
  std::cout << "wrote " << n << " frames of scene '" << scene_name << "' (noise " << noise
            << (pose_error.empty() ? "" : ", pose error " + pose_error + (pose_walk ? " (walk)" : ""))
            << (clock_offset_ms != 0 ? ", clock offset " + std::to_string(clock_offset_ms) + " ms" : "") << ") to " << out << "\n";
  return 0;
}

}  // namespace mabdi
