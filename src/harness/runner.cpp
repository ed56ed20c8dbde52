#include "harness/runner.hpp"


#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <optional>
#include <iostream>
#include <memory>
#include <numeric>
#include <sstream>
#include <thread>

#include "core/errors.hpp"
#include "core/interrupt.hpp"
#include "core/process.hpp"
#include "core/timing.hpp"
#include "harness/frame_source.hpp"
#include "harness/isolate.hpp"
#include "harness/merge.hpp"
#include "harness/pictures.hpp"
#include "harness/quality.hpp"
#include "sensor/ray_scene.hpp"
#include "harness/registry.hpp"
#include "harness/report.hpp"
#include "harness/scene_truth.hpp"
#include "harness/sysinfo.hpp"

namespace mabdi {
namespace fs = std::filesystem;
namespace {


json optionalCount(const std::optional<std::size_t>& v) { return v ? json(*v) : json(nullptr); }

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

// The scene-truth figures of one method's map at frame k, into its last frame record (untimed).
void recordSceneTruth(MethodRun& mr, const SceneTruth& truth, bool stale, bool missing,
                      const std::vector<SceneObject>& objects, int k) {
  if (mr.status != "ok" || mr.frames.empty()) return;
  try {
    const auto t0 = Clock::now();
    const SceneTruthFigures tf = truth.measure(mr.mapper->extractMesh());
    json& rec = mr.frames.back();
    if (stale) {
      rec["stale_faces"] = tf.stale_faces;
      rec["stale_faces_tested"] = tf.faces_tested;
      rec["stale_faces_in_view"] = tf.stale_faces_in_view;
      if (truth.hasMovingObjects()) rec["moving_faces"] = tf.moving_faces;
    }
    if (missing) {
      rec["visible_area_m2"] = tf.visible_area_m2;
      rec["missing_area_m2"] = tf.missing_area_m2;
      rec["missing_samples_tested"] = tf.samples_tested;
      json by_obj = json::object();
      for (std::size_t o = 0; o < tf.missing_by_object_m2.size(); ++o)
        if (tf.missing_by_object_m2[o] > 0) by_obj[objects[o].name] = tf.missing_by_object_m2[o];
      rec["missing_by_object_m2"] = by_obj;
      if (truth.hasMovingObjects()) {
        rec["moving_visible_area_m2"] = tf.moving_visible_area_m2;
        rec["moving_missing_area_m2"] = tf.moving_missing_area_m2;
      }
    }
    rec["truth_ms"] = msSince(t0);
  } catch (const std::exception& e) {
    mr.status = "failed";
    mr.error = "stale faces / missing surface at frame " + std::to_string(k) + ": " + e.what();
  }
}

// Quality of a recorded run: the final mesh (`mesh_rays`) rendered at every pose read, against
// the measured depth.
json depthConsistency(const RayScene& mesh_rays, FrameSource& source, int n_read, const QualityParams& qp) {
  DepthConsistencyAccumulator acc;
  acc.taus_m = qp.taus_m;
  acc.sigmas = qp.sigmas;
  RayHits hits;
  for (int k = 0; k < n_read; ++k) {
    const Frame f = source.frame(k, nullptr);
    mesh_rays.render(f.K, f.T_W_C, hits, false, true);
    acc.add(f.depth, hits.depth, f.sensor);
  }
  return acc.result();
}

// The pictures are a by-product: a failure to draw one is reported, never a failed method.
template <class F>
void picturesSafely(F&& draw) {
  try {
    draw();
  } catch (const std::exception& e) {
    std::cerr << "warning: pictures: " << e.what() << "\n";
  }
}

// What a recorded run's overview frames: the points of its first frame and the camera path.
Aabb seenBounds(const Frame& f, const std::vector<Isometry3d>& path) {
  Aabb b;
  for (int row = 0; row < f.K.height_px; row += 4)
    for (int col = 0; col < f.K.width_px; col += 4) {
      const float z = f.depth.at(col, row);
      if (isValidDepth(z)) b.extend(backProject_W(f.K, f.T_W_C, col, row, z));
    }
  for (const auto& T : path) b.extend(Vec3d(T.translation()));
  return b;
}

std::string fmtSeconds(double s) {
  char buf[32];
  if (s < 60)
    std::snprintf(buf, sizeof buf, "%.1fs", s);
  else
    std::snprintf(buf, sizeof buf, "%dm%02ds", static_cast<int>(s) / 60, static_cast<int>(s) % 60);
  return buf;
}

// What the end of every method of a run shares.
struct RunEnd {
  const fs::path& run_dir;
  const QualityParams& qp;
  bool sim_quality;
  int n_read;
  const RayScene* truth_rays;  // simulated runs with quality or pictures
  const std::vector<Vec3f>& reference;
  FrameSource& source;
  RunPictures& pictures;
};
struct EndTimes {
  double finish_s = 0, export_s = 0, quality_s = 0, pictures_s = 0;
};

// One method's end: finish(), its PLY, its quality and its final pictures, timed into `t`.
void finishMethod(MethodRun& mr, const RunEnd& e, EndTimes& t) {
  auto t0 = Clock::now();
  mr.mapper->finish();
  mr.finish_ms = msSince(t0);
  t.finish_s += mr.finish_ms / 1000.0;
  mr.last = mr.mapper->stats();
  t0 = Clock::now();
  TriangleMesh mesh = mr.mapper->extractMesh();
  // Spare capacity for Embree's reads past the last vertex: its BVH reads this mesh, uncopied.
  mesh.vertices_W.reserve(mesh.vertices_W.size() + 2);
  const std::string ply = mr.spec.label + ".ply";
  writePlyBinary(mesh, (e.run_dir / ply).string());
  t.export_s += msSince(t0) / 1000.0;
  mr.mesh_file = ply;
  // One BVH of the final mesh for the quality's queries and the pictures (which come last: they
  // hide triangles in it). Low build quality: the queries are exact whatever the tree, and the
  // build of append's 18 M faces is most of its quality time.
  std::unique_ptr<RayScene> mesh_rays;
  double bvh_ms = 0;
  auto meshRays = [&]() -> RayScene& {
    if (!mesh_rays) {
      const auto tb = Clock::now();
      mesh_rays = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kLow, /*hideable=*/true);
      const std::uint32_t id = mesh_rays->addMeshShared(mesh);
      if (e.pictures.enabled()) mesh_rays->installHideFilter(id);  // the progression hides triangles later
      mesh_rays->commit();
      bvh_ms = msSince(tb);
    }
    return *mesh_rays;
  };
  if (e.qp.enabled && e.n_read > 0) {
    t0 = Clock::now();
    mr.quality = e.sim_quality ? meshQuality(mesh, meshRays(), *e.truth_rays, e.reference, e.qp)
                               : depthConsistency(meshRays(), e.source, e.n_read, e.qp);
    mr.quality["kind"] = e.sim_quality ? "ground_truth" : "depth_consistency";
    if (e.sim_quality && e.qp.depth_consistency)
      mr.quality["depth_consistency"] = depthConsistency(meshRays(), e.source, e.n_read, e.qp);
    mr.quality["time_s"] = msSince(t0) / 1000.0;
    t.quality_s += mr.quality["time_s"].get<double>();
    if (e.sim_quality) mr.quality["stage_s"]["bvh"] = bvh_ms / 1000.0;
  }
  t0 = Clock::now();
  if (e.pictures.enabled()) picturesSafely([&] { e.pictures.drawFinal(mr.spec.label, mesh, meshRays(), e.n_read - 1); });
  t.pictures_s += msSince(t0) / 1000.0;
}

}  // namespace

