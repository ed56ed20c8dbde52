#pragma once
// Frame export in the TUM RGB-D layout, so that other TSDF or SLAM tools read the same frames:
//   depth/<timestamp>.png  16-bit, metres x depth_scale (5000), 0 = invalid
//   depth.txt              "timestamp depth/<timestamp>.png"
//   groundtruth.txt        camera-to-world poses "timestamp tx ty tz qx qy qz qw"
//   camera.json            {"width_px","height_px","fx","fy","cx","cy","depth_scale","min_depth_m","max_depth_m",
//                           and the frames' sensor model: "sensor_model", its coefficients, "pose_error"}
#include <string>
#include <vector>

#include "core/types.hpp"
#include "core/json_util.hpp"
#include "sensor/trajectory.hpp"

namespace mabdi {

constexpr double kTumDepthScale = 5000.0;

/// Timestamp as written in file names (6 decimals).
std::string tumStamp(double timestamp_s);

class TumWriter {
 public:
  /// Creates `dir` and `dir/depth`.
  TumWriter(const std::string& dir, const Intrinsics& K, double depth_scale = kTumDepthScale);
  void write(const Frame& f);
  /// The timestamp of the k-th frame written.
  double timestamp(int k) const { return poses_.at(static_cast<std::size_t>(k)).timestamp_s; }
  /// Writes depth.txt, groundtruth.txt and camera.json (atomically).
  void close();

 private:
  std::string dir_;
  Intrinsics K_;
  double scale_;
  std::vector<StampedPose> poses_;
  std::vector<std::string> depth_rows_;
  SigmaModel sensor_;  // the first frame's (camera.json's sensor keys)
};

/// camera.json as `simulate` writes it (read back by scene/tum_reader.hpp's loadCameraFile).
json cameraJson(const Intrinsics& K, double depth_scale);
/// The same with the sensor's noise model and pose error as camera.json's sensor keys
/// (loadCameraFile reads them back to the same model); kNone adds none.
json cameraJson(const Intrinsics& K, double depth_scale, const SigmaModel& sensor);
/// A sensor model for a report: {"model", its coefficients, "pose_t_mm", "pose_rot_deg", "pose_time_ms"}.
json sigmaModelJson(const SigmaModel& m);

}  // namespace mabdi
