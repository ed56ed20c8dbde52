#include "scene/tum_reader.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/json_util.hpp"
#include "core/png_io.hpp"

namespace mabdi {
namespace fs = std::filesystem;

Intrinsics tumSensorIntrinsics(const std::string& name) {
  Intrinsics K;
  K.width_px = 640;
  K.height_px = 480;
  // The Kinect v1's useful range; it also sets the z-buffer range of MABDI's units zbuffer.
  K.min_depth_m = 0.5;
  K.max_depth_m = 4.0;
  if (name == "fr1") {
    K.fx = 517.3; K.fy = 516.5; K.cx = 318.6; K.cy = 255.3;
  } else if (name == "fr2") {
    K.fx = 520.9; K.fy = 521.0; K.cx = 325.1; K.cy = 249.7;
  } else if (name == "fr3") {
    K.fx = 535.4; K.fy = 539.2; K.cx = 320.1; K.cy = 247.6;
  } else {
    throw ConfigError("camera", "camera", "\"" + name + "\"", "a camera JSON file or one of: fr1, fr2, fr3");
  }
  return K;
}

int nearestPose(const std::vector<StampedPose>& poses, double t, double tol_s) {
  if (poses.empty()) return -1;
  auto it = std::lower_bound(poses.begin(), poses.end(), t,
                             [](const StampedPose& p, double v) { return p.timestamp_s < v; });
  int best = -1;
  double best_dt = tol_s;
  for (auto c : {it, it == poses.begin() ? it : it - 1}) {
    if (c == poses.end()) continue;
    const double dt = std::abs(c->timestamp_s - t);
    if (dt <= best_dt) {
      best_dt = dt;
      best = static_cast<int>(c - poses.begin());
    }
  }
  return best;
}

CameraFile readCameraFile(const std::string& path) {
  const json j = readJsonFile(path);
  const JsonObject o(j, path, "");
  // The calibration report's keys (calibrate --json) are accepted and ignored, so that its output
  // can serve as a camera file as it is.
  o.allowOnly({"width_px", "height_px", "fx", "fy", "cx", "cy", "depth_scale", "min_depth_m", "max_depth_m", "sensor_model",
               "zbuffer_sigma", "sensor_c0_m", "sensor_c2_per_m", "sensor_z0_m", "sensor_lateral_px", "pose_error", "clock_offset_ms",
               "sigma_m_at_depth", "confidence", "quantisation", "invalid_share", "calibration"});
  CameraFile c;
  Intrinsics& K = c.K;
  K.width_px = o.integer("width_px");
  K.height_px = o.integer("height_px");
  K.fx = o.number("fx");
  K.fy = o.number("fy");
  K.cx = o.number("cx");
  K.cy = o.number("cy");
  K.min_depth_m = o.number("min_depth_m", 0.1);
  K.max_depth_m = o.number("max_depth_m", 10.0);
  K.validate(path);
  if (o.has("depth_scale")) {
    c.depth_scale = o.number("depth_scale");
    if (!(*c.depth_scale > 0)) o.fail("depth_scale", "a positive number of depth units per metre");
  }
  SigmaModel& m = c.sensor;
  m.near_m = K.min_depth_m;
  m.far_m = K.max_depth_m;
  m.zbuffer_sigma = o.number("zbuffer_sigma", m.zbuffer_sigma);
  if (!(m.zbuffer_sigma > 0 && m.zbuffer_sigma < 1)) o.fail("zbuffer_sigma", "a z-buffer sigma in (0, 1)");
  m.c0_m = o.number("sensor_c0_m", m.c0_m);
  m.c2_per_m = o.number("sensor_c2_per_m", m.c2_per_m);
  m.z0_m = o.number("sensor_z0_m", m.z0_m);
  if (!(m.c0_m >= 0 && m.c0_m < 1)) o.fail("sensor_c0_m", "a sigma in [0, 1) m");
  if (!(m.c2_per_m >= 0 && m.c2_per_m < 1)) o.fail("sensor_c2_per_m", "a coefficient in [0, 1) per m");
  if (!(m.z0_m >= 0 && m.z0_m < 100)) o.fail("sensor_z0_m", "a depth in [0, 100) m");
  const double lateral_px = o.number("sensor_lateral_px", 0);
  if (!(lateral_px >= 0 && lateral_px <= 10)) o.fail("sensor_lateral_px", "a lateral sigma in [0, 10] pixels");
  m.lateral_rad = lateral_px / K.fx;
  c.names_model = o.has("sensor_model");
  c.names_pose = o.has("pose_error");
  applySensorNames(m, o.string("sensor_model", ""), o.string("pose_error", ""), path);
  if (o.has("clock_offset_ms") && !o.raw("clock_offset_ms").is_null()) {
    c.clock_offset_ms = o.number("clock_offset_ms");
    if (!(std::abs(*c.clock_offset_ms) <= 1000)) o.fail("clock_offset_ms", "a clock offset in [-1000, 1000] ms");
  }
  return c;
}

Intrinsics loadCameraFile(const std::string& path, double* scale, SigmaModel* sensor) {
  const CameraFile c = readCameraFile(path);
  if (c.depth_scale) *scale = *c.depth_scale;
  if (sensor) *sensor = c.sensor;
  return c.K;
}

namespace {

// The depth frames of the sequence, by timestamp: depth.txt's lines, or the PNG files in depth/.
std::vector<std::pair<double, std::string>> depthListing(const std::string& dir) {
  std::vector<std::pair<double, std::string>> listing;
  const fs::path list = fs::path(dir) / "depth.txt";
  if (pathExists(list)) {
    std::ifstream in(list);
    std::string line;
    int lineno = 0;
    while (std::getline(in, line)) {
      ++lineno;
      const auto first = line.find_first_not_of(" \t\r");
      if (first == std::string::npos || line[first] == '#') continue;
      std::istringstream ss(line);
      double t;
      std::string file;
      if (!(ss >> t >> file))
        throw ConfigError(list.string(), "line " + std::to_string(lineno), "\"" + line + "\"", "'timestamp depth/<file>.png'");
      listing.emplace_back(t, (fs::path(dir) / file).string());
    }
  } else if (isDirectory(fs::path(dir) / "depth")) {
    for (const auto& e : fs::directory_iterator(fs::path(dir) / "depth")) {
      if (e.path().extension() != ".png") continue;
      try {
        listing.emplace_back(std::stod(e.path().stem().string()), e.path().string());
      } catch (...) {
        throw ConfigError(e.path().string(), "file name", e.path().filename().string(), "<timestamp>.png");
      }
    }
    std::sort(listing.begin(), listing.end());
  } else {
    throw IoError(dir + ": neither depth.txt nor a depth/ folder found (expected the TUM RGB-D layout)");
  }
  if (listing.empty()) throw IoError(list.string() + ": no depth frames listed");
  return listing;
}

// The motion about a pose: speed and turn rate over the poses a frame period (1/30 s) apart around it.
void motionAt(const std::vector<StampedPose>& poses, int pi, TumFrameEntry& e) {
  int a = pi, b = pi;
  while (a > 0 && poses[pi].timestamp_s - poses[a].timestamp_s < 0.0167) --a;
  while (b + 1 < static_cast<int>(poses.size()) && poses[b].timestamp_s - poses[pi].timestamp_s < 0.0167) ++b;
  const double span = poses[b].timestamp_s - poses[a].timestamp_s;
  if (span > 0) {
    e.speed_mps = (poses[b].T_W_C.translation() - poses[a].T_W_C.translation()).norm() / span;
    e.turn_radps = Eigen::AngleAxisd(poses[b].T_W_C.linear() * poses[a].T_W_C.linear().transpose()).angle() / span;
  }
}

}  // namespace

TumSequence::TumSequence(const std::string& dir, const TumOptions& opt) : dir_(dir), scale_(opt.depth_scale) {
  if (!isDirectory(dir)) throw IoError(dir + ": dataset folder not found (expected a TUM RGB-D sequence folder)");
  if (!(opt.max_time_diff_s > 0)) throw ConfigError(dir, "max_time_diff_s", std::to_string(opt.max_time_diff_s), "a positive tolerance in seconds");
  if (opt.clock_offset_s && !(std::abs(*opt.clock_offset_s) <= 1.0))
    throw ConfigError(dir, "clock_offset_ms", std::to_string(*opt.clock_offset_s * 1000.0), "a clock offset in [-1000, 1000] ms");
  // Intrinsics and the sensor the recording names.
  bool names_pose = false;
  if (opt.camera == "fr1" || opt.camera == "fr2" || opt.camera == "fr3") {
    K_ = tumSensorIntrinsics(opt.camera);
    sensor_ = tumKinectSensor();
    sensor_named_ = names_pose = true;
  } else {
    const std::string cam = opt.camera.empty() ? (fs::path(dir) / "camera.json").string() : opt.camera;
    if (!pathExists(cam))
      throw IoError(cam + ": camera file not found; expected camera.json in the sequence (as `simulate` writes it) or --camera FILE|fr1|fr2|fr3");
    const CameraFile c = readCameraFile(cam);
    K_ = c.K;
    if (c.depth_scale) scale_ = *c.depth_scale;
    sensor_ = c.sensor;
    sensor_named_ = c.names_model;
    names_pose = c.names_pose;
    camera_clock_ms_ = c.clock_offset_ms;
  }
  sensor_named_ = sensor_named_ || !opt.sensor_model.empty();
  names_pose = names_pose || !opt.pose_error.empty();
  if (!sensor_named_ && opt.estimated_sensor) {
    // The recording's own measurement of its noise (and of its poses' error, unless named).
    const SigmaModel named = sensor_;
    sensor_ = *opt.estimated_sensor;
    if (names_pose) {
      sensor_.pose_t_m = named.pose_t_m;
      sensor_.pose_rot_rad = named.pose_rot_rad;
      sensor_.pose_time_s = named.pose_time_s;
    }
    sensor_estimated_ = true;
  }
  applySensorNames(sensor_, opt.sensor_model, opt.pose_error, dir);
  sensor_.near_m = K_.min_depth_m;
  sensor_.far_m = K_.max_depth_m;
  clock_offset_s_ = opt.clock_offset_s;
  // Depth listing.
  const std::vector<std::pair<double, std::string>> listing = depthListing(dir);
  // Poses.
  const fs::path gt = fs::path(dir) / "groundtruth.txt";
  if (!pathExists(gt)) throw IoError(gt.string() + ": ground-truth trajectory not found (expected camera-to-world poses)");
  // Rows with a NaN or non-unit quaternion are left out (counted); frames near them use another
  // pose within the tolerance or are skipped.
  std::vector<StampedPose> poses = readTumTrajectory(gt.string(), &rejected_poses_);
  std::sort(poses.begin(), poses.end(), [](const StampedPose& a, const StampedPose& b) { return a.timestamp_s < b.timestamp_s; });
  int kept = 0;
  for (std::size_t i = static_cast<std::size_t>(std::max(0, opt.first_frame)); i < listing.size(); i += opt.stride) {
    if (opt.max_frames >= 0 && kept >= opt.max_frames) break;
    TumFrameEntry e;
    e.timestamp_s = listing[i].first;
    e.depth_file = listing[i].second;
    int pi = -1;
    if (clock_offset_s_) {
      // The pose at the depth's own time: interpolated at the stamp plus the offset.
      const double t = e.timestamp_s + *clock_offset_s_;
      pi = nearestPose(poses, t, opt.max_time_diff_s);
      if (pi >= 0 && interpolatePose(poses, t, 2.0 * opt.max_time_diff_s, e.pose.T_W_C)) {
        e.pose.timestamp_s = t;
        e.pose_dt_s = 0;
      } else {
        pi = -1;
      }
    } else {
      pi = nearestPose(poses, e.timestamp_s, opt.max_time_diff_s);
      if (pi >= 0) {
        e.pose = poses[pi];
        e.pose_dt_s = std::abs(poses[pi].timestamp_s - e.timestamp_s);
      }
    }
    if (pi < 0) {
      skipped_.push_back({listing[i].first, listing[i].second, "no valid pose within " + std::to_string(opt.max_time_diff_s) + " s"});
      continue;
    }
    motionAt(poses, pi, e);  // the motion there
    frames_.push_back(e);
    ++kept;
  }
  track_ = std::move(poses);
  if (frames_.empty()) throw IoError(dir + ": no depth frame has a pose within the tolerance (" + std::to_string(skipped_.size()) + " skipped)");
}

std::string TumSequence::name() const {
  fs::path p = fs::path(dir_);
  if (p.filename().empty()) p = p.parent_path();
  return p.filename().string();
}

Frame TumSequence::read(int i) const {
  const TumFrameEntry& e = frames_.at(static_cast<std::size_t>(i));
  const Gray16Image img = readPng16(e.depth_file);
  if (img.width_px != K_.width_px || img.height_px != K_.height_px)
    throw IoError(e.depth_file + ": image is " + std::to_string(img.width_px) + "x" + std::to_string(img.height_px) +
                  "; expected " + std::to_string(K_.width_px) + "x" + std::to_string(K_.height_px) + " like the camera");
  Frame f;
  f.index = i;
  f.timestamp_s = e.timestamp_s;
  f.T_W_C = e.pose.T_W_C;
  f.K = K_;
  f.sensor = withMotion(sensor_, e.speed_mps, e.turn_radps);
  f.depth = DepthImage(img.width_px, img.height_px);
  const double inv = 1.0 / scale_;
  for (std::size_t p = 0; p < img.pixels.size(); ++p) {
    const double z = img.pixels[p] * inv;
    f.depth.depth_m[p] = (img.pixels[p] != 0 && K_.inRange(static_cast<float>(z))) ? static_cast<float>(z) : kInvalidDepth;
  }
  return f;
}

}  // namespace mabdi