json runOne(const RunSpec& run, const RunOptions& opt, int run_index, int run_count) {
  const fs::path run_dir = fs::path(opt.out_dir) / run.name;
  const auto wall0 = Clock::now();
  std::unique_ptr<FrameSource> source = makeFrameSource(run);
  const int n = source->numFrames();
  const std::vector<Isometry3d> true_poses = source->truePoses();
  const std::size_t budget = opt.max_map_bytes ? opt.max_map_bytes : totalMemoryBytes() / 4;

  std::vector<MethodRun> methods;
  for (const auto& m : run.methods) {
    MethodRun mr;
    mr.spec = m;
    try {
      mr.mapper = makeMapper(m.method, m.params, run.name);
    } catch (const std::exception& e) {
      mr.status = "failed";
      mr.error = e.what();
    }
    methods.push_back(std::move(mr));
  }

  std::error_code ec;
  fs::create_directories(run_dir, ec);
  if (ec) throw IoError(run_dir.string() + ": cannot create output folder: " + ec.message());

  std::vector<double> sensor_ms;
  const bool tty = opt.progress;
  const QualityParams& qp = run.quality;
  const bool sim_quality = qp.enabled && source->simulated();
  ReferenceCloud cloud(qp.spacing_m());
  std::vector<Vec3f> truth_points;
  // Stale faces and missing surface: against the scene as it is at each frame.
  const bool stale = run.stale_faces && source->simulated();
  const bool missing = run.missing_surface && source->simulated();
  std::unique_ptr<SceneTruth> scene_truth;
  double truth_observe_ms = 0;  // the scene truth's per-frame set-up, shared by the methods
  if (stale || missing) {
    SceneTruthParams tp;
    tp.distance_m = run.stale_distance_m;
    tp.distance_sigmas = run.stale_distance_sigmas;
    tp.sigma = source->sensor();
    tp.max_faces = run.stale_max_samples;
    tp.spacing_m = run.missing_spacing_m;
    tp.max_samples = run.missing_max_samples;
    tp.faces = stale;
    tp.surface = missing;
    scene_truth = std::make_unique<SceneTruth>(*source->scene(), n, tp);
  }
  // A frame that cannot be read (a corrupt PNG of a recording) ends the run there: every frame
  // integrated so far is kept, measured and exported, and the run is marked failed.
  int n_read = n;
  std::string input_error;
  const Intrinsics& K_run = source->intrinsics();
  RunPictures pictures(run.render, run_dir, source->poses(), 2.0 * std::atan((K_run.height_px / 2.0) / K_run.fy) * 180.0 / M_PI,
                       n, source->eventFrames());
  if (pictures.enabled() && source->scene()) {
    Aabb b = source->scene()->boundsWithoutFloor();
    if (b.empty()) b = source->surfaceAt(0).bounds();
    pictures.setSceneBounds(b);
  }
  int interrupted_at = -1;  // the first frame not integrated after an interrupt
  // Where the run's wall time goes (report "wall_s").
  const double setup_s = msSince(wall0) / 1000.0;
  const auto loop0 = Clock::now();
  for (int k = 0; k < n; ++k) {
    if (k > 0 && interruptRequested()) {  // the frame before has been integrated by every method
      interrupted_at = k;
      n_read = k;
      break;
    }
    if (opt.progress_fd >= 0) {  // an isolated cell's child: the frame reached, for its parent
      const std::string line = std::to_string(k) + "\n";
      [[maybe_unused]] const ssize_t w = write(opt.progress_fd, line.data(), line.size());
    }
    auto t0 = Clock::now();
    Frame frame;
    try {
      frame = source->frame(k, sim_quality ? &truth_points : nullptr);
    } catch (const std::exception& e) {
      input_error = "frame " + std::to_string(k) + " could not be read: " + e.what();
      n_read = k;
      break;
    }
    sensor_ms.push_back(msSince(t0));
    if (sim_quality) cloud.add(truth_points);
    if (scene_truth) {
      const auto t0t = Clock::now();
      scene_truth->setFrame(k);
      scene_truth->observe(frame.K, true_poses.at(static_cast<std::size_t>(k)));  // what the sensor saw
      truth_observe_ms += msSince(t0t);
    }
    for (auto& mr : methods) {
      if (mr.status != "ok") continue;
      if (tty) {
        const double el = std::chrono::duration<double>(Clock::now() - wall0).count();
        const double eta = k > 0 ? el / k * (n - k) : 0.0;
        std::fprintf(stderr, "\r\033[K[run %d/%d %s] %s frame %d/%d  elapsed %s  ETA %s", run_index + 1, run_count,
                     run.name.c_str(), mr.spec.label.c_str(), k + 1, n, fmtSeconds(el).c_str(),
                     k > 0 ? fmtSeconds(eta).c_str() : "?");
        std::fflush(stderr);
      }
      try {
        const auto tm = Clock::now();
        FrameResult fr = mr.mapper->integrate(frame);
        const double ms = msSince(tm) - fr.untimed_ms;
        const MapStats st = mr.mapper->stats();
        json rec = {{"frame", k},
                    {"vertices", optionalCount(st.vertices)},
                    {"faces", optionalCount(st.faces)},
                    {"voxels", optionalCount(st.voxels)},
                    {"map_bytes", st.map_bytes},
                    {"index_bytes", st.index_bytes},
                    {"rss_bytes", currentRssBytes()},
                    {"frame_ms", ms}};
        if (st.nodes) rec["nodes"] = *st.nodes;
        for (const auto& c : st.counters) rec[c.first] = c.second;
        if (fr.untimed_ms > 0) rec["measure_ms"] = fr.untimed_ms;
        json stages = json::object();
        for (const auto& s : fr.stages_ms) stages[s.first] = s.second;
        rec["stages_ms"] = stages;
        for (const auto& c : fr.counters) rec[c.first] = c.second;
        if (run.layers && (k % run.layers_every == 0 || k + 1 == n)) {
          const auto tl = Clock::now();
          const std::optional<double> layers = mr.mapper->layersAt(frame.K, frame.T_W_C, run.layers_stride_px, run.layers_window_m);
          if (layers) {
            rec["layers"] = *layers;
            rec["layers_ms"] = msSince(tl);
          }
        }
        mr.frames.push_back(std::move(rec));
        mr.frame_ms.push_back(ms);
        mr.total_ms += ms;
        mr.last = st;
        if (st.map_bytes + st.index_bytes > budget) {
          mr.status = "budget";
          mr.error = "map and index reached " + std::to_string((st.map_bytes + st.index_bytes) / (1024 * 1024)) +
                     " MB at frame " +
                     std::to_string(k) + ", over the budget of " + std::to_string(budget / (1024 * 1024)) +
                     " MB (--max-map-mb)";
          mr.mapper.reset();  // free the map; its frames so far are kept
        }
      } catch (const std::exception& e) {
        mr.status = "failed";
        mr.error = "frame " + std::to_string(k) + ": " + e.what();
        mr.mapper.reset();
      }
    }
    if (scene_truth)
      for (auto& mr : methods) recordSceneTruth(mr, *scene_truth, stale, missing, source->scene()->objects, k);
    if (k == 0 && pictures.enabled() && !source->scene()) pictures.setSceneBounds(seenBounds(frame, source->poses()));
    // Every method's map at the progression's moments: an appending map is drawn at the end from
    // its final mesh, any other now from a snapshot (which changes nothing the method reports).
    if (pictures.wantsProgression(k))
      for (auto& mr : methods)
        if (mr.status == "ok")
          picturesSafely([&] {
            if (mr.mapper->meshGrowsByAppending())
              pictures.deferProgression(mr.spec.label, k, mr.mapper->stats().faces.value_or(0));
            else
              pictures.drawProgression(mr.spec.label, mr.mapper->snapshotMesh(), k);
          });
    // Quality over time: every K frames, each map against what has been observed so far.
    if (sim_quality && qp.every > 0 && (k + 1) % qp.every == 0 && k + 1 < n) {
      const TriangleMesh truth = source->surfaceAt(k);
      const std::vector<Vec3f> ref = cloud.onSurface(truth);
      for (auto& mr : methods) {
        if (mr.status != "ok" || mr.frames.empty()) continue;
        try {
          const json q = meshQuality(mr.mapper->extractMesh(), truth, ref, qp);
          json& rec = mr.frames.back();
          rec["fscore"] = q["per_tau"][0]["fscore"];
          rec["completion_ratio"] = q["per_tau"][0]["completion_ratio"];
          rec["accuracy_mean_m"] = q["accuracy"]["mean_m"];
          rec["accuracy_median_m"] = q["accuracy"]["median_m"];
          rec["accuracy_p90_m"] = q["accuracy"]["p90_m"];
        } catch (const std::exception& e) {
          mr.status = "failed";
          mr.error = "quality at frame " + std::to_string(k) + ": " + e.what();
        }
      }
    }
  }
  if (tty) std::fprintf(stderr, "\r\033[K");

  const std::string interrupt_note =
      interrupted_at < 0 ? "" : "interrupted by signal " + std::to_string(interruptSignal()) + " after frame " + std::to_string(interrupted_at - 1);
  if (interrupted_at >= 0)
    for (auto& mr : methods)
      if (mr.status == "ok") {
        mr.status = "interrupted";  // its frames so far are kept; no mesh, no quality
        mr.error = interrupt_note;
      }

  const double frames_s = msSince(loop0) / 1000.0;
  const auto end0 = Clock::now();
  // Finish (the TSDF extracts its final mesh), export meshes, measure quality.
  // One BVH of the true surface at the end for the reference cloud, every method's quality and
  // the pictures.
  std::vector<Vec3f> ref_end;
  std::unique_ptr<RayScene> truth_rays;
  if ((sim_quality || (pictures.enabled() && source->simulated())) && n_read > 0) {
    truth_rays = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
    truth_rays->addMesh(source->surfaceAt(n_read - 1));
    truth_rays->commit();
    pictures.setTruth(truth_rays.get());
    if (sim_quality) ref_end = cloud.onSurface(*truth_rays);
  }
  const RunEnd end{run_dir, qp, sim_quality, n_read, truth_rays.get(), ref_end, *source, pictures};
  EndTimes end_t;
  for (auto& mr : methods) {
    if (mr.status != "ok") continue;
    if (tty && qp.enabled && n_read > 0)
      std::fprintf(stderr, "\r\033[K[run %d/%d %s] %s quality", run_index + 1, run_count, run.name.c_str(), mr.spec.label.c_str());
    try {
      finishMethod(mr, end, end_t);
    } catch (const std::exception& e) {
      mr.status = "failed";
      mr.error = std::string("finish: ") + e.what();
    }
  }
  if (tty) std::fprintf(stderr, "\r\033[K");
  if (!input_error.empty()) {
    std::cerr << "run " << run.name << ": " << input_error << "\n";
    for (auto& mr : methods)
      if (mr.status == "ok") {
        mr.status = "failed";
        mr.error = input_error + " (the " + std::to_string(n_read) + " frames before it are kept)";
      }
  }

  json report;
  report["schema"] = kReportSchema;
  json run_block = source->describe();
  run_block["name"] = run.name;
  run_block["frames"] = n;
  run_block["frames_read"] = n_read;
  run_block["seed"] = run.seed;
  run_block["events"] = source->eventFrames();
  run_block["stale_faces"] = {{"enabled", stale}, {"distance_m", run.stale_distance_m}, {"max_samples", run.stale_max_samples}};
  if (run.stale_distance_sigmas > 0) run_block["stale_faces"]["distance_sigmas"] = run.stale_distance_sigmas;
  run_block["missing_surface"] = {{"enabled", missing}, {"distance_m", run.stale_distance_m},
                                  {"spacing_m", run.missing_spacing_m}, {"max_samples", run.missing_max_samples},
                                  {"surface_samples", scene_truth && missing ? json(scene_truth->numSamples()) : json(nullptr)},
                                  {"observe_s", truth_observe_ms / 1000.0}};
  if (run.layers)
    run_block["layers"] = {{"every", run.layers_every}, {"stride_px", run.layers_stride_px}, {"window_m", run.layers_window_m}};
  run_block["quality"] = {{"enabled", qp.enabled}, {"taus_m", qp.taus_m}, {"sigmas", qp.sigmas}, {"every", qp.every},
                          {"reference_points", ref_end.size()}, {"max_samples", qp.max_samples}, {"max_reference", qp.max_reference}};
  report["run"] = run_block;
  report["pictures"] = pictures.report();
  report["context"] = reportContext(opt.threads);
  report["sensor"] = {{"frame_ms_median", percentile(sensor_ms, 0.5)},
                      {"frame_ms_p95", percentile(sensor_ms, 0.95)},
                      {"total_s", std::accumulate(sensor_ms.begin(), sensor_ms.end(), 0.0) / 1000.0},
                      {"frame_ms", sensor_ms}};
  json mj = json::object();
  for (auto& mr : methods) {
    // The median crack pixels per frame, for methods that count them (MABDI).
    const json frames = mr.frames.toJson();
    std::vector<double> cracks, layers;
    for (const auto& f : frames) {
      if (f.contains("crack_pixels")) cracks.push_back(f["crack_pixels"].get<double>());
      if (f.contains("layers")) layers.push_back(f["layers"].get<double>());
    }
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
                    {"crack_pixels_median", cracks.empty() ? json(nullptr) : json(percentile(cracks, 0.5))},
                    {"layers_median", layers.empty() ? json(nullptr) : json(percentile(layers, 0.5))},
                    {"layers_mean", layers.empty() ? json(nullptr) : json(std::accumulate(layers.begin(), layers.end(), 0.0) / layers.size())},
                    {"layers_end", layers.empty() ? json(nullptr) : json(layers.back())},
                    {"mesh_file", mr.mesh_file.empty() ? json(nullptr) : json(mr.mesh_file)},
                    {"dynamics", dynamicsSummary(frames, run_block.value("motions", json::array()))},
                    {"quality", mr.quality}};
    json params = mr.mapper ? mr.mapper->params() : mr.spec.params;
    mj[mr.spec.label] = {{"method", mr.spec.method},
                         {"params", params},
                         {"status", mr.status},
                         {"error", mr.error.empty() ? json(nullptr) : json(mr.error)},
                         {"frames", frames},
                         {"summary", summary}};
    mr.mapper.reset();
  }
  report["methods"] = mj;
  report["status"] = "ok";
  for (auto& mr : methods)
    if (mr.status != "ok") report["status"] = "failed";
  if (!input_error.empty()) report["error"] = input_error;
  if (interrupted_at >= 0) {
    report["status"] = "interrupted";
    report["error"] = interrupt_note;
  }
  const double end_s = msSince(end0) / 1000.0;
  double sensor_s = 0, methods_s = 0;
  for (double ms : sensor_ms) sensor_s += ms / 1000.0;
  for (const auto& mr : methods) methods_s += mr.total_ms / 1000.0;
  // The frame loop: the sensor, the methods' integrate(), and what is measured between frames (scene
  // truth, quality every K frames, the progression's pictures, records); then the end of the run.
  report["wall_s"] = {{"setup", setup_s},
                      {"frames", frames_s},
                      {"frames_sensor", sensor_s},
                      {"frames_methods", methods_s},
                      {"frames_other", std::max(0.0, frames_s - sensor_s - methods_s)},
                      {"finish", end_t.finish_s},
                      {"export", end_t.export_s},
                      {"quality", end_t.quality_s},
                      {"pictures_final", end_t.pictures_s},
                      {"end_other", std::max(0.0, end_s - end_t.finish_s - end_t.export_s - end_t.quality_s - end_t.pictures_s)},
                      {"total", msSince(wall0) / 1000.0}};
  if (opt.write_report) {
    writeJsonFileAtomic((run_dir / "report.json").string(), report);
    const auto plots0 = Clock::now();
    if (opt.plots) drawPlots(run_dir.string(), true);
    report["wall_s"]["plots"] = msSince(plots0) / 1000.0;  // in summary.json (the report is written)
  }
  return report;
}

