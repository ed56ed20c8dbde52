#pragma once
// Sensor paths: the reference's helix, a straight line with a look-at point, and TUM files.
#include <string>
#include <vector>

#include "core/types.hpp"

namespace mabdi {

struct StampedPose {
  double timestamp_s = 0.0;
  Isometry3d T_W_C = Isometry3d::Identity();
};

/// Camera-to-world pose of a camera at `eye` looking at `target` (camera x right, y down,
/// z forward) with world `up` pointing to the top of the image. Throws if eye == target or the
/// view direction is parallel to up.
Isometry3d lookAt(const Vec3d& eye, const Vec3d& target, const Vec3d& up);

/// The reference's helix (../shared/MABDI.md): with t_i = i/(n-1),
///   eye = (rx sin(turns 2 pi t), y0 + (y1 - y0) t, rz cos(turns 2 pi t)),
///   target = (0, look_y0 + (look_y1 - look_y0) t, 0), up = +y,
/// where rx = (xd + pad_x_m)/2, rz = (zd + pad_z_m)/2 and xd, zd are the x and z extents of the
/// scene's bounds without the floor plus extent_pad_m.
struct HelixParams {
  double pad_x_m = 1.0;
  double pad_z_m = 1.0;
  double extent_pad_m = 3.0;
  double y0_m = 0.75;
  double y1_m = 1.0;
  double look_y0_m = 0.4;
  double look_y1_m = 0.6;
  double turns = 2.0;
};
std::vector<StampedPose> helixTrajectory(const HelixParams& p, const Aabb& bounds_no_floor,
                                         int frames, double fps = 30.0);

std::vector<StampedPose> lineTrajectory(const Vec3d& start_W, const Vec3d& end_W,
                                        const Vec3d& look_at_W, int frames, double fps = 30.0);

/// `timestamp tx ty tz qx qy qz qw` per line (camera-to-world), '#' comments. Throws IoError or
/// ConfigError naming the file and line for malformed rows, and for non-unit / NaN quaternions
/// unless `rejected` is given: then such rows are left out and described there ("file line N: why").
std::vector<StampedPose> readTumTrajectory(const std::string& path, std::vector<std::string>* rejected = nullptr);
void writeTumTrajectory(const std::string& path, const std::vector<StampedPose>& poses);
/// Parses the first `n` whitespace-separated numbers of `line` (strtod: accepts nan and inf);
/// false if there are fewer.
bool parseNumbers(const std::string& line, double* out, int n);
/// One TUM row (no newline).
std::string tumRow(const StampedPose& pose);
/// Parses a quaternion (qx qy qz qw) + translation; returns false with `why` on bad input.
bool poseFromTum(const double v[7], Isometry3d& T, std::string& why);

}  // namespace mabdi
