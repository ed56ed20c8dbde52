#include "harness/run/frame_source.hpp"

#include <cstdio>
#include <iostream>

#include "calib/calibration.hpp"
#include "core/errors.hpp"
#include "harness/outputs/export.hpp"
#include "harness/config/suite.hpp"
#include "scene/scene.hpp"
#include "scene/tum_reader.hpp"
#include "sensor/depth_sensor.hpp"

namespace mabdi {
namespace {

class SimFrameSource : public FrameSource {
 public:
  SimFrameSource(const RunSpec& run) : spec_(loadScene(run.scene)) {
    frames_ = run.frames > 0 ? run.frames : spec_.frames;
    poses_ = spec_.poses(frames_);
    frames_ = static_cast<int>(poses_.size());
    scene_ = std::make_unique<SimScene>(spec_, frames_);
    NoiseParams np;
    np.model = parseNoiseModel(run.noise, run.name);
    paramsFromJson(np.structured_light, run.structured_light, run.name + ": structured_light");
    np.structured_light.validate(run.name + ": structured_light");
    sl_ = np.structured_light;
    noise_name_ = run.noise;
    sensor_ = std::make_unique<DepthSensor>(scene_->rays(), spec_.K, np, run.seed);
    pose_noise_ = run.pose_noise;
    // A clock offset needs real time: a synthetic trajectory's stamps (frame / 30 s) say nothing of
    // how fast a camera would move, so it carries none (a twin's recorded trajectory does).
    if (spec_.trajectory.type != "tum") pose_noise_.time_s = 0;
    if (!pose_noise_.enabled()) pose_noise_.model = "none";
    handed_ = perturbPoses(poses_, pose_noise_, run.seed);
  }
  int numFrames() const override { return frames_; }
  Frame frame(int k, std::vector<Vec3f>* true_points_W) override {
    scene_->setFrame(k);
    // Rendered from the true pose, handed over with the perturbed one (and its error's sigma).
    Frame f = sensor_->capture(k, poses_[k], true_points_W);
    f.T_W_C = handed_[k];
    f.sensor.pose_t_m = poseErrorSigma(pose_noise_, pose_noise_.t_m, k);
    f.sensor.pose_rot_rad = poseErrorSigma(pose_noise_, pose_noise_.rot_rad, k);
    f.sensor.pose_time_s = pose_noise_.time_s;
    if (pose_noise_.time_s > 0 && k > 0 && k + 1 < static_cast<int>(poses_.size())) {
      // The clock's share, as a recording's: the camera's motion times the time's sigma.
      const Isometry3d rel = poses_[k - 1].T_W_C.inverse() * poses_[k + 1].T_W_C;
      const double span = poses_[k + 1].timestamp_s - poses_[k - 1].timestamp_s;
      if (span > 0) f.sensor = withMotion(f.sensor, rel.translation().norm() / span, Eigen::AngleAxisd(rel.linear()).angle() / span);
    }
    return f;
  }
  const Intrinsics& intrinsics() const override { return spec_.K; }
  json describe() const override {
    json motions = json::array();
    for (const auto& m : scene_->motionSpans())
      motions.push_back({{"object", m.object}, {"first_frame", m.first_frame}, {"last_frame", m.last_frame}});
    json noise_params = nullptr;
    if (noise_name_ == "structured_light") noise_params = paramsToJson(sl_);
    return {{"scene", spec_.name}, {"scene_file", spec_.file}, {"dataset", nullptr}, {"noise", noise_name_},
            {"noise_params", noise_params},
            {"pose_error", poseErrorJson()},
            {"sensor", sigmaModelJson(sensor_->sigmaModel())},
            {"sensor_source", "simulated"},
            {"camera", cameraJson(spec_.K, kTumDepthScale)}, {"trajectory", spec_.trajectory.type}, {"motions", motions}};
  }
  const SceneSpec* scene() const override { return &spec_; }
  std::vector<int> eventFrames() const override { return scene_->eventFrames(); }
  bool simulated() const override { return true; }
  SigmaModel sensor() const override { return sensor_->sigmaModel(); }
  TriangleMesh surfaceAt(int k) const override { return scene_->surfaceAt(k); }
  std::vector<Isometry3d> poses() const override { return handed_; }
  std::vector<Isometry3d> truePoses() const override {
    std::vector<Isometry3d> out;
    for (const auto& p : poses_) out.push_back(p.T_W_C);
    return out;
  }

