// The twin of a recorded clip (harness/run/twin.hpp).
#include "harness/outputs/plots.hpp"
#include "harness/run/twin.hpp"

#include <algorithm>
#include <filesystem>
#include <iostream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/mapper.hpp"
#include "harness/run/frame_source.hpp"
#include "harness/config/registry.hpp"
#include "harness/outputs/report.hpp"
#include "harness/run/runner.hpp"
#include "harness/config/suite.hpp"
#include "sensor/ray_scene.hpp"
#include "sensor/trajectory.hpp"

namespace mabdi {
namespace fs = std::filesystem;
namespace {

// The statistics of one run's frames against the reconstructed mesh: per frame, the share of its
// pixels without a measurement, and the median and p90 of |measured - rendered| over the pixels
// valid in both (the mesh rendered at the pose the frame comes with).
json frameStats(const RunSpec& run, const RayScene& recon) {
  std::unique_ptr<FrameSource> src = makeFrameSource(run);
  json invalid = json::array(), med = json::array(), p90 = json::array();
  RayHits hits;
  std::vector<double> d;
  for (int k = 0; k < src->numFrames(); ++k) {
    const Frame f = src->frame(k, nullptr);
    recon.render(f.K, f.T_W_C, hits, false, true);
    d.clear();
    std::size_t n_invalid = 0;
    for (std::size_t i = 0; i < f.depth.size(); ++i) {
      const float z = f.depth.depth_m[i], r = hits.depth.depth_m[i];
      if (!isValidDepth(z)) {
        ++n_invalid;
        continue;
      }
      if (isValidDepth(r)) d.push_back(std::abs(static_cast<double>(z) - r));
    }
    invalid.push_back(static_cast<double>(n_invalid) / static_cast<double>(f.depth.size()));
    med.push_back(d.empty() ? 0.0 : percentile(d, 0.5));
    p90.push_back(d.empty() ? 0.0 : percentile(d, 0.9));
  }
  return {{"invalid_share", invalid}, {"abs_diff_median_m", med}, {"abs_diff_p90_m", p90}};
}

double medianOf(const json& values) {
  std::vector<double> v;
  for (const auto& x : values) v.push_back(x.get<double>());
  return v.empty() ? 0.0 : percentile(v, 0.5);
}

// The explained share at tau of a method's final mesh: a recording's depth consistency, or a
// simulated run's (quality.depth_consistency).
json explainedAt(const json& report, const std::string& label, double tau) {
  if (!report.contains("methods") || !report["methods"].contains(label)) return nullptr;
  const json& q = report["methods"][label]["summary"]["quality"];
  if (q.is_null()) return nullptr;
  const json& dc = q.value("kind", "") == "depth_consistency" ? q : q.value("depth_consistency", json(nullptr));
  if (dc.is_null()) return nullptr;
  for (const auto& t : dc["per_tau"])
    if (std::abs(t["tau_m"].get<double>() - tau) < 1e-9) return t["explained_ratio"];
  return nullptr;
}

// MABDI's median share of novel pixels per frame.
json novelShare(const json& report, const std::string& label) {
  if (!report.contains("methods") || !report["methods"].contains(label)) return nullptr;
  std::vector<double> v;
  for (const auto& f : report["methods"][label]["frames"])
    if (f.contains("novel_pixels") && f.contains("valid_pixels") && f["valid_pixels"].get<double>() > 0)
      v.push_back(f["novel_pixels"].get<double>() / f["valid_pixels"].get<double>());
  return v.empty() ? json(nullptr) : json(percentile(v, 0.5));
}

}  // namespace

json twinTable(const std::vector<std::string>& runs, const std::vector<json>& reports, const std::vector<json>& frame_stats) {
  json figures = json::array();
  auto row = [&](const std::string& figure, auto value_of) {
    json r = {{"figure", figure}};
    json real = nullptr;
    for (std::size_t i = 0; i < runs.size(); ++i) {
      const json v = value_of(i);
      r[runs[i]] = v;
      if (i == 0) real = v;
      // Each twin against the clip: its ratio, and whether it is within 20%.
      if (i > 0 && v.is_number() && real.is_number() && real.get<double>() != 0) {
        const double ratio = v.get<double>() / real.get<double>();
        r[runs[i] + "_ratio"] = ratio;
        r[runs[i] + "_within_20pct"] = std::abs(ratio - 1.0) <= 0.2;
      }
    }
    figures.push_back(r);
  };
  row("invalid_share_median", [&](std::size_t i) { return json(medianOf(frame_stats[i]["invalid_share"])); });
  row("abs_diff_median_m", [&](std::size_t i) { return json(medianOf(frame_stats[i]["abs_diff_median_m"])); });
  row("abs_diff_p90_m", [&](std::size_t i) { return json(medianOf(frame_stats[i]["abs_diff_p90_m"])); });
  row("mabdi_novel_share_median", [&](std::size_t i) { return novelShare(reports[i], "mabdi"); });
  for (const char* label : {"mabdi", "tsdf"})
    for (double tau : {0.01, 0.05}) {
      const std::string name = std::string(label) + "_explained_" + (tau < 0.02 ? "1cm" : "5cm");
      row(name, [&](std::size_t i) { return explainedAt(reports[i], label, tau); });
    }
  // The ranking of MABDI reference and the TSDF by the share explained at 1 cm.
  json rank = {{"figure", "rank_at_1cm"}};
  std::string real_rank;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const json m = explainedAt(reports[i], "mabdi", 0.01), t = explainedAt(reports[i], "tsdf", 0.01);
    const std::string r = m.is_number() && t.is_number() ? (m.get<double>() > t.get<double>() ? "mabdi" : "tsdf") : "";
    rank[runs[i]] = r;
    if (i == 0) real_rank = r;
    if (i > 0) rank[runs[i] + "_same"] = r == real_rank;
  }
  figures.push_back(rank);
  return {{"runs", runs}, {"figures", figures}};
}

