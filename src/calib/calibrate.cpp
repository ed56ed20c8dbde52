// The calibration's stages in order, its report and its cache (calib/calibration.hpp).
#include <tbb/parallel_for.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>

#include "calib/calibration.hpp"
#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/hash.hpp"
#include "scene/tum_reader.hpp"

namespace mabdi {
namespace fs = std::filesystem;

namespace {

constexpr const char* kVersion = "calibration 8";
constexpr double kRadToDeg = 180.0 / SigmaModel::kPi;

std::string fmt(double v, const char* f = "%.6g") {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

}  // namespace

SigmaModel SensorCalibration::model() const {
  SigmaModel m;
  m.kind = SigmaModel::Kind::kCoefficients;
  m.c0_m = noise.c0_m;
  m.c2_per_m = noise.c2_per_m;
  m.z0_m = noise.z0_m;
  m.lateral_rad = fx_ > 0 ? noise.lateral_px / fx_ : 0.0;
  m.pose_t_m = pose.map_t_m;
  m.pose_rot_rad = pose.map_rot_rad;
  m.pose_time_s = pose.time_s;
  return m;
}

std::optional<double> SensorCalibration::clockOffset() const {
  if (!clock.clear_peak) return std::nullopt;
  return clock.peak_ms / 1000.0;
}

json SensorCalibration::confidenceJson() const {
  json extrapolated = json::array();
  for (int z : {1, 2, 3})
    if (z < noise.z_min_m || z > noise.z_max_m) extrapolated.push_back(std::to_string(z));
  json bins = json::array();
  for (const auto& b : noise.bins)
    bins.push_back({{"z_m", b.z_m}, {"sigma_m", b.sigma_m}, {"measured_m", b.measured_m}, {"windows", b.windows}, {"residuals", b.residuals}});
  json curve = json::array();
  for (const auto& [ms, a] : clock.curve) curve.push_back({ms, a});
  json gaps_json = json::array();
  for (const auto& g : pose.gaps) gaps_json.push_back({{"frames", g.frames}, {"median_overlap", g.median_overlap}, {"pairs", g.pairs}});
  return {{"depth_range_m", {noise.z_min_m, noise.z_max_m}},
        {"extrapolated", extrapolated},
        {"fit_rms_rel", noise.fit_rms_rel},
        {"lateral_px", noise.lateral_px},
        {"windows", noise.windows},
        {"bins", bins},
        {"angle",
         {{"bins_deg", {"0-30", "30-45", "45-60", "60-75"}},
          {"sigma_over_model", noise.angle_ratio},
          {"windows", noise.angle_windows},
          {"angle_term_supported", noise.angle_term_supported},
          {"angle_term", "not in the model (coefficients): reported only"}}},
        {"clock",
         {{"clear_peak", clock.clear_peak},
          {"peak_ms", clock.peak_ms},
          {"peak_agreement", clock.peak_agreement},
          {"agreement_at_zero", clock.agreement_at_zero},
          {"prominence", clock.prominence},
          {"width_ms", clock.width_ms},
          {"pairs", clock.pairs},
          {"curve", curve}}},
        {"pose",
         {{"t_mm", pose.t_m * 1000.0},
          {"rot_deg", pose.rot_rad * kRadToDeg},
          {"model", pose.walk ? "walk" : "white"},
          {"walk_step_t_mm", pose.walk_t_m * 1000.0},
          {"walk_step_rot_deg", pose.walk_rot_rad * kRadToDeg},
          {"t_per_m", pose.t_per_move},
          {"rot_per_rad", pose.rot_per_turn},
          {"t_per_rad_m", pose.t_per_turn},
          {"timing_t_ms", pose.time_t_s * 1000.0},
          {"timing_rot_ms", pose.time_rot_s * 1000.0},
          {"turnover_frames", pose.turnover_frames},
          {"turnover_s", pose.turnover_s},
          {"map_t_mm", pose.map_t_m * 1000.0},
          {"map_rot_deg", pose.map_rot_rad * kRadToDeg},
          {"time_ms", pose.time_s * 1000.0},
          {"gaps", gaps_json},
          {"excess_mm2", pose.excess_var_m2 * 1e6},
          {"pairs", pose.pairs},
          {"samples", pose.samples}}}};
}

json SensorCalibration::toJson() const {
  const SigmaModel m = model();
  json at = json::object();
  for (int z : {1, 2, 3}) at[std::to_string(z)] = noise.at(z);
  json steps = json::object();
  for (int z : {1, 2, 3}) steps[std::to_string(z)] = quantisation.stepAt(z) * 1000.0;
  json gaps = json::array();
  for (const auto& [z, g] : quantisation.gap_by_depth) gaps.push_back({{"z_m", z}, {"step_mm", g * 1000.0}});
  json j = {
      {"sensor_model", "coefficients"},
      {"sensor_c0_m", m.c0_m},
      {"sensor_c2_per_m", m.c2_per_m},
      {"sensor_z0_m", m.z0_m},
      {"sensor_lateral_px", noise.lateral_px},
      {"pose_error", fmt(pose.map_t_m * 1000.0, "%.4g") + "," + fmt(pose.map_rot_rad * kRadToDeg, "%.4g") + "," +
                         fmt(pose.time_s * 1000.0, "%.4g")},
      {"clock_offset_ms", clock.clear_peak ? json(clock.peak_ms) : json(nullptr)},
      {"sigma_m_at_depth", at},
      {"confidence", confidenceJson()},
      {"quantisation",
       {{"detected", quantisation.detected},
        {"inverse_step_per_m", quantisation.inverse_step_per_m},
        {"depth_step_mm_at_depth", steps},
        {"png_step_mm", quantisation.png_step_m * 1000.0},
        {"value_step_units", quantisation.value_step_units},
        {"gap_by_depth", gaps}}},
      {"invalid_share", quantisation.invalid_share},
      {"calibration", {{"version", kVersion}, {"key", key}, {"frames", frames_used}, {"seconds", seconds}, {"fx", fx_}}}};
  return j;
}

namespace {

// The cache's reading of a report back: what model() and clockOffset() need, and the report.
SensorCalibration fromJson(const json& j) {
  SensorCalibration c;
  c.noise.c0_m = j.at("sensor_c0_m").get<double>();
  c.noise.c2_per_m = j.at("sensor_c2_per_m").get<double>();
  c.noise.z0_m = j.at("sensor_z0_m").get<double>();
  c.noise.lateral_px = j.at("sensor_lateral_px").get<double>();
  c.fx_ = j.at("calibration").at("fx").get<double>();
  const json& conf = j.at("confidence");
  c.noise.z_min_m = conf.at("depth_range_m").at(0).get<double>();
  c.noise.z_max_m = conf.at("depth_range_m").at(1).get<double>();
  c.noise.fit_rms_rel = conf.at("fit_rms_rel").get<double>();
  c.noise.lateral_px = conf.at("lateral_px").get<double>();
  c.noise.windows = conf.at("windows").get<int>();
  for (const auto& b : conf.at("bins"))
    c.noise.bins.push_back({b.at("z_m").get<double>(), b.at("sigma_m").get<double>(), b.at("measured_m").get<double>(), b.at("windows").get<int>(),
                            b.at("residuals").get<std::size_t>()});
  const json& a = conf.at("angle");
  c.noise.angle_ratio = a.at("sigma_over_model").get<std::vector<double>>();
  c.noise.angle_windows = a.at("windows").get<std::vector<int>>();
  c.noise.angle_term_supported = a.at("angle_term_supported").get<bool>();
  const json& k = conf.at("clock");
  c.clock.clear_peak = k.at("clear_peak").get<bool>();
  c.clock.peak_ms = k.at("peak_ms").get<double>();
  c.clock.peak_agreement = k.at("peak_agreement").get<double>();
  c.clock.agreement_at_zero = k.at("agreement_at_zero").get<double>();
  c.clock.prominence = k.at("prominence").get<double>();
  c.clock.width_ms = k.at("width_ms").get<double>();
  c.clock.pairs = k.at("pairs").get<int>();
  for (const auto& x : k.at("curve")) c.clock.curve.emplace_back(x.at(0).get<double>(), x.at(1).get<double>());
  const json& po = conf.at("pose");
  c.pose.t_m = po.at("t_mm").get<double>() / 1000.0;
  c.pose.rot_rad = po.at("rot_deg").get<double>() / kRadToDeg;
  c.pose.walk = po.at("model").get<std::string>() == "walk";
  c.pose.walk_t_m = po.at("walk_step_t_mm").get<double>() / 1000.0;
  c.pose.walk_rot_rad = po.at("walk_step_rot_deg").get<double>() / kRadToDeg;
  c.pose.excess_var_m2 = po.at("excess_mm2").get<double>() / 1e6;
  c.pose.t_per_move = po.at("t_per_m").get<double>();
  c.pose.rot_per_turn = po.at("rot_per_rad").get<double>();
  c.pose.t_per_turn = po.at("t_per_rad_m").get<double>();
  c.pose.time_t_s = po.at("timing_t_ms").get<double>() / 1000.0;
  c.pose.time_rot_s = po.at("timing_rot_ms").get<double>() / 1000.0;
  c.pose.turnover_frames = po.at("turnover_frames").get<int>();
  c.pose.turnover_s = po.at("turnover_s").get<double>();
  c.pose.map_t_m = po.at("map_t_mm").get<double>() / 1000.0;
  c.pose.map_rot_rad = po.at("map_rot_deg").get<double>() / kRadToDeg;
  c.pose.time_s = po.at("time_ms").get<double>() / 1000.0;
  for (const auto& g : po.at("gaps")) c.pose.gaps.push_back({g.at("frames").get<int>(), g.at("median_overlap").get<double>(), g.at("pairs").get<int>()});
  c.pose.pairs = po.at("pairs").get<int>();
  c.pose.samples = po.at("samples").get<std::size_t>();
  const json& q = j.at("quantisation");
  c.quantisation.detected = q.at("detected").get<bool>();
  c.quantisation.inverse_step_per_m = q.at("inverse_step_per_m").get<double>();
  c.quantisation.png_step_m = q.at("png_step_mm").get<double>() / 1000.0;
  c.quantisation.value_step_units = q.at("value_step_units").get<double>();
  for (const auto& g : q.at("gap_by_depth")) c.quantisation.gap_by_depth.emplace_back(g.at("z_m").get<double>(), g.at("step_mm").get<double>() / 1000.0);
  c.quantisation.invalid_share = j.at("invalid_share").get<double>();
  const json& cal = j.at("calibration");
  c.key = cal.at("key").get<std::string>();
  c.frames_used = cal.at("frames").get<int>();
  c.seconds = cal.at("seconds").get<double>();
  return c;
}

std::string cacheDir() {
  if (const char* d = std::getenv("MABDI_CACHE_DIR")) return *d ? std::string(d) + "/calibration" : std::string();
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) return std::string(x) + "/mabdi-bench/calibration";
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache/mabdi-bench/calibration";
  return {};
}

}  // namespace

SensorCalibration calibrateFrames(const std::vector<Frame>& frames, const std::vector<StampedPose>& track, const Intrinsics& K,
                                  double depth_scale, const CalibrationParams& p) {
  if (frames.empty()) throw ConfigError("calibrate: no frames; expected at least one depth frame with a pose");
  const auto t0 = std::chrono::steady_clock::now();
  SensorCalibration c;
  c.fx_ = K.fx;
  c.frames_used = static_cast<int>(frames.size());
  // The noise frames: up to max_frames, evenly over the frames.
  std::vector<const DepthImage*> noise_frames;
  const std::size_t n = std::min<std::size_t>(frames.size(), static_cast<std::size_t>(std::max(1, p.max_frames)));
  for (std::size_t i = 0; i < n; ++i) noise_frames.push_back(&frames[i * frames.size() / n].depth);
  c.noise = detail::estimateNoise(noise_frames, K, p);
  c.quantisation = detail::estimateQuantisation(noise_frames, depth_scale);
  detail::applyQuantisationFloor(c.noise, c.quantisation);
  FramePairs fp{&frames, &track, K};
  c.clock = estimateClockOffset(fp, c.noise, p);
  c.pose = estimatePoseError(fp, c.noise, c.clock.clear_peak ? c.clock.peak_ms / 1000.0 : 0.0, p);
  c.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return c;
}

SensorCalibration calibrateDataset(const std::string& dir, const std::string& camera, const CalibrationParams& p, bool use_cache,
                                   bool* from_cache) {
  if (from_cache) *from_cache = false;
  TumOptions opt;
  opt.camera = camera;
  const TumSequence seq(dir, opt);
  const auto& entries = seq.frames();
  // The frames read: all of a short recording; of a long one, 12 runs of 11 consecutive frames.
  std::vector<int> pick;
  const int total = static_cast<int>(entries.size());
  if (total <= 120) {
    for (int i = 0; i < total; ++i) pick.push_back(i);
  } else {
    for (int c = 0; c < 12; ++c) {
      const int start = static_cast<int>(static_cast<long long>(c) * (total - 11) / 11);
      for (int i = start; i < start + 11; ++i)
        if (pick.empty() || i > pick.back()) pick.push_back(i);
    }
  }
  // The key: the calibration's version and parameters, the camera, the listing, the poses and
  // every depth file read.
  Hasher h;
  h.field(kVersion);
  h.field(fmt(p.window_px) + fmt(p.window_stride_px) + fmt(p.bin_m) + fmt(p.max_angle_deg) + fmt(p.pair_stride_px) +
          fmt(p.agreement_tau_m) + fmt(p.clock_range_ms) + fmt(p.clock_step_ms) + fmt(p.min_peak_prominence) + fmt(p.max_frames));
  const bool preset = camera == "fr1" || camera == "fr2" || camera == "fr3";
  const std::string cam_file = camera.empty() ? (fs::path(dir) / "camera.json").string() : camera;
  h.field(preset ? camera : "file");
  if (!preset) h.addFile(cam_file);
  h.addFile((fs::path(dir) / "groundtruth.txt").string());
  for (int i : pick) {
    h.field(fmt(entries[static_cast<std::size_t>(i)].timestamp_s, "%.6f"));
    h.addFile(entries[static_cast<std::size_t>(i)].depth_file);
  }
  const std::string key = h.hex();
  static std::mutex mu;
  static std::map<std::string, SensorCalibration> memo;
  if (use_cache) {
    std::lock_guard<std::mutex> lock(mu);
    if (auto it = memo.find(key); it != memo.end()) {
      if (from_cache) *from_cache = true;
      return it->second;
    }
  }
  const std::string cdir = use_cache ? cacheDir() : std::string();
  const std::string cfile = cdir.empty() ? std::string() : cdir + "/" + key + ".json";
  if (!cfile.empty() && pathExists(cfile)) {
    try {
      SensorCalibration c = fromJson(readJsonFile(cfile));
      if (c.key == key) {
        if (from_cache) *from_cache = true;
        std::lock_guard<std::mutex> lock(mu);
        memo[key] = c;
        return c;
      }
    } catch (const std::exception&) {
      // A damaged cache entry is measured again and written anew.
    }
  }
  std::vector<Frame> frames(pick.size());
  tbb::parallel_for(std::size_t(0), pick.size(), [&](std::size_t k) {
    frames[k] = seq.read(pick[k]);
    frames[k].index = pick[k];
  });
  SensorCalibration c = calibrateFrames(frames, seq.poseTrack(), seq.intrinsics(), seq.depthScale(), p);
  c.key = key;
  if (!cfile.empty()) {
    try {
      std::error_code ec;
      fs::create_directories(cdir, ec);
      if (!ec) writeJsonFileAtomic(cfile, c.toJson());
    } catch (const std::exception&) {
      // No cache where none can be written: the next run measures again.
    }
  }
  std::lock_guard<std::mutex> lock(mu);
  memo[key] = c;
  return c;
}

}  // namespace mabdi