namespace {

// The cells that this invocation runs: selected (shard, --cell) and not finished (or --force).
struct CellPlan {
  std::vector<char> todo, selected_mask;
  std::size_t selected = 0, skipped = 0;
};

CellPlan planCells(const std::vector<Cell>& cells, const RunOptions& opt) {
  for (const auto& id : opt.cells)
    if (std::none_of(cells.begin(), cells.end(), [&](const Cell& c) { return c.id == id; }))
      throw ConfigError("--cell", "--cell", "\"" + id + "\"", "the id of a cell of this suite (mabdi-bench cells SUITE lists them)");
  CellPlan p;
  p.todo.assign(cells.size(), 0);
  p.selected_mask.assign(cells.size(), 0);
  for (std::size_t i = 0; i < cells.size(); ++i) {
    if (!opt.shard.selects(i)) continue;
    if (!opt.cells.empty() && std::find(opt.cells.begin(), opt.cells.end(), cells[i].id) == opt.cells.end()) continue;
    ++p.selected;
    p.selected_mask[i] = 1;
    if (!opt.force && cellState(opt.out_dir, cells[i]) == CellState::kFinished)
      ++p.skipped;
    else
      p.todo[i] = 1;
  }
  return p;
}

// One pass over a run's frames for the cells of it that are due; each writes its result.
void runPass(const RunSpec& run, const std::vector<const Cell*>& due, const RunOptions& opt, int pass, int passes) {
  RunSpec r = run;
  r.methods.clear();
  for (const Cell* c : due) r.methods.push_back(run.methods[c->method]);
  // A pass over some of a run's methods draws their pictures: the merge puts every cell's panels
  // side by side (the views are the run's, the same in every pass).
  if (interruptRequested()) {
    for (const Cell* c : due)
      writeFailedCell(opt.out_dir, *c, run, "interrupted", "not started: interrupted by signal " + std::to_string(interruptSignal()));
    return;
  }
  RunOptions po = opt;
  po.write_report = false;
  po.plots = false;
  try {
    const json rep = runOne(r, po, pass, passes);
    for (const Cell* c : due) writeCellResult(opt.out_dir, *c, run, rep);
    if (!opt.progress) std::cout << formatRunLines(summarizeReport(rep), pass + 1, passes) << std::flush;
  } catch (const std::exception& e) {
    std::cerr << "run " << run.name << " failed: " << e.what() << "\n";
    for (const Cell* c : due) writeFailedCell(opt.out_dir, *c, run, "failed", e.what());
  }
}

// The cells of one run that are due: each in its own process when it is isolated, the others
// together in one pass here.
void runCells(const RunSpec& run, const std::vector<const Cell*>& cells, const RunOptions& opt, int pass, int passes) {
  std::vector<const Cell*> here, apart;
  for (const Cell* c : cells) (isolatedCell(run, *c, opt) ? apart : here).push_back(c);
  if (!here.empty()) runPass(run, here, opt, pass, passes);
  for (std::size_t i = 0; i < apart.size(); ++i) {
    if (interruptRequested()) {
      writeFailedCell(opt.out_dir, *apart[i], run, "interrupted", "not started: interrupted by signal " + std::to_string(interruptSignal()));
      continue;
    }
    runIsolatedCell(*apart[i], run, opt, static_cast<int>(i), static_cast<int>(apart.size()));
  }
}

// One cell, one writer: the run's due cells whose lock this process gets run now; a cell another
// process holds is waited for, then run only if that process did not finish it.
void runLocked(const RunSpec& run, const std::vector<const Cell*>& due, const RunOptions& opt, int pass, int passes) {
  if (!opt.cell_locks) {
    runCells(run, due, opt, pass, passes);
    return;
  }
  std::vector<const Cell*> mine, busy;
  std::vector<std::unique_ptr<CellLock>> locks;
  for (const Cell* c : due) {
    if (auto l = CellLock::tryAcquire(opt.out_dir, c->id)) {
      locks.push_back(std::move(l));
      mine.push_back(c);
    } else {
      busy.push_back(c);
    }
  }
  if (!mine.empty()) runCells(run, mine, opt, pass, passes);
  locks.clear();
  for (const Cell* c : busy) {
    std::cout << "cell " << c->id << " (" << run.name << " / " << run.methods[c->method].label
              << "): another process is running it (it holds " << cellLockPath(opt.out_dir, c->id) << "); waiting\n"
              << std::flush;
    std::unique_ptr<CellLock> l;
    while (!(l = CellLock::tryAcquire(opt.out_dir, c->id))) {
      if (interruptRequested()) return;  // the other process still runs it: nothing of ours to write
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    if (cellState(opt.out_dir, *c) == CellState::kFinished) {
      std::cout << "cell " << c->id << ": finished by the other process; not run again\n" << std::flush;
      continue;
    }
    runCells(run, {c}, opt, pass, passes);
  }
}

}  // namespace

int runSuite(const SuiteSpec& suite, const RunOptions& opt_in) {
  RunOptions opt = opt_in;
  std::unique_ptr<tbb::global_control> limit;
  if (opt.threads > 0)
    limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, opt.threads);
  else
    opt.threads = static_cast<int>(std::thread::hardware_concurrency());
  std::error_code ec;
  fs::create_directories(opt.out_dir, ec);
  if (ec) throw IoError(opt.out_dir + ": cannot create output folder: " + ec.message());

