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

Intrinsics loadCameraFile(const std::string& path, double* scale, SigmaModel* sensor) {
  const json j = readJsonFile(path);
  const JsonObject o(j, path, "");
  o.allowOnly({"width_px", "height_px", "fx", "fy", "cx", "cy", "depth_scale", "min_depth_m", "max_depth_m", "sensor_model",
               "zbuffer_sigma", "sensor_c0_m", "sensor_c2_per_m", "sensor_z0_m", "pose_error"});
  Intrinsics K;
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
    *scale = o.number("depth_scale");
    if (!(*scale > 0)) o.fail("depth_scale", "a positive number of depth units per metre");
  }
  SigmaModel m;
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
  applySensorNames(m, o.string("sensor_model", ""), o.string("pose_error", ""), path);
  if (sensor) *sensor = m;
  return K;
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
  // Intrinsics.
  if (opt.camera == "fr1" || opt.camera == "fr2" || opt.camera == "fr3") {
    K_ = tumSensorIntrinsics(opt.camera);
    sensor_ = tumKinectSensor();
  } else {
    const std::string cam = opt.camera.empty() ? (fs::path(dir) / "camera.json").string() : opt.camera;
    if (!pathExists(cam))
      throw IoError(cam + ": camera file not found; expected camera.json in the sequence (as `simulate` writes it) or --camera FILE|fr1|fr2|fr3");
    K_ = loadCameraFile(cam, &scale_, &sensor_);
  }
  applySensorNames(sensor_, opt.sensor_model, opt.pose_error, dir);
  sensor_.near_m = K_.min_depth_m;
  sensor_.far_m = K_.max_depth_m;
  // Depth listing.
  const std::vector<std::pair<double, std::string>> listing = depthListing(dir);
  const fs::path list = fs::path(dir) / "depth.txt";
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
    const int pi = nearestPose(poses, listing[i].first, opt.max_time_diff_s);
    if (pi < 0) {
      skipped_.push_back({listing[i].first, listing[i].second, "no valid pose within " + std::to_string(opt.max_time_diff_s) + " s"});
      continue;
    }
    TumFrameEntry e;
    e.timestamp_s = listing[i].first;
    e.depth_file = listing[i].second;
    e.pose = poses[pi];
    e.pose_dt_s = std::abs(poses[pi].timestamp_s - e.timestamp_s);
    motionAt(poses, pi, e);  // the motion there
    frames_.push_back(e);
    ++kept;
  }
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
