#include "scene/scene.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "core/errors.hpp"
#include "core/json_util.hpp"
#include "scene/primitives.hpp"

namespace mabdi {
namespace fs = std::filesystem;

std::string sceneDir() {
  if (const char* env = std::getenv("MABDI_SCENE_DIR")) return env;
  return MABDI_SCENE_DIR;
}

std::vector<std::string> builtinSceneNames() {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(sceneDir(), ec))
    if (e.path().extension() == ".json") names.push_back(e.path().stem().string());
  std::sort(names.begin(), names.end());
  return names;
}

int SceneEvent::frameFor(int n) const {
  if (frame >= 0) return frame;
  return static_cast<int>(std::lround(fraction * n)) - 1;
}

Aabb SceneSpec::boundsWithoutFloor() const {
  Aabb b;
  for (const auto& o : objects)
    if (o.in_bounds) b.extend(o.mesh_W.bounds());
  return b;
}

int SceneSpec::objectIndex(const std::string& n) const {
  for (std::size_t i = 0; i < objects.size(); ++i)
    if (objects[i].name == n) return static_cast<int>(i);
  return -1;
}

bool SceneSpec::present(std::size_t i, int k, int n) const {
  // Initial state: absent if the object's earliest event is an appearance.
  std::vector<const SceneEvent*> evs;
  for (const auto& e : events)
    if (e.object == objects[i].name) evs.push_back(&e);
  std::stable_sort(evs.begin(), evs.end(),
                   [n](const SceneEvent* a, const SceneEvent* b) { return a->frameFor(n) < b->frameFor(n); });
  bool p = evs.empty() ? true : !evs.front()->appear;
  for (const SceneEvent* e : evs)
    if (e->frameFor(n) <= k) p = e->appear;
  return p;
}

std::vector<StampedPose> SceneSpec::poses(int n) const {
  if (n < 1) throw ConfigError(file, "frames", std::to_string(n), "a positive number of frames");
  if (trajectory.type == "helix") return helixTrajectory(trajectory.helix, boundsWithoutFloor(), n);
  if (trajectory.type == "line") return lineTrajectory(trajectory.start_m, trajectory.end_m, trajectory.look_at_m, n);
  auto p = readTumTrajectory(trajectory.file);
  if (static_cast<int>(p.size()) > n) p.resize(n);
  return p;
}

