#include "harness/outputs/export.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/png_io.hpp"

namespace mabdi {
namespace fs = std::filesystem;

std::string tumStamp(double t) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6f", t);
  return buf;
}

TumWriter::TumWriter(const std::string& dir, const Intrinsics& K, double depth_scale)
    : dir_(dir), K_(K), scale_(depth_scale) {
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "depth", ec);
  if (ec) throw IoError(dir + ": cannot create output folder: " + ec.message());
}

void TumWriter::write(const Frame& f) {
  Gray16Image img;
  img.width_px = f.depth.width_px;
  img.height_px = f.depth.height_px;
  img.pixels.resize(f.depth.size());
  for (std::size_t i = 0; i < f.depth.size(); ++i) {
    const float z = f.depth.depth_m[i];
    const double v = isValidDepth(z) ? std::round(z * scale_) : 0.0;
    img.pixels[i] = static_cast<std::uint16_t>(std::min(v, 65535.0));
  }
  const std::string rel = "depth/" + tumStamp(f.timestamp_s) + ".png";
  writePng16((fs::path(dir_) / rel).string(), img);
  depth_rows_.push_back(tumStamp(f.timestamp_s) + " " + rel);
  if (poses_.empty()) sensor_ = f.sensor;
  poses_.push_back({f.timestamp_s, f.T_W_C});
}

void TumWriter::close() {
  writeFileAtomic((fs::path(dir_) / "depth.txt").string(), [&](std::ostream& out) {
    out << "# depth maps\n# written by mabdi-bench simulate\n# timestamp filename\n";
    for (const auto& r : depth_rows_) out << r << '\n';
  });
  writeTumTrajectory((fs::path(dir_) / "groundtruth.txt").string(), poses_);
  writeJsonFileAtomic((fs::path(dir_) / "camera.json").string(), cameraJson(K_, scale_, sensor_));
}

json cameraJson(const Intrinsics& K, double depth_scale) {
  return {{"width_px", K.width_px}, {"height_px", K.height_px}, {"fx", K.fx},  {"fy", K.fy},
          {"cx", K.cx},             {"cy", K.cy},               {"depth_scale", depth_scale},
          {"min_depth_m", K.min_depth_m}, {"max_depth_m", K.max_depth_m}};
}

namespace {
std::string fmtNumber(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}
}  // namespace

json cameraJson(const Intrinsics& K, double depth_scale, const SigmaModel& sensor) {
  json j = cameraJson(K, depth_scale);
  if (!sensor.enabled()) return j;
  j["sensor_model"] = sigmaKindName(sensor.kind);
  if (sensor.kind == SigmaModel::Kind::kZBuffer) j["zbuffer_sigma"] = sensor.zbuffer_sigma;
  if (sensor.kind == SigmaModel::Kind::kCoefficients) {
    j["sensor_c0_m"] = sensor.c0_m;
    j["sensor_c2_per_m"] = sensor.c2_per_m;
    j["sensor_z0_m"] = sensor.z0_m;
  }
  if (sensor.lateral_rad > 0) j["sensor_lateral_px"] = sensor.lateral_rad * K.fx;
  if (sensor.pose_t_m > 0 || sensor.pose_rot_rad > 0 || sensor.pose_time_s > 0)
    j["pose_error"] = fmtNumber(sensor.pose_t_m * 1000.0) + "," + fmtNumber(sensor.pose_rot_rad * 180.0 / SigmaModel::kPi) + "," +
                      fmtNumber(sensor.pose_time_s * 1000.0);
  return j;
}

json sigmaModelJson(const SigmaModel& m) {
  json j = {{"model", sigmaKindName(m.kind)}};
  switch (m.kind) {
    case SigmaModel::Kind::kZBuffer: j["zbuffer_sigma"] = m.zbuffer_sigma; break;
    case SigmaModel::Kind::kKhoshelham: j["per_m"] = m.khoshelham_per_m; break;
    case SigmaModel::Kind::kNguyen:
    case SigmaModel::Kind::kCoefficients:
      j["c0_m"] = m.c0_m;
      j["c2_per_m"] = m.c2_per_m;
      j["z0_m"] = m.z0_m;
      break;
    default: break;
  }
  if (m.lateral_rad > 0) j["lateral_mrad"] = m.lateral_rad * 1000.0;
  j["pose_t_mm"] = m.pose_t_m * 1000.0;
  j["pose_rot_deg"] = m.pose_rot_rad * 180.0 / SigmaModel::kPi;
  j["pose_time_ms"] = m.pose_time_s * 1000.0;
  return j;
}

}  // namespace mabdi
