#include "core/sigma_model.hpp"

#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/errors.hpp"

namespace mabdi {

SigmaModel::Kind parseSigmaKind(const std::string& name, const std::string& context, const std::string& field) {
  if (name == "none") return SigmaModel::Kind::kNone;
  if (name == "zbuffer") return SigmaModel::Kind::kZBuffer;
  if (name == "kinect") return SigmaModel::Kind::kKhoshelham;
  if (name == "kinect_nguyen") return SigmaModel::Kind::kNguyen;
  if (name == "coefficients") return SigmaModel::Kind::kCoefficients;
  throw ConfigError(context, field, "\"" + name + "\"", std::string("one of: ") + sigmaKindNames());
}

std::string sigmaKindName(SigmaModel::Kind k) {
  switch (k) {
    case SigmaModel::Kind::kZBuffer: return "zbuffer";
    case SigmaModel::Kind::kKhoshelham: return "kinect";
    case SigmaModel::Kind::kNguyen: return "kinect_nguyen";
    case SigmaModel::Kind::kCoefficients: return "coefficients";
    default: return "none";
  }
}

const char* sigmaKindNames() { return "none, zbuffer, kinect, kinect_nguyen, coefficients"; }

bool poseErrorPreset(const std::string& name, double& t_m, double& rot_deg, double& time_s) {
  if (name == "exact") {
    t_m = 0;
    rot_deg = 0;
    time_s = 0;
  } else if (name == "mocap") {
    t_m = 0.003;
    rot_deg = 0.003 * 180.0 / SigmaModel::kPi;  // 3 mm at 1 m
    time_s = 0.020 / std::sqrt(3.0);             // uniform within +-20 ms
  } else {
    return false;
  }
  return true;
}

const char* poseErrorPresetNames() { return "exact, mocap"; }

void applySensorNames(SigmaModel& m, const std::string& model, const std::string& pose, const std::string& context) {
  if (!model.empty()) m.kind = parseSigmaKind(model, context, "sensor_model");
  if (pose.empty()) return;
  double t_m = 0, rot_deg = 0, time_s = 0;
  if (!poseErrorPreset(pose, t_m, rot_deg, time_s)) {
    // "T_MM,ROT_DEG" or "T_MM,ROT_DEG,TIME_MS"
    std::istringstream ss(pose);
    double t_mm = -1, deg = -1, ms = 0;
    char comma = 0, comma2 = ',';
    const bool ok = (ss >> t_mm >> comma >> deg) && comma == ',' && (ss.eof() || ((ss >> comma2 >> ms) && comma2 == ',' && ss.eof()));
    if (!ok || !(t_mm >= 0 && t_mm <= 1000) || !(deg >= 0 && deg <= 90) || !(ms >= 0 && ms <= 1000))
      throw ConfigError(context, "pose_error", "\"" + pose + "\"",
                        std::string("a preset (") + poseErrorPresetNames() +
                            ") or \"T_MM,ROT_DEG[,TIME_MS]\" with 0 <= T_MM <= 1000, 0 <= ROT_DEG <= 90, 0 <= TIME_MS <= 1000");
    t_m = t_mm / 1000.0;
    rot_deg = deg;
    time_s = ms / 1000.0;
  }
  m.pose_t_m = t_m;
  m.pose_rot_rad = rot_deg * SigmaModel::kPi / 180.0;
  m.pose_time_s = time_s;
}

SigmaModel withMotion(const SigmaModel& m, double speed_mps, double turn_radps) {
  SigmaModel out = m;
  const double dt = speed_mps * m.pose_time_s, dr = turn_radps * m.pose_time_s;
  out.pose_t_m = std::sqrt(m.pose_t_m * m.pose_t_m + dt * dt);
  out.pose_rot_rad = std::sqrt(m.pose_rot_rad * m.pose_rot_rad + dr * dr);
  return out;
}

SigmaModel tumKinectSensor() {
  SigmaModel m;
  applySensorNames(m, "kinect_nguyen", "mocap", "tum");
  return m;
}

}  // namespace mabdi