namespace {

Vec3d positiveVec3(const JsonObject& o, const std::string& key) {
  const Vec3d v = o.vec3(key);
  if (!(v.array() > 0).all()) o.fail(key, "three positive numbers [x, y, z] in metres");
  return v;
}
double positive(const JsonObject& o, const std::string& key) {
  const double v = o.number(key);
  if (!(v > 0)) o.fail(key, "a positive number");
  return v;
}

SceneObject parseObject(const JsonObject& o, const std::string& scene_file) {
  o.allowOnly({"name", "box", "cylinder", "plane", "mesh", "translate_m", "rotate_deg", "scale", "in_bounds"});
  SceneObject obj;
  obj.name = o.string("name");
  if (obj.name.empty()) o.fail("name", "a non-empty object name");
  obj.in_bounds = o.boolean("in_bounds", true);
  int kinds = 0;
  for (const char* k : {"box", "cylinder", "plane", "mesh"}) kinds += o.has(k) ? 1 : 0;
  if (kinds != 1) o.fail("box", "exactly one of the keys box, cylinder, plane, mesh");
  if (o.has("box")) {
    const JsonObject b = o.object("box");
    b.allowOnly({"size_m", "center_m"});
    obj.mesh_W = makeBox(positiveVec3(b, "size_m"), b.vec3("center_m", Vec3d::Zero()));
  } else if (o.has("cylinder")) {
    const JsonObject c = o.object("cylinder");
    c.allowOnly({"radius_m", "height_m", "facets", "center_m"});
    const int facets = c.integer("facets", 32);
    if (facets < 3 || facets > 4096) c.fail("facets", "an integer in [3, 4096]");
    obj.mesh_W = makeCylinder(positive(c, "radius_m"), positive(c, "height_m"), facets, c.vec3("center_m", Vec3d::Zero()));
  } else if (o.has("plane")) {
    const JsonObject p = o.object("plane");
    p.allowOnly({"center_m", "normal", "size_m"});
    const Vec3d n = p.vec3("normal");
    if (n.norm() < 1e-9) p.fail("normal", "a non-zero normal vector [x, y, z]");
    const json& s = p.raw("size_m");
    if (!s.is_array() || s.size() != 2 || !s[0].is_number() || !s[1].is_number() || !(s[0].get<double>() > 0) ||
        !(s[1].get<double>() > 0))
      p.fail("size_m", "two positive numbers [width, height] in metres");
    obj.mesh_W = makePlane(p.vec3("center_m", Vec3d::Zero()), n, s[0].get<double>(), s[1].get<double>());
  } else {
    const JsonObject m = o.object("mesh");
    m.allowOnly({"file"});
    fs::path path = m.string("file");
    if (path.is_relative()) path = fs::path(scene_file).parent_path() / path;
    try {
      obj.mesh_W = readMeshFile(path.string());
    } catch (const IoError& e) {
      throw IoError(scene_file + ": field '" + o.fieldPath("mesh.file") + "': " + e.what());
    }
  }
  // p_W = translate + R (scale p), R = Rz Ry Rx from rotate_deg.
  const double scale = o.number("scale", 1.0);
  if (!(scale > 0)) o.fail("scale", "a positive uniform scale factor");
  const Vec3d rot = o.vec3("rotate_deg", Vec3d::Zero()) * (M_PI / 180.0);
  Eigen::Affine3d T = Eigen::Affine3d::Identity();
  T.translate(o.vec3("translate_m", Vec3d::Zero()));
  T.rotate(Eigen::AngleAxisd(rot.z(), Vec3d::UnitZ()) * Eigen::AngleAxisd(rot.y(), Vec3d::UnitY()) *
           Eigen::AngleAxisd(rot.x(), Vec3d::UnitX()));
  T.scale(scale);
  obj.mesh_W.transform(T);
  return obj;
}

}  // namespace

