#pragma once
// The depth noise of a sensor as a standard deviation per pixel, sigma(z) in metres along the
// optical axis, with a term for the error of the poses the frames come with. One model serves the
// simulator (structured_light), the mappers' thresholds (MABDI's *_sigmas) and the harness
// (depth consistency at k sigma, the twin of a clip).
//
// Models (scenes/README.md gives their sources):
//   * zbuffer: the simulator's N(0, s) on the z-buffer value d = f/(f-n) (1 - n/z), to first order
//     sigma = s z^2 (f - n) / (f n) (the 2016 reference's noise);
//   * kinect: Khoshelham and Oude Elberink 2012, sigma = 1.425e-3 z^2;
//   * kinect_nguyen: Nguyen, Izadi and Lovell 2012, sigma = 0.0012 + 0.0019 (z - 0.4)^2 for
//     angles of 10-60 degrees to the surface normal, plus 0.0001 / sqrt(z) theta^2 / (pi/2 -
//     theta)^2 beyond 60 degrees;
//   * coefficients: sigma = c0 + c2 (z - z0)^2, given.
// The pose term: a pose error of sigma_t (translation) and sigma_r (rotation) moves a point at
// depth z by about sigma_t along the ray and by sigma_r z across it; across the ray the measured
// depth changes with the surface's slope, taken at 45 degrees (as much as the move):
// sigma_pose^2 = sigma_t^2 + (sigma_r z)^2. The total sigma is
// sqrt(sigma_axial^2 + sigma_pose^2).
#include <algorithm>
#include <cmath>
#include <string>

namespace mabdi {

struct SigmaModel {
  enum class Kind { kNone, kZBuffer, kKhoshelham, kNguyen, kCoefficients };
  Kind kind = Kind::kNone;
  double zbuffer_sigma = 0.002;  // zbuffer: sigma of d
  double near_m = 0.8, far_m = 4.0;  // zbuffer: the range d is normalised over
  double khoshelham_per_m = 1.425e-3;
  double c0_m = 0.0012, c2_per_m = 0.0019, z0_m = 0.4;  // kinect_nguyen and coefficients
  double pose_t_m = 0;    // pose error, translation (1 sigma)
  double pose_rot_rad = 0;  // pose error, rotation (1 sigma)
  /// The uncertainty of a frame's time against its pose's (1 sigma): a recording adds, per frame,
  /// its camera's speed times this to the pose error above (motion capture is exact in position,
  /// not in when the depth was taken).
  double pose_time_s = 0;
  /// A lateral error of the pixels (rad: pixels over the focal length), as a depth error at the
  /// 45-degree slope the pose term assumes too: lateral_rad z, in quadrature with the axial sigma.
  /// A recording's calibration measures it (sensor_lateral_px); 0 for the named models, whose
  /// constants include what their targets showed.
  double lateral_rad = 0;

  bool enabled() const { return kind != Kind::kNone; }
  /// The sensor's own sigma at depth z (no pose term), for angles up to 60 degrees: the axial
  /// noise, and the lateral error's share.
  double axial(double z_m) const {
    const double a = axialOnly(z_m);
    return lateral_rad > 0 ? std::sqrt(a * a + lateral_rad * lateral_rad * z_m * z_m) : a;
  }
  /// The axial noise alone.
  double axialOnly(double z_m) const {
    switch (kind) {
      case Kind::kZBuffer: return zbuffer_sigma * z_m * z_m * (far_m - near_m) / (far_m * near_m);
      case Kind::kKhoshelham: return khoshelham_per_m * z_m * z_m;
      case Kind::kNguyen:
      case Kind::kCoefficients: return c0_m + c2_per_m * (z_m - z0_m) * (z_m - z0_m);
      default: return 0.0;
    }
  }
  /// The same at an angle theta (rad) between the ray and the surface normal: Nguyen's angle term
  /// beyond 60 degrees (kinect_nguyen only; theta is clamped below 89 degrees).
  double axialAt(double z_m, double theta_rad) const {
    double s = axial(z_m);
    if (kind == Kind::kNguyen && theta_rad > kAngleTermFromRad) {
      const double t = std::min(theta_rad, 89.0 * kPi / 180.0);
      s += 0.0001 / std::sqrt(z_m) * t * t / ((kPi / 2 - t) * (kPi / 2 - t));
    }
    return s;
  }
  /// The pose term at depth z.
  double pose(double z_m) const { return std::sqrt(pose_t_m * pose_t_m + pose_rot_rad * pose_rot_rad * z_m * z_m); }
  /// The whole sigma at depth z: the sensor's and the pose's, in quadrature.
  double at(double z_m) const {
    const double a = axial(z_m);
    return std::sqrt(a * a + pose_t_m * pose_t_m + pose_rot_rad * pose_rot_rad * z_m * z_m);
  }
  /// Nguyen's lateral sigma in pixels at an angle theta: 0.8 + 0.035 theta / (pi/2 - theta).
  static double lateralPx(double theta_rad) {
    const double t = std::min(theta_rad, 89.0 * kPi / 180.0);
    return 0.8 + 0.035 * t / (kPi / 2 - t);
  }

  static constexpr double kPi = 3.14159265358979323846;
  static constexpr double kAngleTermFromRad = 60.0 * kPi / 180.0;
};

/// The model of a name: none | zbuffer | kinect | kinect_nguyen | coefficients (the coefficients
/// and the z-buffer's sigma and range are the caller's to set). Throws ConfigError naming
/// `context` and `field` and listing the names.
SigmaModel::Kind parseSigmaKind(const std::string& name, const std::string& context, const std::string& field);
std::string sigmaKindName(SigmaModel::Kind k);
/// The names, for messages: "none, zbuffer, kinect, kinect_nguyen, coefficients".
const char* sigmaKindNames();

/// Pose error presets of recorded sequences: "exact" (0) and "mocap" (motion capture: 3 mm, and the
/// same 3 mm at 1 m in rotation, 0.17 degrees, TUM RGB-D's motion capture being good to a few
/// millimetres; and a time uncertainty of 11.5 ms, the sigma of a uniform error within the
/// +-20 ms the benchmark's own association tolerates between a depth frame and its pose).
/// Returns false for another name.
bool poseErrorPreset(const std::string& name, double& t_m, double& rot_deg, double& time_s);
const char* poseErrorPresetNames();

/// The sensor model a recording or a run names: `model` a name of parseSigmaKind (empty: keep
/// `m`'s kind), `pose` a preset of poseErrorPreset or "T_MM,ROT_DEG" or "T_MM,ROT_DEG,TIME_MS"
/// (empty: keep `m`'s). Throws ConfigError naming `context` and the field.
void applySensorNames(SigmaModel& m, const std::string& model, const std::string& pose, const std::string& context);
/// The Kinect v1 of a TUM RGB-D recording: kinect_nguyen, with motion-capture poses ("mocap").
SigmaModel tumKinectSensor();
/// The pose error of one frame of a recording whose camera moves at `speed_mps` and turns at
/// `turn_radps`: `m`'s own, and its time uncertainty times the motion, in quadrature.
SigmaModel withMotion(const SigmaModel& m, double speed_mps, double turn_radps);

}  // namespace mabdi
