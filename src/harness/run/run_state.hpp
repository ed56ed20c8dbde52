#pragma once
// Private to the run loop's files (runner.cpp: a run's stages; run_report.cpp: its report): what
// one run holds from its plan to its outputs.
#include <chrono>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/json_util.hpp"
#include "core/mapper.hpp"
#include "core/timing.hpp"
#include "harness/run/frame_source.hpp"
#include "harness/outputs/pictures.hpp"
#include "harness/figures/quality.hpp"
#include "harness/run/runner.hpp"
#include "harness/figures/scene_truth.hpp"
#include "harness/config/suite.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi::run_detail {

inline json optionalCount(const std::optional<std::size_t>& v) { return v ? json(*v) : json(nullptr); }

// One method's frame records. All but the last are kept packed (MessagePack, about 300 bytes
// against 2 kB as JSON objects), so that a long run's log does not grow its process by 2 MB per
// 1,000 frames; the last stays a JSON object that the frame's later measurements add to.
class FrameLog {
 public:
  void push_back(json rec) {
    if (has_last_) packed_.push_back(json::to_msgpack(last_));
    last_ = std::move(rec);
    has_last_ = true;
  }
  json& back() { return last_; }
  bool empty() const { return !has_last_; }
  json toJson() const {
    json all = json::array();
    for (const auto& p : packed_) all.push_back(json::from_msgpack(p));
    if (has_last_) all.push_back(last_);
    return all;
  }

 private:
  std::vector<std::vector<std::uint8_t>> packed_;
  json last_;
  bool has_last_ = false;
};
struct MethodRun {
  MethodSpec spec;
  std::unique_ptr<Mapper> mapper;
  std::string status = "ok";
  std::string error;
  FrameLog frames;
  std::vector<double> frame_ms;
  double total_ms = 0;
  double finish_ms = 0;
  MapStats last;
  std::string mesh_file;
  json quality = nullptr;
};
struct EndTimes {
  double finish_s = 0, export_s = 0, quality_s = 0, pictures_s = 0;
};

// One run, from its plan to its report.
struct RunState {
  RunState(const RunSpec& r, const RunOptions& o, int index, int count)
      : run(r), opt(o), run_index(index), run_count(count), run_dir(std::filesystem::path(o.out_dir) / r.name),
        qp(r.quality), cloud(r.quality.spacing_m()) {}
  const RunSpec& run;
  const RunOptions& opt;
  int run_index, run_count;
  std::filesystem::path run_dir;
  Clock::time_point wall0 = Clock::now();
  // The plan (planRun).
  std::unique_ptr<FrameSource> source;
  int n = 0;  // the source's frames
  std::vector<Isometry3d> true_poses;
  std::size_t budget = 0;  // per method: map and index bytes
  std::vector<MethodRun> methods;
  const QualityParams& qp;
  bool tty = false, sim_quality = false, stale = false, missing = false;
  ReferenceCloud cloud;
  std::vector<Vec3f> truth_points;
  std::unique_ptr<SceneTruth> scene_truth;  // stale faces and missing surface
  std::unique_ptr<RunPictures> pictures;
  // The frames (runFrames).
  std::vector<double> sensor_ms;
  double truth_observe_ms = 0;  // the scene truth's per-frame set-up, shared by the methods
  int n_read = 0;               // frames read: n unless a frame could not be read
  std::string input_error;
  int interrupted_at = -1;      // the first frame not integrated after an interrupt
  std::string interrupt_note;
  double setup_s = 0, frames_s = 0;
  // The end (prepareEnd, then finishMethod, measureQuality, drawFinalPictures per method).
  Clock::time_point end0;
  std::vector<Vec3f> ref_end;
  std::unique_ptr<RayScene> truth_rays;
  EndTimes end_t;
};

/// The run's report (run_report.cpp): its run block, every method's frames and summary, the wall
/// time's division. The methods' maps are released.
json runReport(RunState& st);

}  // namespace mabdi::run_detail
