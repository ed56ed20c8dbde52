#pragma once
#include <cmath>
#include <cstdint>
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

/// Pose error of a simulated run: the frames are rendered from the true poses and handed to the
/// mappers with perturbed ones, T_W_C' = T_W_C * [R(w) | t] in the camera frame, with every
/// component of t ~ N(0, t_m) and of the rotation vector w ~ N(0, rot_rad) per frame ("white"), or
/// those steps summed from frame 0 on ("walk": a drift whose sigma grows as sqrt(k + 1)). With
/// time_s, every pose is also taken at its time plus one offset drawn from N(0, time_s) for the run
/// (the camera's motion between the two instants, from the neighbouring poses): the clock offset
/// between a recording's depth and its poses, the same for all its frames. Deterministic per
/// (seed, frame).
struct PoseErrorParams {
  std::string model = "none";  // none | white | walk
  double t_m = 0;              // per axis, per frame (or per step)
  double rot_rad = 0;
  double time_s = 0;           // the frame time's sigma
  /// A known clock offset (s) of the written poses: the pose handed with frame k is the camera's at
  /// t_k - clock_offset_s, so that a reader finds frame k's pose at its stamp + clock_offset_s (as
  /// `mabdi-bench calibrate` reports a recording's offset).
  double clock_offset_s = 0;
  bool enabled() const { return model != "none" && (t_m > 0 || rot_rad > 0 || time_s > 0 || clock_offset_s != 0); }
};
/// The handed-over poses; out[k] = poses[k] without an error model.
std::vector<Isometry3d> perturbPoses(const std::vector<StampedPose>& poses, const PoseErrorParams& p, std::uint64_t seed);
/// The sigma of frame k's error per axis (white: the step's; walk: sqrt(k + 1) steps').
inline double poseErrorSigma(const PoseErrorParams& p, double step_sigma, int k) {
  return p.model == "walk" ? step_sigma * std::sqrt(static_cast<double>(k) + 1.0) : step_sigma;
}

/// The pose at time t of a trajectory sorted by time: linear in position, slerp in rotation between
/// the two poses that bracket t, provided they are at most `max_gap_s` apart; at a pose's own time
/// (within 1 us) that pose. False when t lies outside the trajectory or in a gap wider than max_gap_s.
bool interpolatePose(const std::vector<StampedPose>& sorted, double t, double max_gap_s, Isometry3d& T_W_C);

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
