#include "scene/scene.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "core/atomic_file.hpp"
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

int Keyframe::frameFor(int n) const {
  if (frame >= 0) return frame;
  return std::max(0, static_cast<int>(std::lround(fraction * n)) - 1);
}

Isometry3d ObjectMotion::poseAt(int k, int n) const {
  Isometry3d T = Isometry3d::Identity();
  if (kind == "circle") {
    const int f0 = keys.front().frameFor(n), f1 = keys.back().frameFor(n);
    const double t = f1 > f0 ? std::clamp((k - f0) / static_cast<double>(f1 - f0), 0.0, 1.0) : (k >= f1 ? 1.0 : 0.0);
    const double a = start_deg * M_PI / 180.0 + 2.0 * M_PI * turns * t;
    const Vec3d ax = axis.normalized();
    Vec3d e1 = ax.cross(std::abs(ax.z()) < 0.9 ? Vec3d::UnitZ() : Vec3d::UnitX()).normalized();
    const Vec3d e2 = ax.cross(e1);
    T.translation() = center_m + radius_m * (std::cos(a) * e1 + std::sin(a) * e2);
    Eigen::Quaterniond q = keys.front().rotation;
    if (spin) q = Eigen::Quaterniond(Eigen::AngleAxisd(a - start_deg * M_PI / 180.0, ax)) * q;
    T.linear() = q.normalized().toRotationMatrix();
    return T;
  }
  // Keyframes: held before the first and after the last, linear position and slerp between.
  std::size_t j = 0;
  while (j + 1 < keys.size() && keys[j + 1].frameFor(n) <= k) ++j;
  const Keyframe& a = keys[j];
  if (j + 1 >= keys.size() || k <= a.frameFor(n)) {
    T.translation() = a.position_m;
    T.linear() = a.rotation.toRotationMatrix();
    return T;
  }
  const Keyframe& b = keys[j + 1];
  const double t = (k - a.frameFor(n)) / static_cast<double>(b.frameFor(n) - a.frameFor(n));
  T.translation() = a.position_m + (b.position_m - a.position_m) * t;
  T.linear() = a.rotation.slerp(t, b.rotation).normalized().toRotationMatrix();
  return T;
}

std::pair<int, int> ObjectMotion::span(int n) const {
  int first = n, last = -1;
  for (int k = 1; k < n; ++k) {
    if (!poseAt(k, n).isApprox(poseAt(k - 1, n), 1e-12)) {
      first = std::min(first, k);
      last = k;
    }
  }
  return {first, last};
}

Isometry3d SceneSpec::objectPose(std::size_t i, int k, int n) const {
  const int m = objects.at(i).motion;
  return m < 0 ? Isometry3d::Identity() : motions[m].poseAt(k, n);
}

