#include "sensor/trajectory.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "sensor/noise.hpp"

namespace mabdi {

Isometry3d lookAt(const Vec3d& eye, const Vec3d& target, const Vec3d& up) {
  const Vec3d z = target - eye;
  if (z.norm() < 1e-12) throw ConfigError("lookAt: the eye and the target coincide; expected distinct points");
  const Vec3d zn = z.normalized();
  Vec3d x = zn.cross(up);
  if (x.norm() < 1e-9)
    throw ConfigError("lookAt: view direction is parallel to the up vector; expected a tilted view");
  x.normalize();
  const Vec3d y = zn.cross(x);  // points to the bottom of the image (y down)
  Isometry3d T = Isometry3d::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = y;
  T.linear().col(2) = zn;
  T.translation() = eye;
  return T;
}

std::vector<StampedPose> helixTrajectory(const HelixParams& p, const Aabb& b, int frames, double fps) {
  if (frames < 1) throw ConfigError("helix trajectory: frames = " + std::to_string(frames) + "; expected at least 1");
  if (b.empty()) throw ConfigError("helix trajectory: the scene has no objects inside its bounds; expected at least one");
  const double xd = (b.max_W.x() - b.min_W.x()) + p.extent_pad_m;
  const double zd = (b.max_W.z() - b.min_W.z()) + p.extent_pad_m;
  const double rx = (xd + p.pad_x_m) / 2.0, rz = (zd + p.pad_z_m) / 2.0;
  std::vector<StampedPose> out;
  out.reserve(frames);
  for (int i = 0; i < frames; ++i) {
    const double t = frames > 1 ? static_cast<double>(i) / (frames - 1) : 0.0;
    const double a = p.turns * 2.0 * M_PI * t;
    const Vec3d eye(rx * std::sin(a), p.y0_m + (p.y1_m - p.y0_m) * t, rz * std::cos(a));
    const Vec3d target(0.0, p.look_y0_m + (p.look_y1_m - p.look_y0_m) * t, 0.0);
    out.push_back({i / fps, lookAt(eye, target, Vec3d::UnitY())});
  }
  return out;
}

std::vector<StampedPose> lineTrajectory(const Vec3d& s, const Vec3d& e, const Vec3d& look, int frames, double fps) {
  if (frames < 1) throw ConfigError("line trajectory: frames = " + std::to_string(frames) + "; expected at least 1");
  std::vector<StampedPose> out;
  for (int i = 0; i < frames; ++i) {
    const double t = frames > 1 ? static_cast<double>(i) / (frames - 1) : 0.0;
    out.push_back({i / fps, lookAt(s + (e - s) * t, look, Vec3d::UnitY())});
  }
  return out;
}

bool interpolatePose(const std::vector<StampedPose>& poses, double t, double max_gap_s, Isometry3d& T) {
  if (poses.empty()) return false;
  auto it = std::lower_bound(poses.begin(), poses.end(), t, [](const StampedPose& p, double v) { return p.timestamp_s < v; });
  constexpr double kSame = 1e-6;
  if (it != poses.end() && std::abs(it->timestamp_s - t) <= kSame) {
    T = it->T_W_C;
    return true;
  }
  if (it != poses.begin() && std::abs((it - 1)->timestamp_s - t) <= kSame) {
    T = (it - 1)->T_W_C;
    return true;
  }
  if (it == poses.end() || it == poses.begin()) return false;
  const StampedPose& a = *(it - 1);
  const StampedPose& b = *it;
  const double span = b.timestamp_s - a.timestamp_s;
  if (!(span > 0) || span > max_gap_s) return false;
  const double w = (t - a.timestamp_s) / span;
  const Eigen::Quaterniond qa(a.T_W_C.linear()), qb(b.T_W_C.linear());
  T = Isometry3d::Identity();
  T.linear() = qa.slerp(w, qb).normalized().toRotationMatrix();
  T.translation() = (1.0 - w) * a.T_W_C.translation() + w * b.T_W_C.translation();
  return true;
}

bool poseFromTum(const double v[7], Isometry3d& T, std::string& why) {
  for (int i = 0; i < 7; ++i)
    if (!std::isfinite(v[i])) {
      why = "a non-finite value";
      return false;
    }
  const Eigen::Quaterniond q(v[6], v[3], v[4], v[5]);
  const double n = q.norm();
  if (std::abs(n - 1.0) > 1e-3) {
    why = "a quaternion of norm " + std::to_string(n) + " (expected unit norm within 1e-3)";
    return false;
  }
  T = Isometry3d::Identity();
  T.linear() = q.normalized().toRotationMatrix();
  T.translation() = Vec3d(v[0], v[1], v[2]);
  return true;
}

bool parseNumbers(const std::string& line, double* out, int n) {
  const char* p = line.c_str();
  for (int i = 0; i < n; ++i) {
    char* end = nullptr;
    out[i] = std::strtod(p, &end);
    if (end == p) return false;
    p = end;
  }
  return true;
}

std::vector<StampedPose> readTumTrajectory(const std::string& path, std::vector<std::string>* rejected) {
  std::ifstream in(path);
  if (!in) throw IoError(path + (pathExists(path) ? ": cannot be read" : ": trajectory file not found"));
  std::vector<StampedPose> out;
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    const auto first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    double row[8];
    if (!parseNumbers(line, row, 8))
      throw ConfigError(path, "line " + std::to_string(lineno), "\"" + line + "\"",
                        "'timestamp tx ty tz qx qy qz qw' (8 numbers)");
    StampedPose p;
    p.timestamp_s = row[0];
    std::string why;
    if (!poseFromTum(row + 1, p.T_W_C, why)) {
      if (!rejected) throw ConfigError(path, "line " + std::to_string(lineno), why, "a finite pose with a unit quaternion");
      rejected->push_back(path + " line " + std::to_string(lineno) + ": " + why);
      continue;
    }
    out.push_back(p);
  }
  if (out.empty()) throw ConfigError(path + ": no poses; expected rows 'timestamp tx ty tz qx qy qz qw'");
  return out;
}