SceneSpec parseScene(const json& j, const std::string& file) {
  const JsonObject top(j, file, "");
  top.allowOnly({"name", "description", "objects", "events", "sensor", "trajectory", "frames"});
  SceneSpec s;
  s.file = file;
  s.name = top.string("name", fs::path(file).stem().string());
  s.frames = top.integer("frames", 30);
  if (s.frames < 1) top.fail("frames", "a positive number of frames");
  const auto objs = top.objects("objects");
  if (objs.empty()) top.fail("objects", "a non-empty array of objects");
  for (const auto& o : objs) {
    SceneObject obj = parseObject(o, file);
    if (s.objectIndex(obj.name) >= 0) o.fail("name", "a name not used by another object");
    s.objects.push_back(std::move(obj));
  }
  if (top.has("events")) {
    for (const auto& e : top.objects("events")) {
      e.allowOnly({"object", "action", "frame", "fraction"});
      SceneEvent ev;
      ev.object = e.string("object");
      if (s.objectIndex(ev.object) < 0) e.fail("object", "the name of an object of this scene");
      const std::string a = e.string("action");
      if (a != "appear" && a != "disappear") e.fail("action", "\"appear\" or \"disappear\"");
      ev.appear = a == "appear";
      if (e.has("frame") == e.has("fraction")) e.fail("frame", "exactly one of 'frame' (integer) or 'fraction' (0..1)");
      if (e.has("frame")) {
        ev.frame = e.integer("frame");
        if (ev.frame < 0) e.fail("frame", "a frame index >= 0");
      } else {
        ev.fraction = e.number("fraction");
        if (ev.fraction < 0 || ev.fraction > 1) e.fail("fraction", "a number in [0, 1]");
      }
      s.events.push_back(ev);
    }
  }
  if (top.has("sensor")) {
    const JsonObject so = top.object("sensor");
    so.allowOnly({"width_px", "height_px", "vfov_deg", "fx", "fy", "cx", "cy", "min_depth_m", "max_depth_m"});
    const int w = so.integer("width_px", 640), h = so.integer("height_px", 480);
    if (w < 2 || w > 16384) so.fail("width_px", "an integer in [2, 16384]");
    if (h < 2 || h > 16384) so.fail("height_px", "an integer in [2, 16384]");
    const double vfov = so.number("vfov_deg", 60.0);
    if (!(vfov > 0 && vfov < 180)) so.fail("vfov_deg", "a vertical field of view in (0, 180) degrees");
    s.K = Intrinsics::fromVerticalFov(w, h, vfov, so.number("min_depth_m", 0.8), so.number("max_depth_m", 4.0));
    s.K.fx = so.number("fx", s.K.fx);
    s.K.fy = so.number("fy", s.K.fy);
    s.K.cx = so.number("cx", s.K.cx);
    s.K.cy = so.number("cy", s.K.cy);
    s.K.validate(file + ": sensor");
  }
  if (top.has("trajectory")) {
    const JsonObject t = top.object("trajectory");
    s.trajectory.type = t.string("type", "helix");
    if (s.trajectory.type == "helix") {
      t.allowOnly({"type", "pad_x_m", "pad_z_m", "extent_pad_m", "y_m", "look_y_m", "turns"});
      HelixParams& h = s.trajectory.helix;
      h.pad_x_m = t.number("pad_x_m", h.pad_x_m);
      h.pad_z_m = t.number("pad_z_m", h.pad_z_m);
      h.extent_pad_m = t.number("extent_pad_m", h.extent_pad_m);
      h.turns = t.number("turns", h.turns);
      for (const char* key : {"y_m", "look_y_m"}) {
        if (!t.has(key)) continue;
        const json& v = t.raw(key);
        if (!v.is_array() || v.size() != 2 || !v[0].is_number() || !v[1].is_number())
          t.fail(key, "two numbers [start, end] in metres");
        double& a = std::string(key) == "y_m" ? h.y0_m : h.look_y0_m;
        double& b = std::string(key) == "y_m" ? h.y1_m : h.look_y1_m;
        a = v[0].get<double>();
        b = v[1].get<double>();
      }
    } else if (s.trajectory.type == "line") {
      t.allowOnly({"type", "start_m", "end_m", "look_at_m"});
      s.trajectory.start_m = t.vec3("start_m");
      s.trajectory.end_m = t.vec3("end_m");
      s.trajectory.look_at_m = t.vec3("look_at_m");
    } else if (s.trajectory.type == "tum") {
      t.allowOnly({"type", "file"});
      fs::path p = t.string("file");
      if (p.is_relative()) p = fs::path(file).parent_path() / p;
      s.trajectory.file = p.string();
      if (!fs::exists(p)) t.fail("file", "an existing TUM trajectory file (not found: " + p.string() + ")");
    } else {
      t.fail("type", "one of: helix, line, tum");
    }
  }
  return s;
}

SceneSpec loadScene(const std::string& name_or_path) {
  std::string path = name_or_path;
  if (!fs::exists(path)) {
    const fs::path builtin = fs::path(sceneDir()) / (name_or_path + ".json");
    if (name_or_path.find('/') == std::string::npos && fs::exists(builtin)) {
      path = builtin.string();
    } else {
      throw IoError(name_or_path + ": scene file not found; expected a scene JSON path or a built-in scene (" +
                    joinNames(builtinSceneNames()) + ")");
    }
  }
  return parseScene(readJsonFile(path), path);
}

SimScene::SimScene(const SceneSpec& spec, int frames)
    : spec_(spec), frames_(frames), rays_(RayScene::Layout::kFlat, RayScene::BuildQuality::kHigh) {
  for (const auto& o : spec_.objects) rays_.addMesh(o.mesh_W);
  setFrame(0);
}

void SimScene::setFrame(int k) {
  for (std::size_t i = 0; i < spec_.objects.size(); ++i)
    rays_.setEnabled(static_cast<std::uint32_t>(i), spec_.present(i, k, frames_));
  rays_.commit();
}

std::vector<int> SimScene::eventFrames() const {
  std::vector<int> out;
  for (const auto& e : spec_.events) out.push_back(e.frameFor(frames_));
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

TriangleMesh SimScene::surfaceAt(int k) const {
  TriangleMesh m;
  for (std::size_t i = 0; i < spec_.objects.size(); ++i)
    if (spec_.present(i, k, frames_)) m.append(spec_.objects[i].mesh_W);
  return m;
}

}  // namespace mabdi
