#include "harness/outputs/pictures.hpp"

#include <algorithm>
#include <cmath>

#include <iostream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/png_io.hpp"
#include "core/timing.hpp"
#include "scene/scene.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {
namespace fs = std::filesystem;

std::vector<int> progressionFrames(int n, const std::vector<int>& events) {
  if (n <= 0) return {};
  std::vector<int> m;
  for (double q : {0.25, 0.5, 0.75}) m.push_back(std::max(0, static_cast<int>(std::ceil(n * q)) - 1));
  std::vector<bool> replaced(3, false);
  for (int e : events) {
    const int f = std::min(e + 1, n - 1);
    if (f < 0 || f == n - 1) continue;  // the end's panel shows it
    int best = -1;
    for (int j = 0; j < 3; ++j)
      if (!replaced[j] && (best < 0 || std::abs(f - m[j]) < std::abs(f - m[best]))) best = j;
    if (best < 0) break;
    m[best] = f;
    replaced[best] = true;
  }
  m.push_back(n - 1);
  std::sort(m.begin(), m.end());
  m.erase(std::unique(m.begin(), m.end()), m.end());
  return m;
}

RunPictures::RunPictures(const RenderParams& p, const fs::path& run_dir, std::vector<Isometry3d> path_T_W_C,
                         double vfov_deg, int n_frames, const std::vector<int>& events)
    : p_(p), run_dir_(run_dir), path_(std::move(path_T_W_C)), vfov_deg_(vfov_deg), n_frames_(n_frames),
      frames_(progressionFrames(n_frames, events)) {}

RunPictures::~RunPictures() = default;

bool RunPictures::wantsProgression(int k) const {
  return p_.enabled && k + 1 < n_frames_ && std::binary_search(frames_.begin(), frames_.end(), k);
}

const View& RunPictures::overview() {
  if (!overview_) overview_ = std::make_unique<View>(overviewView(bounds_, path_, vfov_deg_, p_));
  return *overview_;
}

namespace {
// One panel: <run>/renders/<file>; returns its path relative to the run folder (as reported).
std::string writePanel(const fs::path& run_dir, const std::string& file, const std::vector<std::uint8_t>& rgb, int w, int h) {
  std::error_code ec;
  fs::create_directories(run_dir / "renders", ec);
  const std::string rel = "renders/" + file;
  writePngRgb8((run_dir / rel).string(), w, h, rgb);
  return rel;
}
}  // namespace

std::string RunPictures::write(const std::string& file, const std::vector<std::uint8_t>& rgb, int w, int h) {
  return writePanel(run_dir_, file, rgb, w, h);
}

namespace {
// A mesh's BVH for pictures: the fastest build (the views cast few rays).
std::unique_ptr<RayScene> picturesBvh(const TriangleMesh& mesh) {
  auto rays = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kLow);
  rays->addMesh(mesh);
  rays->commit();
  return rays;
}
}  // namespace

void RunPictures::drawProgression(const std::string& label, const TriangleMesh& map, int k) {
  if (!p_.enabled) return;
  const auto t0 = Clock::now();
  const auto rays = picturesBvh(map);
  const auto t1 = Clock::now();
  const Picture pic = renderMesh(*rays, map, overview());
  view_s_.push_back(msSince(t1) / 1000.0);
  panels_[label]["frame " + std::to_string(k)] =
      write(label + "_frame" + std::to_string(k) + ".png", shadedRgb(pic), pic.width_px, pic.height_px);
  progression_s_ += msSince(t0) / 1000.0;
}

void RunPictures::deferProgression(const std::string& label, int k, std::size_t faces) {
  if (p_.enabled) deferred_.push_back({label, k, faces});
}