 private:
  // The pose error's model and, per frame, how far the handed-over pose is from the true one.
  json poseErrorJson() const {
    if (!pose_noise_.enabled()) return nullptr;
    json off = json::array();
    for (std::size_t k = 0; k < handed_.size(); ++k) {
      const Isometry3d d = poses_[k].T_W_C.inverse() * handed_[k];
      off.push_back({{"t_mm", d.translation().norm() * 1000.0},
                     {"rot_deg", Eigen::AngleAxisd(d.linear()).angle() * 180.0 / SigmaModel::kPi}});
    }
    return {{"model", pose_noise_.model}, {"t_mm", pose_noise_.t_m * 1000.0},
            {"rot_deg", pose_noise_.rot_rad * 180.0 / SigmaModel::kPi}, {"time_ms", pose_noise_.time_s * 1000.0},
            {"clock_offset_ms", pose_noise_.clock_offset_s * 1000.0}, {"frames", off}};
  }
  SceneSpec spec_;
  PoseErrorParams pose_noise_;
  std::vector<Isometry3d> handed_;
  int frames_ = 0;
  std::vector<StampedPose> poses_;
  std::unique_ptr<SimScene> scene_;
  std::unique_ptr<DepthSensor> sensor_;
  std::string noise_name_;
  StructuredLightParams sl_;
};

// What a recorded run's sensor and clock come from: named (camera file, preset, options),
// measured from the frames (calib/calibration.hpp), or neither (--no-calibrate: the floor).
struct RecordingSetup {
  TumOptions opt;
  std::optional<SensorCalibration> calibration;
  bool calibration_cached = false;
  std::string clock_source;  // "calibration" | "camera" | "option" | "" (nearest pose)
};

RecordingSetup recordingSetup(const RunSpec& run, TumOptions opt) {
  RecordingSetup s;
  const TumSequence probe(run.dataset, opt);  // the listing and poses only: no frame is read
  if (!probe.sensorNamed() && run.calibrate) {
    s.calibration = calibrateDataset(run.dataset, run.camera, {}, true, &s.calibration_cached);
    opt.estimated_sensor = s.calibration->model();
    if (auto off = s.calibration->clockOffset()) {
      opt.clock_offset_s = *off;
      s.clock_source = "calibration";
    }
    const SigmaModel m = s.calibration->model();
    char buf[256];
    std::snprintf(buf, sizeof buf, "sigma(1/2/3 m) %.2f/%.2f/%.2f mm (lateral %.2f px), pose error %.2f mm, %.3f deg, %.1f ms, ",
                  m.axialOnly(1) * 1000, m.axialOnly(2) * 1000, m.axialOnly(3) * 1000, s.calibration->noise.lateral_px, m.pose_t_m * 1000,
                  m.pose_rot_rad * 180 / SigmaModel::kPi, m.pose_time_s * 1000);
    std::cerr << "calibrate: " << run.dataset << (s.calibration_cached ? " (cached)" : "") << ": " << buf << "clock offset "
              << (opt.clock_offset_s ? std::to_string(*opt.clock_offset_s * 1000) + " ms" : std::string("none (no clear peak)")) << "\n";
  } else if (!probe.sensorNamed()) {
    std::cerr << "warning: " << run.dataset << ": no sensor model named and calibration off (--no-calibrate): "
              << "MABDI's sensor.model auto takes this recording as noise-free (its floor only)\n";
  }
  if (probe.cameraClockOffsetMs()) {
    opt.clock_offset_s = *probe.cameraClockOffsetMs() / 1000.0;
    s.clock_source = "camera";
  }
  if (run.clock_offset_ms) {
    opt.clock_offset_s = *run.clock_offset_ms / 1000.0;
    s.clock_source = "option";
  }
  s.opt = opt;
  return s;
}

class TumFrameSource : public FrameSource {
 public:
  TumFrameSource(const RunSpec& run, const TumOptions& opt) : setup_(recordingSetup(run, opt)), seq_(run.dataset, setup_.opt) {}
  int numFrames() const override { return static_cast<int>(seq_.frames().size()); }
  Frame frame(int k, std::vector<Vec3f>*) override { return seq_.read(k); }
  std::vector<Isometry3d> poses() const override {
    std::vector<Isometry3d> out;
    for (const auto& f : seq_.frames()) out.push_back(f.pose.T_W_C);
    return out;
  }
  std::vector<Isometry3d> truePoses() const override { return poses(); }
  const Intrinsics& intrinsics() const override { return seq_.intrinsics(); }
  SigmaModel sensor() const override { return seq_.sensor(); }
  json describe() const override {
    json skipped = json::array();
    for (const auto& s : seq_.skipped()) skipped.push_back({{"timestamp_s", s.timestamp_s}, {"file", s.depth_file}, {"reason", s.reason}});
    const std::string source = seq_.sensorEstimated() ? "estimated" : seq_.sensorNamed() ? "named" : "none";
    json clock = nullptr;
    if (seq_.clockOffset()) clock = {{"ms", *seq_.clockOffset() * 1000.0}, {"source", setup_.clock_source}};
    return {{"scene", nullptr}, {"dataset", seq_.dir()}, {"format", "tum"}, {"noise", "recorded"},
            {"camera", cameraJson(seq_.intrinsics(), seq_.depthScale())},
            {"sensor", sigmaModelJson(seq_.sensor())},
            {"sensor_source", source},
            {"calibration", setup_.calibration ? setup_.calibration->toJson() : json(nullptr)},
            {"clock_offset", clock},
            {"frames_skipped", seq_.skipped().size()}, {"skipped", skipped},
            {"poses_rejected", seq_.rejectedPoses().size()}, {"rejected_poses", seq_.rejectedPoses()}};
  }

 private:
  RecordingSetup setup_;
  TumSequence seq_;
};

}  // namespace

std::unique_ptr<FrameSource> makeFrameSource(const RunSpec& run) {
  if (!run.dataset.empty()) {
    TumOptions opt;
    opt.first_frame = run.first_frame;
    opt.stride = run.stride;
    opt.max_frames = run.frames;
    opt.camera = run.camera;
    opt.sensor_model = run.sensor_model;
    opt.pose_error = run.pose_error;
    return std::make_unique<TumFrameSource>(run, opt);
  }
  return std::make_unique<SimFrameSource>(run);
}

}  // namespace mabdi
