#pragma once
// Reader for recorded depth sequences in the TUM RGB-D layout (also ICL-NUIM and the output of
// `mabdi-bench simulate`): depth.txt (or the depth/ folder), 16-bit PNG depth (value / scale = m,
// 0 = invalid), camera-to-world poses in groundtruth.txt associated to each depth frame by nearest
// timestamp within a tolerance, intrinsics from camera.json, a camera file, or a TUM sensor name.
#include <optional>
#include <string>
#include <vector>

#include "core/types.hpp"
#include "sensor/trajectory.hpp"

namespace mabdi {

struct TumOptions {
  double depth_scale = 5000.0;          // PNG units per metre (used when camera.json gives none)
  double max_time_diff_s = 0.02;        // association tolerance
  std::string camera;                   // camera JSON path or "fr1" | "fr2" | "fr3"; empty: <dir>/camera.json
  int first_frame = 0;
  int stride = 1;
  int max_frames = -1;                  // -1: all
  /// The sensor's noise model and the poses' error (core/sigma_model.hpp), over what camera.json
  /// or the fr1/fr2/fr3 preset says (kinect_nguyen and mocap); empty: as they say.
  std::string sensor_model;
  std::string pose_error;
  /// The sensor measured from the recording (calib/calibration.hpp), used where the recording and
  /// the options name no sensor model: its noise, and its pose error unless one is named.
  std::optional<SigmaModel> estimated_sensor;
  /// The clock offset between depth and poses: when set, frame i's pose is the ground truth
  /// interpolated at its depth stamp + clock_offset_s (linear / slerp between the poses that
  /// bracket it, at most 2 max_time_diff_s apart); unset: the nearest pose within max_time_diff_s.
  std::optional<double> clock_offset_s;
};

struct TumFrameEntry {
  double timestamp_s = 0;
  std::string depth_file;   // absolute path
  StampedPose pose;         // associated ground-truth pose
  double pose_dt_s = 0;     // |depth stamp - pose stamp|
  double speed_mps = 0;     // the camera's speed and turn rate there, from the ground truth
  double turn_radps = 0;
};

struct TumSkip {
  double timestamp_s = 0;
  std::string depth_file;
  std::string reason;
};

class TumSequence {
 public:
  /// Parses the listing and the poses; throws IoError / ConfigError naming the file and line.
  TumSequence(const std::string& dir, const TumOptions& opt = {});
  const std::string& dir() const { return dir_; }
  std::string name() const;
  const Intrinsics& intrinsics() const { return K_; }
  /// The sensor's noise and the poses' error, as every frame carries them (Frame::sensor).
  const SigmaModel& sensor() const { return sensor_; }
  double depthScale() const { return scale_; }
  /// Whether a sensor model was named (a fr1/fr2/fr3 preset, camera.json's sensor_model, or the
  /// options'); false: the recording says nothing of its noise.
  bool sensorNamed() const { return sensor_named_; }
  /// Whether the sensor in use is TumOptions::estimated_sensor.
  bool sensorEstimated() const { return sensor_estimated_; }
  /// The clock offset applied to the poses (seconds; unset: nearest-pose association).
  const std::optional<double>& clockOffset() const { return clock_offset_s_; }
  /// Every valid ground-truth pose, sorted by time.
  const std::vector<StampedPose>& poseTrack() const { return track_; }
  /// The camera file's clock_offset_ms, when it gives one.
  const std::optional<double>& cameraClockOffsetMs() const { return camera_clock_ms_; }
  const std::vector<TumFrameEntry>& frames() const { return frames_; }
  /// Depth frames dropped because no pose lay within the tolerance (counted, reported).
  const std::vector<TumSkip>& skipped() const { return skipped_; }
  /// Ground-truth rows left out for a NaN or non-unit quaternion ("file line N: why").
  const std::vector<std::string>& rejectedPoses() const { return rejected_poses_; }
  /// Reads frame i (index into frames()); throws IoError for a missing, 8-bit, colour or
  /// wrongly-sized PNG.
  Frame read(int i) const;

 private:
  std::string dir_;
  Intrinsics K_;
  SigmaModel sensor_;
  bool sensor_named_ = false, sensor_estimated_ = false;
  std::optional<double> clock_offset_s_, camera_clock_ms_;
  std::vector<StampedPose> track_;
  double scale_ = 5000.0;
  std::vector<TumFrameEntry> frames_;
  std::vector<TumSkip> skipped_;
  std::vector<std::string> rejected_poses_;
};

/// camera.json: {"width_px","height_px","fx","fy","cx","cy","depth_scale","min_depth_m","max_depth_m",
/// and optionally the sensor: "sensor_model" (a name of core/sigma_model.hpp), "zbuffer_sigma",
/// "sensor_c0_m", "sensor_c2_per_m", "sensor_z0_m" (coefficients), "pose_error" (a preset or
/// "T_MM,ROT_DEG[,TIME_MS]"), "clock_offset_ms" (added to a depth stamp to find its pose, within
/// +-1000)} (strict keys; `mabdi-bench calibrate --json` prints these keys and its report's).
struct CameraFile {
  Intrinsics K;
  std::optional<double> depth_scale;
  SigmaModel sensor;  // kNone when it names none
  bool names_model = false, names_pose = false;
  std::optional<double> clock_offset_ms;
};
CameraFile readCameraFile(const std::string& path);
/// The same: `*scale` receives depth_scale when present, `*sensor` (if given) the sensor it names.
Intrinsics loadCameraFile(const std::string& path, double* scale, SigmaModel* sensor = nullptr);
/// The TUM RGB-D benchmark's published intrinsics for its Kinect sensors (640x480), with the
/// Kinect v1's useful range 0.5-4.0 m.
Intrinsics tumSensorIntrinsics(const std::string& name);
/// Nearest pose in time (poses sorted by time); returns the index or -1 if none within tol.
int nearestPose(const std::vector<StampedPose>& poses, double t, double tol_s);

}  // namespace mabdi