void RunPictures::drawFinal(const std::string& label, const TriangleMesh& mesh, RayScene& rays, int last_frame) {
  if (!p_.enabled || last_frame < 0) return;
  const auto t0 = Clock::now();
  const View last = poseView("last", path_.at(static_cast<std::size_t>(last_frame)), vfov_deg_, p_);
  const float cap_m = static_cast<float>(2.0 * p_.error_scale_m);
  for (const View* v : {&last, &overview()}) {
    const auto tv = Clock::now();
    const Picture pic = renderMesh(rays, mesh, *v, truth_, cap_m);
    json& entry = panels_[label];
    entry[v->name] = write(label + "_" + v->name + ".png", shadedRgb(pic), pic.width_px, pic.height_px);
    if (truth_) entry[v->name + " error"] = write(label + "_" + v->name + "_error.png", errorRgb(pic, p_.error_scale_m), pic.width_px, pic.height_px);
    if (v->name == "overview") entry["frame " + std::to_string(last_frame)] = entry[v->name];
    view_s_.push_back(msSince(tv) / 1000.0);
  }
  final_s_ += msSince(t0) / 1000.0;
  // The earlier maps of an appending method: its final mesh without the triangles added since.
  const auto t1 = Clock::now();
  std::vector<Deferred> mine;
  for (const auto& d : deferred_)
    if (d.label == label) mine.push_back(d);
  std::sort(mine.begin(), mine.end(), [](const Deferred& a, const Deferred& b) { return a.faces > b.faces; });
  std::size_t hidden_from = mesh.numFaces();
  for (const auto& d : mine) {
    if (d.faces > mesh.numFaces()) continue;  // not a prefix after all: no picture
    std::vector<std::uint32_t> hide;
    for (std::size_t f = d.faces; f < hidden_from; ++f) hide.push_back(static_cast<std::uint32_t>(f));
    if (!hide.empty()) {
      rays.hideTriangles(0, hide);
      rays.commit();
    }
    hidden_from = d.faces;
    const auto tv = Clock::now();
    const Picture pic = renderMesh(rays, mesh, overview());
    view_s_.push_back(msSince(tv) / 1000.0);
    panels_[label]["frame " + std::to_string(d.frame)] =
        write(label + "_frame" + std::to_string(d.frame) + ".png", shadedRgb(pic), pic.width_px, pic.height_px);
  }
  progression_s_ += msSince(t1) / 1000.0;
}

namespace {
json poseJson(const Isometry3d& T) {
  const Eigen::Quaterniond q(T.linear());
  return json{{"t_m", {T.translation().x(), T.translation().y(), T.translation().z()}}, {"q_xyzw", {q.x(), q.y(), q.z(), q.w()}}};
}
Isometry3d poseFromJson(const json& j) {
  Isometry3d T = Isometry3d::Identity();
  const auto& t = j.at("t_m");
  const auto& q = j.at("q_xyzw");
  T.linear() = Eigen::Quaterniond(q.at(3).get<double>(), q.at(0).get<double>(), q.at(1).get<double>(), q.at(2).get<double>())
                   .normalized()
                   .toRotationMatrix();
  T.translation() = Vec3d(t.at(0).get<double>(), t.at(1).get<double>(), t.at(2).get<double>());
  return T;
}
}  // namespace

json RunPictures::report() const {
  std::vector<double> v = view_s_;
  std::sort(v.begin(), v.end());
  json views = json::object();
  if (overview_) views["overview"] = poseJson(overview_->T_W_C);
  if (!path_.empty()) views["last"] = poseJson(path_.back());
  return {{"enabled", p_.enabled},
          {"width_px", p_.width_px},
          {"height_px", p_.height_px},
          {"views", views},
          {"progression_frames", frames_},
          {"error", truth_ ? errorColourScale(p_.error_scale_m) : json(nullptr)},
          {"panels", panels_},
          {"files", {{"meshes", "meshes.png"}, {"error", truth_ ? json("error.png") : json(nullptr)}, {"progression", "progression.png"}}},
          {"time_s",
           {{"total", progression_s_ + final_s_},
            {"progression", progression_s_},
            {"final", final_s_},
            {"per_view_median", v.empty() ? json(nullptr) : json(v[v.size() / 2])},
            {"per_view_max", v.empty() ? json(nullptr) : json(v.back())},
            {"views", v.size()}}}};
}

Isometry3d parseTumPose(const std::string& line, const std::string& what) {
  std::istringstream in(line);
  std::vector<double> v;
  double x;
  while (in >> x) v.push_back(x);
  const bool all_read = in.eof();
  if (!all_read || (v.size() != 7 && v.size() != 8))
    throw ConfigError(what, "pose", "\"" + line + "\"", "a TUM line: [timestamp] tx ty tz qx qy qz qw");
  const std::size_t o = v.size() - 7;
  const Eigen::Quaterniond q(v[o + 6], v[o + 3], v[o + 4], v[o + 5]);
  if (std::abs(q.norm() - 1.0) > 1e-3)
    throw ConfigError(what, "pose", "\"" + line + "\"", "a unit quaternion qx qy qz qw (its norm is " + std::to_string(q.norm()) + ")");
  Isometry3d T = Isometry3d::Identity();
  T.linear() = q.normalized().toRotationMatrix();
  T.translation() = Vec3d(v[o], v[o + 1], v[o + 2]);
  return T;
}