std::string tumRow(const StampedPose& p) {
  const Eigen::Quaterniond q(p.T_W_C.linear());
  const Vec3d t = p.T_W_C.translation();
  char buf[256];
  std::snprintf(buf, sizeof buf, "%.6f %.9f %.9f %.9f %.9f %.9f %.9f %.9f", p.timestamp_s, t.x(), t.y(), t.z(),
                q.x(), q.y(), q.z(), q.w());
  return buf;
}

void writeTumTrajectory(const std::string& path, const std::vector<StampedPose>& poses) {
  writeFileAtomic(path, [&](std::ostream& out) {
    out << "# ground truth trajectory (camera-to-world), written by mabdi-bench\n"
        << "# timestamp tx ty tz qx qy qz qw\n";
    for (const auto& p : poses) out << tumRow(p) << '\n';
  });
}

std::vector<Isometry3d> perturbPoses(const std::vector<StampedPose>& poses, const PoseErrorParams& p, std::uint64_t seed) {
  std::vector<Isometry3d> out;
  for (const auto& sp : poses) out.push_back(sp.T_W_C);
  if (!p.enabled()) return out;
  const std::vector<Isometry3d> poses_W_C = out;
  const bool walk = p.model == "walk";
  Isometry3d drift = Isometry3d::Identity();  // walk: the steps so far, in the camera frame
  for (std::size_t k = 0; k < out.size(); ++k) {
    // Six normals per frame from three Box-Muller pairs of the frame's own hash.
    double g[6];
    for (int j = 0; j < 3; ++j) {
      const std::uint64_t h = detail::splitmix64(detail::splitmix64(detail::splitmix64(seed ^ 0x5EEDu) ^ k) ^ static_cast<std::uint64_t>(j));
      const double u1 = (static_cast<double>(h >> 11) + 1.0) * 0x1.0p-53, u2 = static_cast<double>((h >> 1) & 0xFFFFFu) / 1048576.0;
      const double r = std::sqrt(-2.0 * std::log(u1)), t = 6.283185307179586 * u2;
      g[2 * j] = r * std::cos(t);
      g[2 * j + 1] = r * std::sin(t);
    }
    const Vec3d w(g[0] * p.rot_rad, g[1] * p.rot_rad, g[2] * p.rot_rad);
    Isometry3d step = Isometry3d::Identity();
    if (w.norm() > 0) step.linear() = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
    step.translation() = Vec3d(g[3], g[4], g[5]) * p.t_m;
    drift = walk ? drift * step : step;
    Isometry3d at = poses_W_C[k];
    if ((p.time_s > 0 || p.clock_offset_s != 0) && poses.size() > 1) {
      // The pose at t + dt: the motion over the neighbouring poses, per second, times dt.
      const std::size_t a = k > 0 ? k - 1 : k, b = k + 1 < poses.size() ? k + 1 : k;
      const double span = poses[b].timestamp_s - poses[a].timestamp_s;
      double u1 = 0, u2 = 0;
      detail::gaussianPair(seed ^ 0x7157u, 0, 0, u1, u2);  // one offset for the run
      const double dt = p.time_s * u1 - p.clock_offset_s;
      Isometry3d there;
      if (p.clock_offset_s != 0 && interpolatePose(poses, poses[k].timestamp_s + dt, 1.5 * span, there)) {
        // A known clock offset: the pose of that instant, between the two poses around it (exact at a
        // whole frame's offset; a first-order move would be off by half the acceleration's dt^2).
        at = there;
      } else if (span > 0) {
        const Isometry3d rel = poses_W_C[a].inverse() * poses_W_C[b];  // camera frame
        const Eigen::AngleAxisd aa(rel.linear());
        Isometry3d move = Isometry3d::Identity();
        move.linear() = Eigen::AngleAxisd(aa.angle() * dt / span, aa.axis()).toRotationMatrix();
        move.translation() = rel.translation() * (dt / span);
        at = at * move;
      }
    }
    out[k] = at * drift;
  }
  return out;
}

}  // namespace mabdi
