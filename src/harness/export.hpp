#pragma once
// Frame export in the TUM RGB-D layout, so that other TSDF or SLAM tools read the same frames:
//   depth/<timestamp>.png  16-bit, metres x depth_scale (5000), 0 = invalid
//   depth.txt              "timestamp depth/<timestamp>.png"
//   groundtruth.txt        camera-to-world poses "timestamp tx ty tz qx qy qz qw"
//   camera.json            {"width_px","height_px","fx","fy","cx","cy","depth_scale","min_depth_m","max_depth_m"}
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
  /// Writes depth.txt, groundtruth.txt and camera.json (atomically).
  void close();

 private:
  std::string dir_;
  Intrinsics K_;
  double scale_;
  std::vector<StampedPose> poses_;
  std::vector<std::string> depth_rows_;
};

/// camera.json as `simulate` writes it (read back by scene/tum_reader.hpp's loadCameraFile).
json cameraJson(const Intrinsics& K, double depth_scale);

}  // namespace mabdi