namespace {
// One run folder: returns the panels drawn, or -1 when it has no PLY mesh.
int redrawRun(const fs::path& run_dir, const RedrawOptions& o) {
  const std::string report_file = (run_dir / "report.json").string();
  json report = readJsonFile(report_file);
  std::vector<std::pair<std::string, std::string>> meshes;  // label, PLY path
  const json methods = report.value("methods", json::object());
  for (auto it = methods.begin(); it != methods.end(); ++it) {
    const json f = it.value().value("summary", json::object()).value("mesh_file", json(nullptr));
    if (f.is_string() && pathExists(run_dir / f.get<std::string>())) meshes.push_back({it.key(), (run_dir / f.get<std::string>()).string()});
  }
  if (meshes.empty()) return -1;
  const json& run = report.at("run");
  const json& cam = run.at("camera");
  const double vfov = 2.0 * std::atan((cam.at("height_px").get<double>() / 2.0) / cam.at("fy").get<double>()) * 180.0 / M_PI;
  const json views_json = report.value("pictures", json::object()).value("views", json::object());
  std::vector<View> views;
  for (const char* name : {"last", "overview"}) {
    if (o.view != "all" && o.view != name) continue;
    if (!views_json.contains(name)) {
      if (o.view == "all") continue;
      throw ConfigError(report_file, std::string("pictures.views.") + name, "missing",
                        "a report of a run with pictures enabled, or --pose");
    }
    View v = poseView(name, poseFromJson(views_json.at(name)), vfov, o.render);
    views.push_back(v);
  }
  if (o.pose && (o.view == "all" || o.view == "pose")) views.push_back(poseView("pose", *o.pose, vfov, o.render));
  if (o.view == "pose" && !o.pose) throw ConfigError("render", "--view", "pose", "--pose \"tx ty tz qx qy qz qw\" with it");
  if (views.empty()) throw ConfigError(report_file, "pictures.views", "none", "a report of a run with pictures enabled, or --pose");
  // The true surface at the last frame read, for the error pictures (simulated runs).
  std::unique_ptr<RayScene> truth;
  const json scene = run.value("scene_file", run.value("scene", json(nullptr)));
  if (scene.is_string() && !scene.get<std::string>().empty()) {
    const SceneSpec spec = loadScene(scene.get<std::string>());
    const int frames = run.value("frames", spec.frames);
    const SimScene sim(spec, frames);
    truth = std::make_unique<RayScene>(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
    truth->addMesh(sim.surfaceAt(std::max(0, run.value("frames_read", frames) - 1)));
    truth->commit();
  }
  json& pictures = report["pictures"];
  if (!pictures.is_object()) pictures = json::object();
  pictures["enabled"] = true;
  pictures["width_px"] = o.render.width_px;
  pictures["height_px"] = o.render.height_px;
  if (truth) pictures["error"] = errorColourScale(o.render.error_scale_m);
  if (o.pose) pictures["views"]["pose"] = poseJson(*o.pose);
  int drawn = 0;
  for (const auto& entry : meshes) {
    const std::string& label = entry.first;  // a plain name: lambdas below capture it
    const TriangleMesh mesh = readMeshFile(entry.second);
    RayScene rays(RayScene::Layout::kFlat, RayScene::BuildQuality::kLow);
    rays.addMesh(mesh);
    rays.commit();
    for (const View& v : views) {
      const auto t0 = Clock::now();
      const Picture pic = renderMesh(rays, mesh, v, truth.get(), static_cast<float>(2.0 * o.render.error_scale_m));
      auto put = [&](const std::string& key, const std::string& file, const std::vector<std::uint8_t>& rgb) {
        pictures["panels"][label][key] = writePanel(run_dir, file, rgb, pic.width_px, pic.height_px);
        ++drawn;
      };
      put(v.name, label + "_" + v.name + ".png", shadedRgb(pic));
      if (truth) put(v.name + " error", label + "_" + v.name + "_error.png", errorRgb(pic, o.render.error_scale_m));
      std::cout << run_dir.filename().string() << " " << label << " " << v.name << ": " << pic.hits << " pixels of "
                << mesh.numFaces() << " faces in " << msSince(t0) / 1000.0 << " s\n";
    }
  }
  writeJsonFileAtomic(report_file, report);
  return drawn;
}
}  // namespace

int redrawPictures(const std::string& dir, const RedrawOptions& o) {
  o.render.validate("render");
  if (!isDirectory(dir)) throw IoError(dir + ": results folder not found");
  std::vector<fs::path> runs;
  if (pathExists(fs::path(dir) / "report.json")) {
    runs.push_back(dir);
  } else {
    for (const auto& e : fs::directory_iterator(dir))
      if (e.is_directory() && pathExists(e.path() / "report.json")) runs.push_back(e.path());
    std::sort(runs.begin(), runs.end());
  }
  if (runs.empty()) throw IoError(dir + ": no report.json here or in its run folders (expected a results folder of `mabdi-bench run`)");
  int drawn = 0, with_meshes = 0;
  for (const auto& r : runs) {
    const int d = redrawRun(r, o);
    if (d < 0) continue;
    ++with_meshes;
    drawn += d;
  }
  if (with_meshes == 0)
    throw IoError(dir + ": no PLY mesh to render (expected the <method>.ply files that report.json names as mesh_file; "
                        "a suite with \"export_meshes\": false, the default suite main among them, writes none: run it with --export-meshes)");
  return drawn;
}

}  // namespace mabdi