  const std::vector<Cell> cells = listCells(suite);
  const CellPlan plan = planCells(cells, opt);
  writeManifest(opt.out_dir, suite, cells);
  std::size_t due_count = 0;
  for (char t : plan.todo) due_count += t;
  std::cout << "cells: " << cells.size() << " in the suite, " << plan.selected << " selected, " << plan.skipped
            << " skipped (finished with the same key" << (plan.skipped ? "; --force runs them again" : "") << "), " << due_count
            << " to run\n"
            << std::flush;

  // The due cells, grouped by run (one pass over its frames each).
  std::vector<std::vector<const Cell*>> due(suite.runs.size());
  for (std::size_t i = 0; i < cells.size(); ++i)
    if (plan.todo[i]) due[cells[i].run].push_back(&cells[i]);
  int passes = 0;
  for (const auto& d : due) passes += d.empty() ? 0 : 1;
  int pass = 0;
  for (std::size_t r = 0; r < suite.runs.size(); ++r)
    if (!due[r].empty()) runLocked(suite.runs[r], due[r], opt, pass++, passes);

  bool all_finished = true;  // every selected cell ok
  for (std::size_t i = 0; i < cells.size(); ++i)
    if (plan.selected_mask[i]) all_finished = all_finished && cellStatus(opt.out_dir, cells[i]) == "ok";
  const bool partial = opt.shard.count > 1 || !opt.cells.empty();
  int code = all_finished ? 0 : 1;
  if (partial) {
    std::cout << "cells written under " << opt.out_dir << "/cells; the reports come from: mabdi-bench merge " << opt.out_dir << "\n";
  } else {
    MergeOptions mo;
    mo.plots = opt.plots;
    mo.threads = opt.threads;
    if (interruptRequested()) mo.interrupted_by_signal = interruptSignal();
    if (mergeResults({opt.out_dir}, opt.out_dir, mo) != 0) code = 1;
  }
  if (interruptRequested()) return 128 + interruptSignal();
  return code;
}

bool drawPlots(const std::string& dir, bool quiet) { return runPythonTool("plot_report.py", dir, quiet); }

bool runPythonTool(const std::string& tool, const std::string& dir, bool quiet) {
  std::string script = std::string(MABDI_TOOLS_DIR) + "/" + tool;
  if (const char* env = std::getenv("MABDI_TOOLS_DIR")) script = std::string(env) + "/" + tool;
  const std::string python = fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  // An argument vector, never a shell: the folder's name reaches the plotter byte for byte.
  const ProcessResult pr = runProcess({python, script, dir}, quiet);
  if (pr.exit_code == 0) return true;
  std::string why = !pr.error.empty() ? pr.error : "exit status " + std::to_string(pr.exit_code);
  if (pr.stderr_text.find("No module named") != std::string::npos && pr.stderr_text.find("matplotlib") != std::string::npos)
    why += "; python3-matplotlib is missing (apt-get install python3-matplotlib)";
  std::cerr << (quiet ? "warning: plots not drawn for " : "plotting failed for ") << dir << " (" << script << ": " << why << ")\n";
  if (!pr.stderr_text.empty()) std::cerr << pr.stderr_text << (pr.stderr_text.back() == '\n' ? "" : "\n");
  return false;
}

}  // namespace mabdi
