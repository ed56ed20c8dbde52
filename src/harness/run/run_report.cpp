// A run's report (results/README.md): the run block, the sensor's times, every method's frames and
// summary (with its dynamics over the frames of motion), the status and the wall time's division.
#include <algorithm>
#include <functional>
#include <numeric>

#include "harness/outputs/report.hpp"
#include "harness/run/run_state.hpp"

namespace mabdi::run_detail {
namespace {

// Over the frames of motion, from the third frame of each object's motion on (the first two are
// the method's to catch up): medians of stale faces, moving-object faces, missing surface, and the
// two ratios of the moving-object targets; and the same figures at the last frame.
json dynamicsSummary(const json& frames, const json& motions) {
  if (frames.empty() || !(frames.back().contains("stale_faces") || frames.back().contains("missing_area_m2"))) return nullptr;
  std::vector<char> in_motion;
  for (const auto& m : motions)
    for (int k = m["first_frame"].get<int>() + 2; k <= m["last_frame"].get<int>(); ++k) {
      if (k >= static_cast<int>(in_motion.size())) in_motion.resize(k + 1, 0);
      in_motion[k] = 1;
    }
  auto median = [&](const std::function<std::optional<double>(const json&)>& get) -> json {
    std::vector<double> v;
    for (const auto& f : frames) {
      const int k = f["frame"].get<int>();
      if (k >= static_cast<int>(in_motion.size()) || !in_motion[k]) continue;
      if (auto x = get(f)) v.push_back(*x);
    }
    return v.empty() ? json(nullptr) : json(percentile(v, 0.5));
  };
  auto field = [](const char* key) {
    return [key](const json& f) -> std::optional<double> {
      if (!f.contains(key)) return std::nullopt;
      return f[key].get<double>();
    };
  };
  auto ratio = [](const char* num, const char* den) {
    return [num, den](const json& f) -> std::optional<double> {
      if (!f.contains(num) || !f.contains(den) || !(f[den].get<double>() > 0)) return std::nullopt;
      return f[num].get<double>() / f[den].get<double>();
    };
  };
  json out = json::object();
  int n_motion = 0;
  for (char c : in_motion) n_motion += c;
  out["motion_frames"] = n_motion;
  for (const char* k : {"stale_faces", "stale_faces_in_view", "moving_faces", "missing_area_m2", "visible_area_m2", "moving_missing_area_m2",
                        "moving_visible_area_m2"}) {
    if (!frames.back().contains(k)) continue;
    out[std::string(k) + "_motion_median"] = median(field(k));
    out[std::string(k) + "_end"] = frames.back()[k];
  }
  if (frames.back().contains("moving_faces")) out["stale_per_moving_face_motion_median"] = median(ratio("stale_faces", "moving_faces"));
  if (frames.back().contains("moving_visible_area_m2"))
    out["moving_missing_share_motion_median"] = median(ratio("moving_missing_area_m2", "moving_visible_area_m2"));
  return out;
}
json runBlock(const RunState& st) {
  const RunSpec& run = st.run;
  json b = st.source->describe();
  b["name"] = run.name;
  b["frames"] = st.n;
  b["frames_read"] = st.n_read;
  b["seed"] = run.seed;
  b["events"] = st.source->eventFrames();
  b["stale_faces"] = {{"enabled", st.stale}, {"distance_m", run.stale_distance_m}, {"max_samples", run.stale_max_samples}};
  if (run.stale_distance_sigmas > 0) b["stale_faces"]["distance_sigmas"] = run.stale_distance_sigmas;
  b["missing_surface"] = {{"enabled", st.missing}, {"distance_m", run.stale_distance_m},
                          {"spacing_m", run.missing_spacing_m}, {"max_samples", run.missing_max_samples},
                          {"surface_samples", st.scene_truth && st.missing ? json(st.scene_truth->numSamples()) : json(nullptr)},
                          {"observe_s", st.truth_observe_ms / 1000.0}};
  if (run.layers) b["layers"] = {{"every", run.layers_every}, {"stride_px", run.layers_stride_px}, {"window_m", run.layers_window_m}};
  const QualityParams& qp = st.qp;
  b["quality"] = {{"enabled", qp.enabled}, {"taus_m", qp.taus_m}, {"sigmas", qp.sigmas}, {"every", qp.every},
                  {"reference_points", st.ref_end.size()}, {"max_samples", qp.max_samples}, {"max_reference", qp.max_reference}};
  return b;
}

// One method's block: its frames and their summary; its map is released.
json methodBlock(MethodRun& mr, const json& run_block) {
  // The median crack pixels per frame, for methods that count them (MABDI).
  const json frames = mr.frames.toJson();
  std::vector<double> cracks, layers;
  for (const auto& f : frames) {
    if (f.contains("crack_pixels")) cracks.push_back(f["crack_pixels"].get<double>());
    if (f.contains("layers")) layers.push_back(f["layers"].get<double>());
  }
  auto median = [](const std::vector<double>& v) { return v.empty() ? json(nullptr) : json(percentile(v, 0.5)); };
  json summary = {{"vertices", optionalCount(mr.last.vertices)},
                  {"faces", optionalCount(mr.last.faces)},
                  {"voxels", optionalCount(mr.last.voxels)},
                  {"nodes", optionalCount(mr.last.nodes)},
                  {"map_bytes", mr.last.map_bytes},
                  {"index_bytes", mr.last.index_bytes},
                  {"frame_ms_median", mr.frame_ms.empty() ? json(nullptr) : json(percentile(mr.frame_ms, 0.5))},
                  {"frame_ms_p95", mr.frame_ms.empty() ? json(nullptr) : json(percentile(mr.frame_ms, 0.95))},
                  {"total_s", (mr.total_ms + mr.finish_ms) / 1000.0},
                  {"finish_ms", mr.finish_ms},
                  {"frames_done", mr.frame_ms.size()},
                  {"crack_pixels_median", median(cracks)},
                  {"layers_median", median(layers)},
                  {"layers_mean", layers.empty() ? json(nullptr) : json(std::accumulate(layers.begin(), layers.end(), 0.0) / layers.size())},
                  {"layers_end", layers.empty() ? json(nullptr) : json(layers.back())},
                  {"mesh_file", mr.mesh_file.empty() ? json(nullptr) : json(mr.mesh_file)},
                  {"dynamics", dynamicsSummary(frames, run_block.value("motions", json::array()))},
                  {"quality", mr.quality}};
  json params = mr.mapper ? mr.mapper->params() : mr.spec.params;
  json out = {{"method", mr.spec.method},
              {"params", params},
              {"status", mr.status},
              {"error", mr.error.empty() ? json(nullptr) : json(mr.error)},
              {"frames", frames},
              {"summary", summary}};
  mr.mapper.reset();
  return out;
}

// The frame loop: the sensor, the methods' integrate(), and what is measured between frames (scene
// truth, quality every K frames, the progression's pictures, records); then the end of the run.
json wallTimes(const RunState& st, double end_s) {
  double sensor_s = 0, methods_s = 0;
  for (double ms : st.sensor_ms) sensor_s += ms / 1000.0;
  for (const auto& mr : st.methods) methods_s += mr.total_ms / 1000.0;
  const EndTimes& t = st.end_t;
  return {{"setup", st.setup_s},
          {"frames", st.frames_s},
          {"frames_sensor", sensor_s},
          {"frames_methods", methods_s},
          {"frames_other", std::max(0.0, st.frames_s - sensor_s - methods_s)},
          {"finish", t.finish_s},
          {"export", t.export_s},
          {"quality", t.quality_s},
          {"pictures_final", t.pictures_s},
          {"end_other", std::max(0.0, end_s - t.finish_s - t.export_s - t.quality_s - t.pictures_s)},
          {"total", msSince(st.wall0) / 1000.0}};
}

}  // namespace

json runReport(RunState& st) {
  json report;
  report["schema"] = kReportSchema;
  const json run_block = runBlock(st);
  report["run"] = run_block;
  report["pictures"] = st.pictures->report();
  report["context"] = reportContext(st.opt.threads);
  const std::vector<double>& sensor_ms = st.sensor_ms;
  report["sensor"] = {{"frame_ms_median", percentile(sensor_ms, 0.5)},
                      {"frame_ms_p95", percentile(sensor_ms, 0.95)},
                      {"total_s", std::accumulate(sensor_ms.begin(), sensor_ms.end(), 0.0) / 1000.0},
                      {"frame_ms", sensor_ms}};
  json mj = json::object();
  for (auto& mr : st.methods) mj[mr.spec.label] = methodBlock(mr, run_block);
  report["methods"] = mj;
  report["status"] = "ok";
  for (auto& mr : st.methods)
    if (mr.status != "ok") report["status"] = "failed";
  if (!st.input_error.empty()) report["error"] = st.input_error;
  if (st.interrupted_at >= 0) {
    report["status"] = "interrupted";
    report["error"] = st.interrupt_note;
  }
  report["wall_s"] = wallTimes(st, msSince(st.end0) / 1000.0);
  return report;
}

}  // namespace mabdi::run_detail