TriangleMesh SceneSpec::objectMeshAt(std::size_t i, int k, int n) const {
  const SceneObject& o = objects.at(i);
  if (o.motion < 0) return o.mesh_W;
  TriangleMesh m = o.mesh_O;
  m.transform(Eigen::Affine3d(objectPose(i, k, n).matrix()));
  return m;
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
  if (trajectory.type == "static") return lineTrajectory(trajectory.start_m, trajectory.start_m, trajectory.look_at_m, n);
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

SceneObject parseObject(const JsonObject& o, const std::string& scene_file, bool moving) {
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
  if (moving) {
    // A moving object's pose comes from its motion: only the scale is applied here.
    for (const char* k : {"translate_m", "rotate_deg"})
      if (o.has(k)) o.fail(k, "no translate_m or rotate_deg on a moving object (its pose comes from its entry in 'motions')");
    obj.mesh_O = std::move(obj.mesh_W);
    obj.mesh_O.transform(Eigen::Affine3d(Eigen::Scaling(scale)));
    obj.mesh_W = TriangleMesh();
    return obj;
  }
  const Vec3d rot = o.vec3("rotate_deg", Vec3d::Zero()) * (M_PI / 180.0);
  Eigen::Affine3d T = Eigen::Affine3d::Identity();
  T.translate(o.vec3("translate_m", Vec3d::Zero()));
  T.rotate(Eigen::AngleAxisd(rot.z(), Vec3d::UnitZ()) * Eigen::AngleAxisd(rot.y(), Vec3d::UnitY()) *
           Eigen::AngleAxisd(rot.x(), Vec3d::UnitX()));
  T.scale(scale);
  obj.mesh_W.transform(T);
  return obj;
}

// rotate_deg [rx, ry, rz] (R = Rz Ry Rx) or quat_xyzw [qx, qy, qz, qw] (unit), identity if neither.
Eigen::Quaterniond parseRotation(const JsonObject& o) {
  if (o.has("rotate_deg") && o.has("quat_xyzw")) o.fail("quat_xyzw", "one of quat_xyzw or rotate_deg, not both");
  if (o.has("rotate_deg")) {
    const Vec3d r = o.vec3("rotate_deg") * (M_PI / 180.0);
    return Eigen::Quaterniond(Eigen::AngleAxisd(r.z(), Vec3d::UnitZ()) * Eigen::AngleAxisd(r.y(), Vec3d::UnitY()) *
                              Eigen::AngleAxisd(r.x(), Vec3d::UnitX()));
  }
  if (!o.has("quat_xyzw")) return Eigen::Quaterniond::Identity();
  const json& q = o.raw("quat_xyzw");
  const char* expect = "a unit quaternion [qx, qy, qz, qw] (norm 1 within 1e-3)";
  if (!q.is_array() || q.size() != 4) o.fail("quat_xyzw", expect);
  for (const auto& v : q)
    if (!v.is_number()) o.fail("quat_xyzw", expect);
  Eigen::Quaterniond r(q[3].get<double>(), q[0].get<double>(), q[1].get<double>(), q[2].get<double>());
  const double norm = r.norm();
  if (!(std::abs(norm - 1.0) <= 1e-3)) o.fail("quat_xyzw", std::string(expect) + "; its norm is " + std::to_string(norm));
  return r.normalized();
}

// "frames": [a, b] or "fractions": [a, b] with a < b: two keyframes at the given pose.
std::vector<Keyframe> parseSpanKeys(const JsonObject& o) {
  if (o.has("frames") == o.has("fractions"))
    o.fail("frames", "exactly one of 'frames' [first, last] (integers) or 'fractions' [first, last] (0..1)");
  const bool fr = o.has("frames");
  const char* key = fr ? "frames" : "fractions";
  const json& v = o.raw(key);
  const std::string expect = fr ? "two frame indices [first, last] with 0 <= first < last" : "two numbers [first, last] with 0 <= first < last <= 1";
  if (!v.is_array() || v.size() != 2) o.fail(key, expect);
  std::vector<Keyframe> keys(2);
  for (int i = 0; i < 2; ++i) {
    if (fr ? !v[i].is_number_integer() : !v[i].is_number()) o.fail(key, expect);
    if (fr)
      keys[i].frame = v[i].get<int>();
    else
      keys[i].fraction = v[i].get<double>();
  }
  if (fr ? !(keys[0].frame >= 0 && keys[0].frame < keys[1].frame)
         : !(keys[0].fraction >= 0 && keys[0].fraction < keys[1].fraction && keys[1].fraction <= 1))
    o.fail(key, expect + "; got " + describe(v));
  keys[0].rotation = keys[1].rotation = parseRotation(o);
  return keys;
}

ObjectMotion parseMotion(const JsonObject& m) {
  m.allowOnly({"object", "keyframes", "line", "circle"});
  ObjectMotion mo;
  mo.object = m.string("object");
  int kinds = 0;
  for (const char* k : {"keyframes", "line", "circle"}) kinds += m.has(k) ? 1 : 0;
  if (kinds != 1) m.fail("keyframes", "exactly one of the keys keyframes, line, circle");
  if (m.has("keyframes")) {
    const auto ks = m.objects("keyframes");
    if (ks.empty()) m.fail("keyframes", "a non-empty array of keyframes {frame|fraction, position_m, quat_xyzw|rotate_deg}");
    for (const auto& k : ks) {
      k.allowOnly({"frame", "fraction", "position_m", "quat_xyzw", "rotate_deg"});
      Keyframe kf;
      if (k.has("frame") == k.has("fraction")) k.fail("frame", "exactly one of 'frame' (integer) or 'fraction' (0..1)");
      if (k.has("frame")) {
        kf.frame = k.integer("frame");
        if (kf.frame < 0) k.fail("frame", "a frame index >= 0");
      } else {
        kf.fraction = k.number("fraction");
        if (!(kf.fraction >= 0 && kf.fraction <= 1)) k.fail("fraction", "a number in [0, 1]");
      }
      if (!mo.keys.empty()) {
        const Keyframe& prev = mo.keys.back();
        if ((prev.frame >= 0) != (kf.frame >= 0))
          k.fail(kf.frame >= 0 ? "frame" : "fraction", "the same kind of time ('frame' or 'fraction') as the keyframes before it");
        if (kf.frame >= 0 ? kf.frame <= prev.frame : kf.fraction <= prev.fraction)
          k.fail(kf.frame >= 0 ? "frame" : "fraction",
                 "a time after the previous keyframe's (" +
                     (kf.frame >= 0 ? std::to_string(prev.frame) : std::to_string(prev.fraction)) + "): keyframes in increasing order");
      }
      kf.position_m = k.vec3("position_m");
      kf.rotation = parseRotation(k);
      mo.keys.push_back(kf);
    }
  } else if (m.has("line")) {
    const JsonObject l = m.object("line");
    l.allowOnly({"from_m", "to_m", "frames", "fractions", "quat_xyzw", "rotate_deg"});
    mo.kind = "line";
    mo.keys = parseSpanKeys(l);
    mo.keys[0].position_m = l.vec3("from_m");
    mo.keys[1].position_m = l.vec3("to_m");
  } else {
    const JsonObject c = m.object("circle");
    c.allowOnly({"center_m", "radius_m", "axis", "turns", "start_deg", "spin", "frames", "fractions", "quat_xyzw", "rotate_deg"});
    mo.kind = "circle";
    mo.keys = parseSpanKeys(c);
    mo.center_m = c.vec3("center_m");
    mo.radius_m = positive(c, "radius_m");
    mo.axis = c.vec3("axis", Vec3d::UnitY());
    if (!(mo.axis.norm() > 1e-9)) c.fail("axis", "a non-zero axis vector [x, y, z]");
    mo.turns = c.number("turns", 1.0);
    if (!(std::abs(mo.turns) > 0)) c.fail("turns", "a non-zero number of turns (negative turns the other way)");
    mo.start_deg = c.number("start_deg", 0.0);
    mo.spin = c.boolean("spin", false);
  }
  return mo;
}

}  // namespace

