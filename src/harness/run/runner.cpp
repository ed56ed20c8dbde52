// One run (runOne) as the sequence of its stages: the plan (the frame source, the methods, scene
// truth, pictures), the frames (each read once and integrated by every method, with what is
// measured between frames), the end (per method: finish and export, quality, final pictures), the report
// (run_report.cpp) and its outputs. A suite's cells: suite_runner.cpp.
#include "harness/outputs/plots.hpp"
#include "harness/run/runner.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>

#include "core/errors.hpp"
#include "core/interrupt.hpp"
#include "core/process.hpp"
#include "harness/config/registry.hpp"
#include "harness/outputs/report.hpp"
#include "harness/run/run_state.hpp"
#include "harness/outputs/sysinfo.hpp"

namespace mabdi {
namespace fs = std::filesystem;
using namespace run_detail;

namespace {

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
// One method's final mesh, from finish to its pictures, with one BVH of it built on first use
// for the quality's queries and the pictures (which come last: they hide triangles in it). Low
// build quality: the queries are exact whatever the tree, and the build of append's 18 M faces
// is most of its quality time.
struct FinalMesh {
  TriangleMesh mesh;
  bool hideable = false;
  std::unique_ptr<RayScene> rays;
  double bvh_ms = 0;
  RayScene& meshRays() {
    if (!rays) {
      const auto tb = Clock::now();
      rays = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kLow, /*hideable=*/true);
      const std::uint32_t id = rays->addMeshShared(mesh);
      if (hideable) rays->installHideFilter(id);  // the progression hides triangles later
      rays->commit();
      bvh_ms = msSince(tb);
    }
    return *rays;
  }
};
// ---- the plan ----
void planRun(RunState& st) {
  const RunSpec& run = st.run;
  st.source = makeFrameSource(run);
  FrameSource& source = *st.source;
  st.n = source.numFrames();
  st.true_poses = source.truePoses();
  st.budget = st.opt.max_map_bytes ? st.opt.max_map_bytes : totalMemoryBytes() / 4;
  for (const auto& m : run.methods) {
    MethodRun mr;
    mr.spec = m;
    try {
      mr.mapper = makeMapper(m.method, m.params, run.name);
    } catch (const std::exception& e) {
      mr.status = "failed";
      mr.error = e.what();
    }
    st.methods.push_back(std::move(mr));
  }
  std::error_code ec;
  fs::create_directories(st.run_dir, ec);
  if (ec) throw IoError(st.run_dir.string() + ": cannot create output folder: " + ec.message());
  st.tty = st.opt.progress;
  st.sim_quality = st.qp.enabled && source.simulated();
  // Stale faces and missing surface: against the scene as it is at each frame.
  st.stale = run.stale_faces && source.simulated();
  st.missing = run.missing_surface && source.simulated();
  if (st.stale || st.missing) {
    SceneTruthParams tp;
    tp.distance_m = run.stale_distance_m;
    tp.distance_sigmas = run.stale_distance_sigmas;
    tp.sigma = source.sensor();
    tp.max_faces = run.stale_max_samples;
    tp.spacing_m = run.missing_spacing_m;
    tp.max_samples = run.missing_max_samples;
    tp.faces = st.stale;
    tp.surface = st.missing;
    st.scene_truth = std::make_unique<SceneTruth>(*source.scene(), st.n, tp);
  }
  st.n_read = st.n;
  const Intrinsics& K_run = source.intrinsics();
  st.pictures = std::make_unique<RunPictures>(run.render, st.run_dir, source.poses(),
                                              2.0 * std::atan((K_run.height_px / 2.0) / K_run.fy) * 180.0 / M_PI, st.n,
                                              source.eventFrames());
  if (st.pictures->enabled() && source.scene()) {
    Aabb b = source.scene()->boundsWithoutFloor();
    if (b.empty()) b = source.surfaceAt(0).bounds();
    st.pictures->setSceneBounds(b);
  }
}

// ---- the frames ----
// One method's frame: integrate, stats, the frame's record; the budget checked. A failure fails
// the method, with its frames so far kept.
void integrateFrame(RunState& st, MethodRun& mr, const Frame& frame, int k) {
  const RunSpec& run = st.run;
  try {
    const auto tm = Clock::now();
    FrameResult fr = mr.mapper->integrate(frame);
    const double ms = msSince(tm) - fr.untimed_ms;
    const MapStats s = mr.mapper->stats();
    json rec = {{"frame", k},
                {"vertices", optionalCount(s.vertices)},
                {"faces", optionalCount(s.faces)},
                {"voxels", optionalCount(s.voxels)},
                {"map_bytes", s.map_bytes},
                {"index_bytes", s.index_bytes},
                {"rss_bytes", currentRssBytes()},
                {"frame_ms", ms}};
    if (s.nodes) rec["nodes"] = *s.nodes;
    for (const auto& c : s.counters) rec[c.first] = c.second;
    if (fr.untimed_ms > 0) rec["measure_ms"] = fr.untimed_ms;
    json stages = json::object();
    for (const auto& stage : fr.stages_ms) stages[stage.first] = stage.second;
    rec["stages_ms"] = stages;
    for (const auto& c : fr.counters) rec[c.first] = c.second;
    if (run.layers && (k % run.layers_every == 0 || k + 1 == st.n)) {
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
    mr.last = s;
    if (s.map_bytes + s.index_bytes > st.budget) {
      mr.status = "budget";
      mr.error = "map and index reached " + std::to_string((s.map_bytes + s.index_bytes) / (1024 * 1024)) + " MB at frame " +
                 std::to_string(k) + ", over the budget of " + std::to_string(st.budget / (1024 * 1024)) + " MB (--max-map-mb)";
      mr.mapper.reset();  // free the map; its frames so far are kept
    }
  } catch (const std::exception& e) {
    mr.status = "failed";
    mr.error = "frame " + std::to_string(k) + ": " + e.what();
    mr.mapper.reset();
  }
}

// Quality over time: every K frames, each map against what has been observed so far.
void qualityAtFrame(RunState& st, int k) {
  const TriangleMesh truth = st.source->surfaceAt(k);
  const std::vector<Vec3f> ref = st.cloud.onSurface(truth);
  for (auto& mr : st.methods) {
    if (mr.status != "ok" || mr.frames.empty()) continue;
    try {
      const json q = meshQuality(mr.mapper->extractMesh(), truth, ref, st.qp);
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

// What is measured after every method has integrated frame k: scene truth, the progression's
// pictures, quality every K frames.
void measureAfterFrame(RunState& st, const Frame& frame, int k) {
  FrameSource& source = *st.source;
  RunPictures& pictures = *st.pictures;
  if (st.scene_truth)
    for (auto& mr : st.methods) recordSceneTruth(mr, *st.scene_truth, st.stale, st.missing, source.scene()->objects, k);
  if (k == 0 && pictures.enabled() && !source.scene()) pictures.setSceneBounds(seenBounds(frame, source.poses()));
  // Every method's map at the progression's moments: an appending map is drawn at the end from
  // its final mesh, any other now from a snapshot (which changes nothing the method reports).
  if (pictures.wantsProgression(k))
    for (auto& mr : st.methods)
      if (mr.status == "ok")
        picturesSafely([&] {
          if (mr.mapper->meshGrowsByAppending())
            pictures.deferProgression(mr.spec.label, k, mr.mapper->stats().faces.value_or(0));
          else
            pictures.drawProgression(mr.spec.label, mr.mapper->snapshotMesh(), k);
        });
  if (st.sim_quality && st.qp.every > 0 && (k + 1) % st.qp.every == 0 && k + 1 < st.n) qualityAtFrame(st, k);
}

void showProgress(const RunState& st, const MethodRun& mr, int k) {
  const double el = std::chrono::duration<double>(Clock::now() - st.wall0).count();
  const double eta = k > 0 ? el / k * (st.n - k) : 0.0;
  std::fprintf(stderr, "\r\033[K[run %d/%d %s] %s frame %d/%d  elapsed %s  ETA %s", st.run_index + 1, st.run_count,
               st.run.name.c_str(), mr.spec.label.c_str(), k + 1, st.n, fmtSeconds(el).c_str(), k > 0 ? fmtSeconds(eta).c_str() : "?");
  std::fflush(stderr);
}

// Every frame read once and integrated by every method. A frame that cannot be read (a corrupt PNG
// of a recording) ends the run there: every frame integrated so far is kept, measured and
// exported, and the run is marked failed. An interrupt ends it after the frame every method has.
void runFrames(RunState& st) {
  st.setup_s = msSince(st.wall0) / 1000.0;
  const auto loop0 = Clock::now();
  for (int k = 0; k < st.n; ++k) {
    if (k > 0 && interruptRequested()) {  // the frame before has been integrated by every method
      st.interrupted_at = k;
      st.n_read = k;
      break;
    }
    if (st.opt.progress_fd >= 0) {  // an isolated cell's child: the frame reached, for its parent
      const std::string line = std::to_string(k) + "\n";
      [[maybe_unused]] const ssize_t w = write(st.opt.progress_fd, line.data(), line.size());
    }
    auto t0 = Clock::now();
    Frame frame;
    try {
      frame = st.source->frame(k, st.sim_quality ? &st.truth_points : nullptr);
    } catch (const std::exception& e) {
      st.input_error = "frame " + std::to_string(k) + " could not be read: " + e.what();
      st.n_read = k;
      break;
    }
    st.sensor_ms.push_back(msSince(t0));
    if (st.sim_quality) st.cloud.add(st.truth_points);
    if (st.scene_truth) {
      const auto t0t = Clock::now();
      st.scene_truth->setFrame(k);
      st.scene_truth->observe(frame.K, st.true_poses.at(static_cast<std::size_t>(k)));  // what the sensor saw
      st.truth_observe_ms += msSince(t0t);
    }
    for (auto& mr : st.methods) {
      if (mr.status != "ok") continue;
      if (st.tty) showProgress(st, mr, k);
      integrateFrame(st, mr, frame, k);
    }
    measureAfterFrame(st, frame, k);
  }
  if (st.tty) std::fprintf(stderr, "\r\033[K");
  st.interrupt_note = st.interrupted_at < 0 ? ""
                                            : "interrupted by signal " + std::to_string(interruptSignal()) + " after frame " +
                                                  std::to_string(st.interrupted_at - 1);
  if (st.interrupted_at >= 0)
    for (auto& mr : st.methods)
      if (mr.status == "ok") {
        mr.status = "interrupted";  // its frames so far are kept; no mesh, no quality
        mr.error = st.interrupt_note;
      }
  st.frames_s = msSince(loop0) / 1000.0;
}

// ---- the end ----
// The true surface at the end, once per run: its BVH for the reference cloud, every method's
// quality and the pictures.
void prepareEnd(RunState& st) {
  st.end0 = Clock::now();
  FrameSource& source = *st.source;
  if ((st.sim_quality || (st.pictures->enabled() && source.simulated())) && st.n_read > 0) {
    st.truth_rays = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
    st.truth_rays->addMesh(source.surfaceAt(st.n_read - 1));
    st.truth_rays->commit();
    st.pictures->setTruth(st.truth_rays.get());
    if (st.sim_quality) st.ref_end = st.cloud.onSurface(*st.truth_rays);
  }
}

// Finish (the TSDF extracts its final mesh), the final stats and mesh, its PLY when asked.
FinalMesh finishMethod(RunState& st, MethodRun& mr) {
  if (st.tty && st.qp.enabled && st.n_read > 0)
    std::fprintf(stderr, "\r\033[K[run %d/%d %s] %s quality", st.run_index + 1, st.run_count, st.run.name.c_str(), mr.spec.label.c_str());
  auto t0 = Clock::now();
  mr.mapper->finish();
  mr.finish_ms = msSince(t0);
  st.end_t.finish_s += mr.finish_ms / 1000.0;
  mr.last = mr.mapper->stats();
  t0 = Clock::now();
  FinalMesh fm;
  fm.mesh = mr.mapper->extractMesh();
  fm.hideable = st.pictures->enabled();
  // Spare capacity for Embree's reads past the last vertex: its BVH reads this mesh, uncopied.
  fm.mesh.vertices_W.reserve(fm.mesh.vertices_W.size() + 2);
  if (st.run.export_meshes) {
    const std::string ply = mr.spec.label + ".ply";
    writePlyBinary(fm.mesh, (st.run_dir / ply).string());
    mr.mesh_file = ply;
  }
  st.end_t.export_s += msSince(t0) / 1000.0;
  return fm;
}

// The final mesh's quality: against the true surface (simulated runs) or the frames' depth.
void measureQuality(RunState& st, MethodRun& mr, FinalMesh& fm) {
  if (!st.qp.enabled || st.n_read <= 0) return;
  const auto t0 = Clock::now();
  mr.quality = st.sim_quality ? meshQuality(fm.mesh, fm.meshRays(), *st.truth_rays, st.ref_end, st.qp)
                              : depthConsistency(fm.meshRays(), *st.source, st.n_read, st.qp);
  mr.quality["kind"] = st.sim_quality ? "ground_truth" : "depth_consistency";
  if (st.sim_quality && st.qp.depth_consistency)
    mr.quality["depth_consistency"] = depthConsistency(fm.meshRays(), *st.source, st.n_read, st.qp);
  mr.quality["time_s"] = msSince(t0) / 1000.0;
  st.end_t.quality_s += mr.quality["time_s"].get<double>();
  if (st.sim_quality) mr.quality["stage_s"]["bvh"] = fm.bvh_ms / 1000.0;
}

// The final pictures of the method's mesh (last: they hide triangles in its BVH).
void drawFinalPictures(RunState& st, MethodRun& mr, FinalMesh& fm) {
  if (!st.pictures->enabled()) return;
  const auto t0 = Clock::now();
  picturesSafely([&] { st.pictures->drawFinal(mr.spec.label, fm.mesh, fm.meshRays(), st.n_read - 1); });
  st.end_t.pictures_s += msSince(t0) / 1000.0;
}

// A frame source that failed mid-run fails every method, keeping the frames before it.
void failOnInputError(RunState& st) {
  if (st.tty) std::fprintf(stderr, "\r\033[K");
  if (st.input_error.empty()) return;
  std::cerr << "run " << st.run.name << ": " << st.input_error << "\n";
  for (auto& mr : st.methods)
    if (mr.status == "ok") {
      mr.status = "failed";
      mr.error = st.input_error + " (the " + std::to_string(st.n_read) + " frames before it are kept)";
    }
}

// ---- the outputs ----
void writeOutputs(const RunState& st, json& report) {
  if (!st.opt.write_report) return;
  writeJsonFileAtomic((st.run_dir / "report.json").string(), report);
  const auto plots0 = Clock::now();
  if (st.opt.plots) drawPlots(st.run_dir.string(), true);
  report["wall_s"]["plots"] = msSince(plots0) / 1000.0;  // in summary.json (the report is written)
}

}  // namespace

json runOne(const RunSpec& run, const RunOptions& opt, int run_index, int run_count) {
  RunState st(run, opt, run_index, run_count);
  planRun(st);
  runFrames(st);
  prepareEnd(st);
  // finish, quality and pictures one method at a time: one final mesh (append's: ~1 GB) alive at once
  for (auto& mr : st.methods) {
    if (mr.status != "ok") continue;
    try {
      FinalMesh fm = finishMethod(st, mr);
      measureQuality(st, mr, fm);
      drawFinalPictures(st, mr, fm);
    } catch (const std::exception& e) {
      mr.status = "failed";
      mr.error = std::string("finish: ") + e.what();
    }
  }
  failOnInputError(st);
  json report = runReport(st);
  writeOutputs(st, report);
  return report;
}

}  // namespace mabdi