namespace {

// The clip's name in the results: --name, or its folder's.
std::string twinName(const TwinOptions& opt, const std::string& dataset) {
  std::string name = opt.name;
  if (name.empty()) {
    fs::path p = fs::path(dataset);
    if (p.filename().empty()) p = p.parent_path();
    name = p.filename().string();
  }
  if (const std::string why = fileNameProblem(name); !why.empty())
    throw ConfigError("twin", "--name", "\"" + name + "\" (" + why + ")", "a name of letters, digits and _ - . = + ,");
  return name;
}

struct TwinScene {
  TriangleMesh recon;
  std::string mesh_file, scene_file;
};

// 1. The scene: the TSDF's final mesh of the clip, and its poses and camera, written to twin_dir.
TwinScene buildTwinScene(const TwinOptions& opt, const std::string& name, const std::string& dataset, const json& real_run,
                         const json& tsdf_params, const fs::path& twin_dir) {
  const SuiteSpec recon_suite =
      parseSuite({{"name", "twin"}, {"methods", {{"tsdf", tsdf_params}}}, {"runs", {real_run}}}, "twin");
  std::unique_ptr<FrameSource> src = makeFrameSource(recon_suite.runs.at(0));
  std::unique_ptr<Mapper> tsdf = makeMapper("tsdf", tsdf_params, name);
  std::vector<StampedPose> trajectory;
  for (int k = 0; k < src->numFrames(); ++k) {
    const Frame f = src->frame(k, nullptr);
    tsdf->integrate(f);
    trajectory.push_back({f.timestamp_s, f.T_W_C});
  }
  tsdf->finish();
  TwinScene t;
  t.recon = tsdf->extractMesh();
  tsdf.reset();
  t.mesh_file = name + "_mesh.ply";
  t.scene_file = name + "_twin.json";
  const std::string traj_file = name + "_trajectory.txt";
  writePlyBinary(t.recon, (twin_dir / t.mesh_file).string());
  writeTumTrajectory((twin_dir / traj_file).string(), trajectory);
  const Intrinsics& K = src->intrinsics();
  const json scene = {{"name", name + "_twin"},
                      {"description", "The twin of " + dataset + ": its TSDF mesh at " + std::to_string(opt.voxel_size_m) +
                                          " m, its poses and its camera (mabdi-bench twin)."},
                      {"objects", {{{"name", "recon"}, {"mesh", {{"file", t.mesh_file}}}}}},
                      {"sensor", {{"width_px", K.width_px}, {"height_px", K.height_px}, {"fx", K.fx}, {"fy", K.fy}, {"cx", K.cx},
                                  {"cy", K.cy}, {"min_depth_m", K.min_depth_m}, {"max_depth_m", K.max_depth_m}}},
                      {"trajectory", {{"type", "tum"}, {"file", traj_file}}},
                      {"frames", static_cast<int>(trajectory.size())}};
  writeJsonFileAtomic((twin_dir / t.scene_file).string(), scene);
  std::cout << "twin: " << t.recon.numFaces() << " faces reconstructed from " << trajectory.size() << " frames of " << dataset << "\n";
  return t;
}

// 2. The suite of the clip and its twins, with MABDI reference and the TSDF; run_names in its order.
json twinSuite(const TwinOptions& opt, const std::string& name, const json& real_run, const json& tsdf_params,
               const fs::path& scene_path, std::vector<std::string>& run_names) {
  json runs = json::array();
  json real = real_run;
  real["quality"] = {{"taus_m", {0.01, 0.05}}};
  runs.push_back(real);
  run_names = {name};
  for (const auto& noise : opt.noises) {
    json r = {{"name", name + "_twin_" + noise},
              {"scene", scene_path.string()},
              {"noise", noise},
              {"seed", opt.seed},
              {"quality", {{"taus_m", {0.01, 0.05}}, {"depth_consistency", true}}}};
    if (!opt.pose_error.empty()) r["pose_error"] = opt.pose_error;
    const bool tum_preset = opt.camera == "fr1" || opt.camera == "fr2" || opt.camera == "fr3";
    const double ir_f = opt.depth_camera_focal_px >= 0 ? opt.depth_camera_focal_px : (tum_preset ? 585.5 : 0.0);
    if (noise == "structured_light" && ir_f > 0) r["structured_light"] = {{"depth_camera_focal_px", ir_f}};
    runs.push_back(r);
    run_names.push_back(r["name"].get<std::string>());
  }
  return {{"name", "twin_" + name},
          {"description", "A recorded clip and its twins (mabdi-bench twin)."},
          {"methods", {{"mabdi", {{"units", "zbuffer"}}}, {"tsdf", tsdf_params}}},
          {"runs", runs}};
}

// 3. The statistics of each run's frames against the reconstruction, and the table (twin.json).
void writeTwinTable(const TwinOptions& opt, const SuiteSpec& suite, const std::vector<std::string>& run_names, const TwinScene& t,
                    const std::string& dataset, const json& tsdf_params) {
  const fs::path out = opt.out_dir;
  RayScene recon_rays(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
  recon_rays.addMesh(t.recon);
  recon_rays.commit();
  std::vector<json> reports, stats;
  for (std::size_t i = 0; i < suite.runs.size(); ++i) {
    const fs::path rep = out / suite.runs[i].name / "report.json";
    reports.push_back(pathExists(rep) ? readJsonFile(rep.string()) : json::object());
    stats.push_back(frameStats(suite.runs[i], recon_rays));
  }
  json table = twinTable(run_names, reports, stats);
  table["dataset"] = dataset;
  table["noises"] = opt.noises;
  table["pose_error"] = opt.pose_error;
  table["reconstruction"] = {{"method", "tsdf"}, {"params", tsdf_params}, {"faces", t.recon.numFaces()}, {"mesh", "twin/" + t.mesh_file}};
  table["frame_stats"] = json::object();
  for (std::size_t i = 0; i < run_names.size(); ++i) table["frame_stats"][run_names[i]] = stats[i];
  writeJsonFileAtomic((out / "twin.json").string(), table);
}

}  // namespace

int runTwin(const TwinOptions& opt) {
  if (opt.out_dir.empty()) throw ConfigError("twin", "--out", "nothing", "an output folder");
  if (!isDirectory(opt.dataset)) throw IoError(opt.dataset + ": dataset folder not found (expected a TUM RGB-D sequence folder)");
  const fs::path out = opt.out_dir, twin_dir = out / "twin";
  const std::string dataset = fs::absolute(opt.dataset).string();
  const std::string name = twinName(opt, dataset);
  std::error_code ec;
  fs::create_directories(twin_dir, ec);
  if (ec) throw IoError(twin_dir.string() + ": cannot create output folder: " + ec.message());
  json real_run = {{"name", name}, {"dataset", dataset}, {"format", "tum"}};
  if (!opt.camera.empty()) real_run["camera"] = opt.camera;
  if (opt.frames > 0) real_run["frames"] = opt.frames;
  const json tsdf_params = {{"voxel_size_m", opt.voxel_size_m}, {"truncation_vox", 4}, {"extract_every", 5}};
  const TwinScene t = buildTwinScene(opt, name, dataset, real_run, tsdf_params, twin_dir);
  std::vector<std::string> run_names;
  const json suite_json = twinSuite(opt, name, real_run, tsdf_params, twin_dir / t.scene_file, run_names);
  writeJsonFileAtomic((twin_dir / "suite.json").string(), suite_json);
  const SuiteSpec suite = parseSuite(suite_json, (twin_dir / "suite.json").string());
  RunOptions ro;
  ro.out_dir = opt.out_dir;
  ro.threads = opt.threads;
  ro.plots = opt.plots;
  const int code = runSuite(suite, ro);
  writeTwinTable(opt, suite, run_names, t, dataset, tsdf_params);
  runPythonTool("report_html.py", opt.out_dir, true);  // the page again, with the twin's table
  std::cout << "twin: " << (out / "twin.json").string() << "\n";
  return code;
}

}  // namespace mabdi
