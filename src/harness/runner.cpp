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
#include <iostream>
#include <memory>
#include <numeric>
#include <sstream>
#include <thread>

#include "core/errors.hpp"
#include "core/timing.hpp"
#include "harness/frame_source.hpp"
#include "harness/quality.hpp"
#include "sensor/ray_scene.hpp"
#include "harness/registry.hpp"
#include "harness/report.hpp"
#include "harness/sysinfo.hpp"

namespace mabdi {
namespace fs = std::filesystem;
namespace {


json optionalCount(const std::optional<std::size_t>& v) { return v ? json(*v) : json(nullptr); }

struct MethodRun {
  MethodSpec spec;
  std::unique_ptr<Mapper> mapper;
  std::string status = "ok";
  std::string error;
  json frames = json::array();
  std::vector<double> frame_ms;
  double total_ms = 0;
  double finish_ms = 0;
  MapStats last;
  std::string mesh_file;
  json quality = nullptr;
};

std::string fmtSeconds(double s) {
  char buf[32];
  if (s < 60)
    std::snprintf(buf, sizeof buf, "%.1fs", s);
  else
    std::snprintf(buf, sizeof buf, "%dm%02ds", static_cast<int>(s) / 60, static_cast<int>(s) % 60);
  return buf;
}

}  // namespace

json runOne(const RunSpec& run, const RunOptions& opt, int run_index, int run_count) {
  const fs::path run_dir = fs::path(opt.out_dir) / run.name;
  const auto wall0 = Clock::now();
  std::unique_ptr<FrameSource> source = makeFrameSource(run);
  const int n = source->numFrames();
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
  // Stale faces are measured against the scene as it is at the end of the run.
  const bool stale = run.stale_faces && source->simulated();
  std::unique_ptr<RayScene> final_scene;
  if (stale) {
    final_scene = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
    final_scene->addMesh(source->surfaceAt(n - 1));
    final_scene->commit();
  }
  for (int k = 0; k < n; ++k) {
    auto t0 = Clock::now();
    const Frame frame = source->frame(k, sim_quality ? &truth_points : nullptr);
    sensor_ms.push_back(msSince(t0));
    if (sim_quality) cloud.add(truth_points);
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
                    {"rss_bytes", currentRssBytes()},
                    {"frame_ms", ms}};
        if (fr.untimed_ms > 0) rec["measure_ms"] = fr.untimed_ms;
        json stages = json::object();
        for (const auto& s : fr.stages_ms) stages[s.first] = s.second;
        rec["stages_ms"] = stages;
        for (const auto& c : fr.counters) rec[c.first] = c.second;
        mr.frames.push_back(rec);
        mr.frame_ms.push_back(ms);
        mr.total_ms += ms;
        mr.last = st;
        if (st.map_bytes > budget) {
          mr.status = "budget";
          mr.error = "map reached " + std::to_string(st.map_bytes / (1024 * 1024)) + " MB at frame " +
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
    if (stale) {
      for (auto& mr : methods) {
        if (mr.status != "ok" || mr.frames.empty()) continue;
        try {
          const auto t0s = Clock::now();
          const TriangleMesh mesh = mr.mapper->extractMesh();
          const std::size_t F = mesh.numFaces();
          const std::size_t step = std::max<std::size_t>(1, (F + run.stale_max_samples - 1) / run.stale_max_samples);
          std::vector<std::size_t> ids;
          for (std::size_t f = 0; f < F; f += step) ids.push_back(f);
          std::vector<int> far(ids.size(), 0);
          const float dist = static_cast<float>(run.stale_distance_m);
          tbb::parallel_for(tbb::blocked_range<std::size_t>(0, ids.size(), 512), [&](const tbb::blocked_range<std::size_t>& br) {
            for (std::size_t i = br.begin(); i < br.end(); ++i) {
              const auto& t = mesh.triangles[ids[i]];
              const Vec3f c = (mesh.vertices_W[t[0]] + mesh.vertices_W[t[1]] + mesh.vertices_W[t[2]]) / 3.0f;
              far[i] = final_scene->closestPoint(c, dist).found ? 0 : 1;
            }
          });
          const double n_far = std::accumulate(far.begin(), far.end(), 0.0);
          json& rec = mr.frames.back();
          rec["stale_faces"] = ids.empty() ? 0.0 : std::round(n_far * static_cast<double>(F) / ids.size());
          rec["stale_faces_tested"] = ids.size();
          rec["stale_ms"] = msSince(t0s);
        } catch (const std::exception& e) {
          mr.status = "failed";
          mr.error = "stale faces at frame " + std::to_string(k) + ": " + e.what();
        }
      }
    }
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

  // Finish (the TSDF extracts its final mesh), export meshes, measure quality.
  TriangleMesh truth_end;
  std::vector<Vec3f> ref_end;
  if (sim_quality) {
    truth_end = source->surfaceAt(n - 1);
    ref_end = cloud.onSurface(truth_end);
  }
  for (auto& mr : methods) {
    if (mr.status != "ok") continue;
    try {
      auto t0 = Clock::now();
      mr.mapper->finish();
      mr.finish_ms = msSince(t0);
      mr.last = mr.mapper->stats();
      const TriangleMesh mesh = mr.mapper->extractMesh();
      const std::string ply = mr.spec.label + ".ply";
      writePlyBinary(mesh, (run_dir / ply).string());
      mr.mesh_file = ply;
      if (qp.enabled) {
        if (tty) std::fprintf(stderr, "\r\033[K[run %d/%d %s] %s quality", run_index + 1, run_count, run.name.c_str(), mr.spec.label.c_str());
        t0 = Clock::now();
        if (sim_quality) {
          mr.quality = meshQuality(mesh, truth_end, ref_end, qp);
        } else {
          DepthConsistencyAccumulator acc;
          acc.taus_m = qp.taus_m;
          RayScene rs(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
          rs.addMesh(mesh);
          rs.commit();
          RayHits hits;
          for (int k = 0; k < n; ++k) {
            const Frame f = source->frame(k, nullptr);
            rs.render(f.K, f.T_W_C, hits, false, true);
            acc.add(f.depth, hits.depth);
          }
          mr.quality = acc.result();
          mr.quality["kind"] = "depth_consistency";
        }
        mr.quality["time_s"] = msSince(t0) / 1000.0;
        if (sim_quality) mr.quality["kind"] = "ground_truth";
      }
    } catch (const std::exception& e) {
      mr.status = "failed";
      mr.error = std::string("finish: ") + e.what();
    }
  }
  if (tty) std::fprintf(stderr, "\r\033[K");

  json report;
  report["schema"] = kReportSchema;
  json run_block = source->describe();
  run_block["name"] = run.name;
  run_block["frames"] = n;
  run_block["seed"] = run.seed;
  run_block["events"] = source->eventFrames();
  run_block["stale_faces"] = {{"enabled", stale}, {"distance_m", run.stale_distance_m}, {"max_samples", run.stale_max_samples}};
  run_block["quality"] = {{"enabled", qp.enabled}, {"taus_m", qp.taus_m}, {"every", qp.every},
                          {"reference_points", ref_end.size()}};
  report["run"] = run_block;
  report["context"] = reportContext(opt.threads);
  report["sensor"] = {{"frame_ms_median", percentile(sensor_ms, 0.5)},
                      {"frame_ms_p95", percentile(sensor_ms, 0.95)},
                      {"total_s", std::accumulate(sensor_ms.begin(), sensor_ms.end(), 0.0) / 1000.0},
                      {"frame_ms", sensor_ms}};
  json mj = json::object();
  for (auto& mr : methods) {
    // The median crack pixels per frame, for methods that count them (MABDI).
    std::vector<double> cracks;
    for (const auto& f : mr.frames)
      if (f.contains("crack_pixels")) cracks.push_back(f["crack_pixels"].get<double>());
    json summary = {{"vertices", optionalCount(mr.last.vertices)},
                    {"faces", optionalCount(mr.last.faces)},
                    {"voxels", optionalCount(mr.last.voxels)},
                    {"map_bytes", mr.last.map_bytes},
                    {"frame_ms_median", mr.frame_ms.empty() ? json(nullptr) : json(percentile(mr.frame_ms, 0.5))},
                    {"frame_ms_p95", mr.frame_ms.empty() ? json(nullptr) : json(percentile(mr.frame_ms, 0.95))},
                    {"total_s", (mr.total_ms + mr.finish_ms) / 1000.0},
                    {"finish_ms", mr.finish_ms},
                    {"frames_done", mr.frame_ms.size()},
                    {"crack_pixels_median", cracks.empty() ? json(nullptr) : json(percentile(cracks, 0.5))},
                    {"mesh_file", mr.mesh_file.empty() ? json(nullptr) : json(mr.mesh_file)},
                    {"quality", mr.quality}};
    json params = mr.mapper ? mr.mapper->params() : mr.spec.params;
    mj[mr.spec.label] = {{"method", mr.spec.method},
                         {"params", params},
                         {"status", mr.status},
                         {"error", mr.error.empty() ? json(nullptr) : json(mr.error)},
                         {"frames", mr.frames},
                         {"summary", summary}};
    mr.mapper.reset();
  }
  report["methods"] = mj;
  report["status"] = "ok";
  for (auto& mr : methods)
    if (mr.status != "ok") report["status"] = "failed";
  writeJsonFileAtomic((run_dir / "report.json").string(), report);
  if (opt.plots) drawPlots(run_dir.string(), true);
  return report;
}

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

  bool any_failed = false;
  json runs = json::array();
  std::vector<json> reports;
  for (std::size_t i = 0; i < suite.runs.size(); ++i) {
    const RunSpec& run = suite.runs[i];
    try {
      json rep = runOne(run, opt, static_cast<int>(i), static_cast<int>(suite.runs.size()));
      if (rep["status"] != "ok") any_failed = true;
      reports.push_back(rep);
      runs.push_back(summarizeReport(rep));
    } catch (const std::exception& e) {
      any_failed = true;
      std::cerr << "run " << run.name << " failed: " << e.what() << "\n";
      json failed = {{"schema", kReportSchema},
                     {"run", {{"name", run.name}, {"scene", run.scene.empty() ? json(nullptr) : json(run.scene)},
                              {"dataset", run.dataset.empty() ? json(nullptr) : json(run.dataset)}}},
                     {"context", reportContext(opt.threads)},
                     {"status", "failed"},
                     {"error", e.what()},
                     {"methods", json::object()}};
      try {
        const fs::path d = fs::path(opt.out_dir) / run.name;
        fs::create_directories(d);
        writeJsonFileAtomic((d / "report.json").string(), failed);
      } catch (const std::exception& e2) {
        std::cerr << "  (could not write its report: " << e2.what() << ")\n";
      }
      runs.push_back({{"name", run.name}, {"status", "failed"}, {"error", e.what()}, {"methods", json::object()}});
    }
  }
  json summary = {{"schema", kSummarySchema}, {"suite", suite.name}, {"context", reportContext(opt.threads)}, {"runs", runs}};
  writeJsonFileAtomic((fs::path(opt.out_dir) / "summary.json").string(), summary);
  std::cout << formatTable(summary);
  std::cout << "results: " << opt.out_dir << "\n";
  return any_failed ? 1 : 0;
}

bool drawPlots(const std::string& dir, bool quiet) {
  std::string script = std::string(MABDI_TOOLS_DIR) + "/plot_report.py";
  if (const char* env = std::getenv("MABDI_TOOLS_DIR")) script = std::string(env) + "/plot_report.py";
  const std::string python = fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  std::string cmd = python + " '" + script + "' '" + dir + "'";
  if (quiet) cmd += " > /dev/null";
  const int rc = std::system(cmd.c_str());
  if (rc != 0 && !quiet) std::cerr << "plotting failed (" << cmd << ")\n";
  if (rc != 0 && quiet) std::cerr << "warning: plots not drawn for " << dir << " (needs python3-matplotlib)\n";
  return rc == 0;
}

}  // namespace mabdi