namespace {

// The scene's "events": objects that appear or disappear at a frame or a fraction of the run.
void parseEvents(const JsonObject& top, SceneSpec& s) {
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

// The scene's "sensor": image size, field of view or focal lengths, principal point, range.
void parseSensor(const JsonObject& top, const std::string& file, SceneSpec& s) {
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

// The scene's "trajectory": helix (its pads, heights and turns), line, static or a TUM file.
void parseTrajectory(const JsonObject& top, const std::string& file, SceneSpec& s) {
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
  } else if (s.trajectory.type == "static") {
    t.allowOnly({"type", "eye_m", "look_at_m"});
    s.trajectory.start_m = s.trajectory.end_m = t.vec3("eye_m");
    s.trajectory.look_at_m = t.vec3("look_at_m");
    if ((s.trajectory.look_at_m - s.trajectory.start_m).norm() < 1e-9) t.fail("look_at_m", "a point other than eye_m");
  } else if (s.trajectory.type == "tum") {
    t.allowOnly({"type", "file"});
    fs::path p = t.string("file");
    if (p.is_relative()) p = fs::path(file).parent_path() / p;
    s.trajectory.file = p.string();
    if (!pathExists(p)) t.fail("file", "an existing TUM trajectory file (not found: " + p.string() + ")");
  } else {
    t.fail("type", "one of: helix, line, static, tum");
  }
}

}  // namespace

SceneSpec parseScene(const json& j, const std::string& file) {
  const JsonObject top(j, file, "");
  top.allowOnly({"name", "description", "objects", "events", "motions", "sensor", "trajectory", "frames"});
  SceneSpec s;
  s.file = file;
  s.name = top.string("name", fs::path(file).stem().string());
  s.frames = top.integer("frames", 30);
  if (s.frames < 1) top.fail("frames", "a positive number of frames");
  const auto objs = top.objects("objects");
  if (objs.empty()) top.fail("objects", "a non-empty array of objects");
  // Motions first: a moving object's mesh is kept in its own frame.
  if (top.has("motions")) {
    for (const auto& m : top.objects("motions")) {
      ObjectMotion mo = parseMotion(m);
      for (const auto& other : s.motions)
        if (other.object == mo.object) m.fail("object", "an object without another motion (two motions for '" + mo.object + "')");
      bool known = false;
      for (const auto& o : objs) known = known || (o.has("name") && o.raw("name").is_string() && o.raw("name").get<std::string>() == mo.object);
      if (!known) m.fail("object", "the name of an object of this scene ('" + mo.object + "' is not one)");
      s.motions.push_back(std::move(mo));
    }
  }
  for (const auto& o : objs) {
    const std::string nm = o.has("name") && o.raw("name").is_string() ? o.raw("name").get<std::string>() : "";
    int motion = -1;
    for (std::size_t m = 0; m < s.motions.size(); ++m)
      if (s.motions[m].object == nm) motion = static_cast<int>(m);
    SceneObject obj = parseObject(o, file, motion >= 0);
    if (s.objectIndex(obj.name) >= 0) o.fail("name", "a name not used by another object");
    obj.motion = motion;
    if (motion >= 0) {  // placed at its first pose for the bounds of the helix
      obj.mesh_W = obj.mesh_O;
      obj.mesh_W.transform(Eigen::Affine3d(s.motions[motion].poseAt(0, s.frames).matrix()));
    }
    s.objects.push_back(std::move(obj));
  }
  if (top.has("events")) parseEvents(top, s);
  if (top.has("sensor")) parseSensor(top, file, s);
  if (top.has("trajectory")) parseTrajectory(top, file, s);
  return s;
}

SceneSpec loadScene(const std::string& name_or_path) {
  std::string path = name_or_path;
  if (!pathExists(path)) {
    const fs::path builtin = fs::path(sceneDir()) / (name_or_path + ".json");
    if (name_or_path.find('/') == std::string::npos && pathExists(builtin)) {
      path = builtin.string();
    } else {
      throw IoError(name_or_path + ": scene file not found; expected a scene JSON path or a built-in scene (" +
                    joinNames(builtinSceneNames()) + ")");
    }
  }
  return parseScene(readJsonFile(path), path);
}

SimScene::SimScene(const SceneSpec& spec, int frames)
    : spec_(spec),
      frames_(frames),
      // Static scenes stay flat (one BVH over every object); moving objects need instances.
      rays_(spec.motions.empty() ? RayScene::Layout::kFlat : RayScene::Layout::kInstanced, RayScene::BuildQuality::kHigh) {
  for (const auto& o : spec_.objects) rays_.addMesh(o.motion < 0 ? o.mesh_W : o.mesh_O);
  setFrame(0);
}

void SimScene::setFrame(int k) {
  for (std::size_t i = 0; i < spec_.objects.size(); ++i) {
    rays_.setEnabled(static_cast<std::uint32_t>(i), spec_.present(i, k, frames_));
    if (spec_.objects[i].motion >= 0) rays_.setTransform(static_cast<std::uint32_t>(i), spec_.objectPose(i, k, frames_));
  }
  rays_.commit();
}

std::vector<MotionSpan> SimScene::motionSpans() const {
  std::vector<MotionSpan> out;
  for (const auto& m : spec_.motions) {
    const auto sp = m.span(frames_);
    if (sp.first <= sp.second) out.push_back({m.object, sp.first, sp.second});
  }
  return out;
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
    if (spec_.present(i, k, frames_)) m.append(spec_.objectMeshAt(i, k, frames_));
  return m;
}

}  // namespace mabdi
