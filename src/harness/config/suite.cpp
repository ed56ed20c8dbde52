#include "harness/config/suite.hpp"

#include <algorithm>
#include <cmath>
#include <cctype>
#include <filesystem>
#include <set>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "harness/config/registry.hpp"
#include "plugin/plugin_host.hpp"
#include "sensor/noise.hpp"

namespace mabdi {
namespace fs = std::filesystem;

std::string suiteDir() {
  if (const char* env = std::getenv("MABDI_SUITE_DIR")) return env;
  return MABDI_SUITE_DIR;
}

std::vector<std::string> builtinSuiteNames() {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(suiteDir(), ec))
    if (e.path().extension() == ".json") names.push_back(e.path().stem().string());
  std::sort(names.begin(), names.end());
  return names;
}

namespace {

std::string valueName(const json& v) {
  std::string s = v.is_string() ? v.get<std::string>() : v.dump();
  for (char& c : s)
    if (c == '/' || c == ' ' || c == '"') c = '_';
  return s;
}

}  // namespace

std::string pythonMethodName(const std::string& target, const std::string& base_dir, const std::string& file,
                             const std::string& field) {
  constexpr const char* kForm = "\"FILE.py:Class\" (FILE relative to the suite file) or \"module:Class\"";
  const std::string got = "\"" + target + "\"";
  const std::size_t colon = target.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == target.size()) throw ConfigError(file, field, got, kForm);
  std::string where = target.substr(0, colon);
  const std::string cls = target.substr(colon + 1);
  for (unsigned char c : cls)
    if (!(std::isalnum(c) || c == '_')) throw ConfigError(file, field, got, std::string(kForm) + ": a class name of letters, digits and _");
  if (where.find('/') != std::string::npos || fs::path(where).extension() == ".py") {
    fs::path p(where);
    const fs::path beside = fs::path(base_dir) / p;
    if (!p.is_absolute() && !base_dir.empty() && pathExists(beside)) p = beside;
    if (!pathExists(p))
      throw IoError(file + ": " + field + ": " + where + ": no such file (looked " +
                    (base_dir.empty() ? std::string() : "beside the suite file, " + beside.string() + ", and ") +
                    "in the working folder); expected " + kForm);
    where = fs::absolute(p).lexically_normal().string();
  }
  if (!providerOf("python:"))
    throw ConfigError(file, field, got,
                      std::string(kForm) + ", in a mabdi-bench built with Python (MABDI_BUILD_PYTHON=ON, the default of tools/bootstrap.sh); this one has none");
  return "python:" + where + ":" + cls;
}

std::string fileNameProblem(const std::string& name) {
  if (name.empty()) return "it is empty";
  if (name == "." || name == "..") return "it names a folder ('" + name + "')";
  if (name.size() > 200) return "it is longer than 200 characters";
  for (unsigned char c : name)
    if (!(std::isalnum(c) || c == '_' || c == '-' || c == '.' || c == '=' || c == '+' || c == ','))
      return std::string("it holds the character ") + (std::isprint(c) ? std::string("'") + static_cast<char>(c) + "'" : "code " + std::to_string(c));
  return "";
}

namespace {
constexpr const char* kNameForm = "a name of letters, digits and _ - . = + , (it becomes a file or folder name under --out)";

// A Python method's registry name from its entry's "python" (pythonMethodName, suite.hpp).
std::string pythonMethodOf(const JsonObject& entry) {
  if (entry.has("method")) entry.fail("method", "no \"method\" beside \"python\": the Python class is the method");
  return pythonMethodName(entry.string("python"), fs::path(entry.file()).parent_path().string(), entry.file(),
                          entry.fieldPath("python"));
}

// Method specs from a "methods" object: label -> {"method": name?, params...} or {"python": ..., params...}.
std::vector<MethodSpec> parseMethods(const JsonObject& parent, const std::string& key) {
  const JsonObject m = parent.object(key);
  std::vector<MethodSpec> out;
  const json& raw = parent.raw(key);
  for (auto it = raw.begin(); it != raw.end(); ++it) {
    const JsonObject entry = m.object(it.key());
    if (const std::string why = fileNameProblem(it.key()); !why.empty())
      throw ConfigError(m.file(), m.fieldPath(it.key()), "the label \"" + it.key() + "\" (" + why + ")", kNameForm);
    MethodSpec spec;
    spec.label = it.key();
    spec.params = it.value();
    if (entry.has("python")) {
      spec.method = pythonMethodOf(entry);
      spec.params.erase("python");
      out.push_back(spec);
      continue;
    }
    spec.method = entry.string("method", it.key());
    const auto names = mapperNames();
    if (std::find(names.begin(), names.end(), spec.method) == names.end())
      entry.fail("method", "one of: " + joinNames(names) + " (or a label whose 'method' names one; a plugin's method needs its plugin in the suite's \"plugins\" or --plugin)");
    spec.params.erase("method");
    out.push_back(spec);
  }
  if (out.empty()) parent.fail(key, "an object with at least one method, e.g. {\"mabdi\": {}}");
  return out;
}

// The grid's suffix of a name: "+k1=v1,k2=v2" for the swept values (empty when none).
std::string gridSuffix(const json& swept) {
  std::string out;
  for (auto it = swept.begin(); it != swept.end(); ++it) out += (out.empty() ? "+" : ",") + it.key() + "=" + valueName(it.value());
  return out;
}

// A method whose parameters hold lists: one variant per combination of their values (the product,
// parameters in key order), labelled "<label>+<param>=<value>,...".
std::vector<MethodSpec> expandMethod(const MethodSpec& m, const std::string& file) {
  MethodSpec base = m;
  if (base.base_label.empty()) base.base_label = m.label;  // a variant already (--set on one) keeps its values
  std::vector<MethodSpec> vars{base};
  for (auto it = m.params.begin(); it != m.params.end(); ++it) {
    if (!it.value().is_array()) continue;
    if (it.value().empty())
      throw ConfigError(file, "methods." + m.label + "." + it.key(), "[] (an empty list)", "a value, or a non-empty list of values (a grid)");
    std::vector<MethodSpec> next;
    for (const auto& v : vars)
      for (const auto& val : it.value()) {
        MethodSpec nv = v;
        nv.params[it.key()] = val;
        nv.swept[it.key()] = val;
        next.push_back(nv);
      }
    vars = next;
  }
  for (auto& v : vars) v.label = v.base_label + gridSuffix(v.swept);
  return vars;
}

// The run fields that may hold a list (a grid over runs).
constexpr const char* kRunGridFields[] = {"scene", "noise", "seed", "frames"};

// A run object whose grid fields hold lists: one object per combination, each with the values it
// takes (field -> value).
std::vector<std::pair<json, json>> expandRunGrid(const JsonObject& r, const json& raw) {
  std::vector<std::pair<json, json>> out{{raw, json::object()}};
  for (const char* f : kRunGridFields) {
    if (!r.has(f) || !r.raw(f).is_array()) continue;
    if (r.raw(f).empty()) r.fail(f, "a value, or a non-empty list of values (a grid)");
    std::vector<std::pair<json, json>> next;
    for (const auto& [j, swept] : out)
      for (const auto& val : r.raw(f)) {
        auto nj = j;
        auto ns = swept;
        nj[f] = val;
        ns[f] = val;
        next.emplace_back(nj, ns);
      }
    out = next;
  }
  return out;
}

// A run's layers measurement, and the sensor model and pose error it names.
void parseRunSensing(const JsonObject& r, RunSpec& run) {
  if (r.has("layers")) {
    const json& l = r.raw("layers");
    if (l.is_boolean()) {
      run.layers = l.get<bool>();
    } else {
      const JsonObject lo = r.object("layers");
      lo.allowOnly({"enabled", "every", "stride_px", "window_m"});
      run.layers = lo.boolean("enabled", true);
      run.layers_every = lo.integer("every", run.layers_every);
      if (run.layers_every < 1 || run.layers_every > 100000) lo.fail("every", "a frame count in [1, 100000]");
      run.layers_stride_px = lo.integer("stride_px", run.layers_stride_px);
      if (run.layers_stride_px < 1 || run.layers_stride_px > 64) lo.fail("stride_px", "a pixel stride in [1, 64]");
      run.layers_window_m = lo.number("window_m", run.layers_window_m);
      if (!(run.layers_window_m > 0 && run.layers_window_m <= 1)) lo.fail("window_m", "a depth window in (0, 1] metres");
    }
  }
  run.sensor_model = r.string("sensor_model", "");
  const bool simulated = r.has("scene");
  if (r.has("calibrate")) {
    if (simulated) r.fail("calibrate", "no calibrate in a simulated run (its sensor is its noise model); only in dataset runs");
    run.calibrate = r.boolean("calibrate", true);
  }
  if (r.has("clock_offset_ms")) {
    if (simulated) r.fail("clock_offset_ms", "no clock offset in a simulated run; only in dataset runs");
    const double ms = r.number("clock_offset_ms");
    if (!(std::abs(ms) <= 1000)) r.fail("clock_offset_ms", "a clock offset in [-1000, 1000] ms");
    run.clock_offset_ms = ms;
  }
  if (r.has("pose_error") && r.raw("pose_error").is_object()) {
    // Simulated runs: the error model of the handed-over poses.
    if (!simulated) r.fail("pose_error", "a preset or \"T_MM,ROT_DEG[,TIME_MS]\" (a recording's poses carry their own error)");
    const JsonObject po = r.object("pose_error");
    po.allowOnly({"model", "t_mm", "rot_deg", "time_ms", "clock_offset_ms"});
    run.pose_noise.model = po.string("model", "white");
    if (run.pose_noise.model != "white" && run.pose_noise.model != "walk") po.fail("model", "one of: white, walk");
    const double t_mm = po.number("t_mm", 0), deg = po.number("rot_deg", 0);
    if (!(t_mm >= 0 && t_mm <= 1000)) po.fail("t_mm", "a sigma in [0, 1000] mm");
    if (!(deg >= 0 && deg <= 90)) po.fail("rot_deg", "a sigma in [0, 90] degrees");
    run.pose_noise.t_m = t_mm / 1000.0;
    run.pose_noise.rot_rad = deg * SigmaModel::kPi / 180.0;
    const double ms = po.number("time_ms", 0);
    if (!(ms >= 0 && ms <= 1000)) po.fail("time_ms", "a sigma in [0, 1000] ms");
    run.pose_noise.time_s = ms / 1000.0;
    const double clock_ms = po.number("clock_offset_ms", 0);
    if (!(std::abs(clock_ms) <= 1000)) po.fail("clock_offset_ms", "a clock offset in [-1000, 1000] ms");
    run.pose_noise.clock_offset_s = clock_ms / 1000.0;
    run.pose_error = "";
    return;
  }
  run.pose_error = r.string("pose_error", "");
  // Checked now, so that a bad name fails the suite, not its run.
  SigmaModel check;
  applySensorNames(check, run.sensor_model, run.pose_error, r.file() + ": " + r.fieldPath("pose_error"));
  if (simulated && !run.pose_error.empty()) {
    // A preset or "T_MM,ROT_DEG": white noise of that size (a simulation's clock is exact).
    run.pose_noise.model = check.pose_t_m > 0 || check.pose_rot_rad > 0 || check.pose_time_s > 0 ? "white" : "none";
    run.pose_noise.t_m = check.pose_t_m;
    run.pose_noise.rot_rad = check.pose_rot_rad;
    run.pose_noise.time_s = check.pose_time_s;
  }
}

QualityParams parseQuality(const JsonObject& q, QualityParams p) {
  q.allowOnly({"taus_m", "sigmas", "every", "max_samples", "max_reference", "seed", "enabled", "depth_consistency"});
  p.depth_consistency = q.boolean("depth_consistency", p.depth_consistency);
  if (q.has("sigmas")) {
    const json& t = q.raw("sigmas");
    if (!t.is_array()) q.fail("sigmas", "an array of positive multiples of the sensor's sigma(z)");
    p.sigmas.clear();
    for (const auto& v : t) {
      if (!v.is_number() || !(v.get<double>() > 0 && v.get<double>() <= 100))
        q.fail("sigmas", "an array of multiples of the sensor's sigma(z) in (0, 100]");
      p.sigmas.push_back(v.get<double>());
    }
  }
  if (q.has("taus_m")) {
    const json& t = q.raw("taus_m");
    if (!t.is_array() || t.empty()) q.fail("taus_m", "a non-empty array of positive distances in metres");
    p.taus_m.clear();
    for (const auto& v : t) {
      if (!v.is_number() || !(v.get<double>() > 0)) q.fail("taus_m", "a non-empty array of positive distances in metres");
      p.taus_m.push_back(v.get<double>());
    }
  }
  p.every = q.integer("every", p.every);
  if (p.every < 0) q.fail("every", "a frame count >= 0 (0: final mesh only)");
  const int ms = q.integer("max_samples", static_cast<int>(p.max_samples));
  if (ms < 1000) q.fail("max_samples", "an integer >= 1000");
  p.max_samples = static_cast<std::size_t>(ms);
  const int mr = q.integer("max_reference", static_cast<int>(p.max_reference));
  if (mr < 1000) q.fail("max_reference", "an integer >= 1000");
  p.max_reference = static_cast<std::size_t>(mr);
  p.enabled = q.boolean("enabled", p.enabled);
  return p;
}

}  // namespace

// The suite's "plugins", loaded: their methods are named like the built-ins.
void loadSuitePlugins(const JsonObject& top, const std::string& file, SuiteSpec& s) {
  if (!top.has("plugins")) return;
  const json& pl = top.raw("plugins");
  if (!pl.is_array()) top.fail("plugins", "a list of plugins: .so paths (relative to the suite file) or names N (libmabdi_N.so)");
  for (std::size_t i = 0; i < pl.size(); ++i) {
    const std::string field = top.fieldPath("plugins") + "[" + std::to_string(i) + "]";
    if (!pl[i].is_string()) throw ConfigError(file, field, describe(pl[i]), "a plugin's .so path or name, as a string");
    try {
      const std::string path = resolvePluginPath(pl[i].get<std::string>(), fs::path(file).parent_path().string());
      loadPlugin(path);
      s.plugins.push_back(path);
    } catch (const IoError& e) {
      throw IoError(file + ": " + field + ": " + e.what());
    } catch (const ConfigError& e) {
      throw ConfigError(file + ": " + field + ": " + e.what());
    }
  }
}

// A run's scene-truth measurements: stale faces and missing surface (true, or their settings).
void parseRunTruth(const JsonObject& r, RunSpec& run) {
  if (r.has("stale_faces")) {
    const json& sf = r.raw("stale_faces");
    if (sf.is_boolean()) {
      run.stale_faces = sf.get<bool>();
    } else {
      const JsonObject so = r.object("stale_faces");
      so.allowOnly({"enabled", "distance_m", "distance_sigmas", "max_samples"});
      run.stale_faces = so.boolean("enabled", true);
      run.stale_distance_m = so.number("distance_m", run.stale_distance_m);
      if (!(run.stale_distance_m > 0)) so.fail("distance_m", "a positive distance in metres");
      run.stale_distance_sigmas = so.number("distance_sigmas", 0.0);
      if (!(run.stale_distance_sigmas >= 0 && run.stale_distance_sigmas <= 100))
        so.fail("distance_sigmas", "a tolerance in [0, 100] sigmas of the run's sensor model (0: distance_m)");
      run.stale_max_samples = so.integer("max_samples", run.stale_max_samples);
      if (run.stale_max_samples < 1000) so.fail("max_samples", "an integer >= 1000");
    }
  }
  if (r.has("missing_surface")) {
    const json& ms = r.raw("missing_surface");
    if (ms.is_boolean()) {
      run.missing_surface = ms.get<bool>();
    } else {
      const JsonObject mo = r.object("missing_surface");
      mo.allowOnly({"enabled", "spacing_m", "max_samples"});
      run.missing_surface = mo.boolean("enabled", true);
      run.missing_spacing_m = mo.number("spacing_m", run.missing_spacing_m);
      if (!(run.missing_spacing_m >= 0.002 && run.missing_spacing_m <= 1.0))
        mo.fail("spacing_m", "a sample spacing in [0.002, 1] metres");
      run.missing_max_samples = mo.integer("max_samples", run.missing_max_samples);
      if (run.missing_max_samples < 1000) mo.fail("max_samples", "an integer >= 1000");
    }
  }
}

// A run's frames: the format and camera of a dataset, the frame range, the noise and the seed.
void parseRunFrames(const JsonObject& r, RunSpec& run) {
  run.format = r.string("format", "tum");
  run.camera = r.string("camera", "");
  if (run.format != "tum") r.fail("format", "\"tum\" (the TUM RGB-D layout)");
  run.frames = r.integer("frames", -1);
  if (r.has("frames") && run.frames < 1) r.fail("frames", "a positive number of frames");
  run.first_frame = r.integer("first_frame", 0);
  if (run.first_frame < 0) r.fail("first_frame", "a frame index >= 0");
  run.stride = r.integer("stride", 1);
  if (run.stride < 1) r.fail("stride", "an integer >= 1");
  run.noise = r.string("noise", "none");
  if (run.noise != "none" && run.noise != "zbuffer" && run.noise != "kinect" && run.noise != "structured_light")
    r.fail("noise", "one of: none, zbuffer, kinect, structured_light (or a list of them)");
  if (r.has("structured_light")) {
    run.structured_light = r.raw("structured_light");
    StructuredLightParams sl;
    paramsFromJson(sl, run.structured_light, r.file() + ": " + r.fieldPath("structured_light"));
    sl.validate(r.file() + ": " + r.fieldPath("structured_light"));
  }
  if (r.has("seed") && (!r.raw("seed").is_number_unsigned())) r.fail("seed", "a non-negative integer (or a list of them)");
  run.seed = r.has("seed") ? r.raw("seed").get<std::uint64_t>() : 1;
}

// A run's methods: the suite's, with the run's overrides merged in and its "only" applied, each
// expanded into the variants of its grid.
std::vector<MethodSpec> runMethods(const JsonObject& r, const std::vector<MethodSpec>& suite_methods, const std::string& file) {
  // Methods: the suite's, with this run's overrides merged in.
  std::vector<MethodSpec> methods = suite_methods;
  if (r.has("methods")) {
    const JsonObject ov = r.object("methods");
    const json& raw = r.raw("methods");
    for (auto it = raw.begin(); it != raw.end(); ++it) {
      auto m = std::find_if(methods.begin(), methods.end(), [&](const MethodSpec& x) { return x.label == it.key(); });
      if (m == methods.end()) {
        std::vector<std::string> labels;
        for (const auto& x : methods) labels.push_back(x.label);
        ov.fail(it.key(), "a method of the suite: " + joinNames(labels));
      }
      ov.object(it.key());  // must be an object
      for (auto p = it.value().begin(); p != it.value().end(); ++p) m->params[p.key()] = p.value();
    }
  }
  // "only": this run runs these methods of the suite, not all of them.
  if (r.has("only")) {
    const json& only = r.raw("only");
    std::vector<std::string> labels;
    for (const auto& x : methods) labels.push_back(x.label);
    if (!only.is_array() || only.empty()) r.fail("only", "a non-empty list of method labels of the suite: " + joinNames(labels));
    std::vector<MethodSpec> kept;
    for (const auto& l : only) {
      auto m = l.is_string() ? std::find_if(methods.begin(), methods.end(), [&](const MethodSpec& x) { return x.label == l.get<std::string>(); })
                             : methods.end();
      if (m == methods.end()) r.fail("only", "method labels of the suite (" + joinNames(labels) + "), not " + l.dump());
      kept.push_back(*m);
    }
    methods = kept;
  }
  std::vector<MethodSpec> variants;
  std::set<std::string> labels;
  for (const auto& m : methods)
    for (auto& v : expandMethod(m, file)) {
      if (!labels.insert(v.label).second)
        throw ConfigError(file, "methods." + m.label, "the variant label \"" + v.label + "\" twice", "grid values that give every variant its own label");
      variants.push_back(v);
    }
  return variants;
}

// Repetition `rep` of a run (of one grid point): its name and seed; every method's parameters
// validated now, before anything runs.
RunSpec repetition(const JsonObject& r, const RunSpec& run, const std::vector<MethodSpec>& variants, const json& grid_swept, int rep,
                   int reps, std::set<std::string>& names, const std::string& file) {
  RunSpec e = run;
  e.base_name = run.name;
  e.rep = rep;
  e.seed = run.seed + static_cast<std::uint64_t>(rep);
  e.swept = grid_swept;
  json name_parts = grid_swept;
  if (reps > 1) name_parts["rep"] = rep;
  e.name = run.name + gridSuffix(name_parts);
  e.methods = variants;
  if (const std::string why = fileNameProblem(e.name); !why.empty())
    throw ConfigError(r.file(), r.fieldPath("name"), "the grid's run name \"" + e.name + "\" (" + why + ")",
                      "grid values that make names of letters, digits and _ - . = + ,");
  for (const auto& m : e.methods)
    if (const std::string why = fileNameProblem(m.label); !why.empty())
      throw ConfigError(r.file(), "methods." + m.base_label, "the grid's label \"" + m.label + "\" (" + why + ")",
                        "grid values that make names of letters, digits and _ - . = + ,");
  if (!names.insert(e.name).second) r.fail("name", "a run name not used by another run (\"" + e.name + "\" repeats)");
  for (const auto& m : e.methods) validateMethodParams(m.method, m.params, file + ": runs[" + e.name + "]");
  return e;
}

SuiteSpec parseSuite(const json& j, const std::string& file) {
  const JsonObject top(j, file, "");
  top.allowOnly({"name", "description", "plugins", "methods", "runs", "quality", "render", "repetitions", "export_meshes"});
  SuiteSpec s;
  s.file = file;
  // Plugins first: their methods are named like the built-ins below.
  loadSuitePlugins(top, file, s);
  s.name = top.string("name", fs::path(file).stem().string());
  const std::vector<MethodSpec> suite_methods = parseMethods(top, "methods");
  QualityParams suite_quality;
  if (top.has("quality")) suite_quality = parseQuality(top.object("quality"), suite_quality);
  RenderParams suite_render;
  auto parseRender = [&](const json& value, RenderParams p, const std::string& where) {
    paramsFromJson(p, value, file + ": " + where);
    p.validate(file + ": " + where);
    return p;
  };
  if (top.has("render")) suite_render = parseRender(top.raw("render"), suite_render, "render");
  const auto runs = top.objects("runs");
  if (runs.empty()) top.fail("runs", "a non-empty array of runs");
  const int suite_reps = top.integer("repetitions", 1);
  if (suite_reps < 1 || suite_reps > 1000) top.fail("repetitions", "a repetition count in [1, 1000]");
  std::set<std::string> names;
  for (std::size_t ri = 0; ri < runs.size(); ++ri) {
    const JsonObject& r0 = runs[ri];
    r0.allowOnly({"name", "scene", "dataset", "format", "camera", "frames", "first_frame", "stride", "noise", "seed", "methods", "only",
                  "quality", "render", "stale_faces", "missing_surface", "repetitions", "layers", "sensor_model", "pose_error", "structured_light",
                  "export_meshes", "calibrate", "clock_offset_ms"});
    const int reps = r0.integer("repetitions", suite_reps);
    if (reps < 1 || reps > 1000) r0.fail("repetitions", "a repetition count in [1, 1000]");
    const auto grid = expandRunGrid(r0, top.raw("runs")[ri]);
    for (const auto& [grid_json, grid_swept] : grid) {
    const JsonObject r(grid_json, file, top.fieldPath("runs") + "[" + std::to_string(ri) + "]");
    RunSpec run;
    run.name = r.string("name");
    if (const std::string why = fileNameProblem(run.name); !why.empty())
      throw ConfigError(r.file(), r.fieldPath("name"), "\"" + run.name + "\" (" + why + ")", kNameForm);
    if (r.has("scene") == r.has("dataset")) r.fail("scene", "exactly one of 'scene' (a simulated scene) or 'dataset' (a recorded sequence)");
    run.scene = r.string("scene", "");
    run.dataset = r.string("dataset", "");
    // Relative scene files and datasets are found next to the suite file first, and named by an
    // absolute path: a cell's id must not depend on how the suite's path was spelled (a relative
    // one here, the absolute one that an isolated cell's child or a Slurm task is given).
    auto besideSuite = [&](const std::string& p) {
      if (p.empty() || fs::path(p).is_absolute()) return p;
      const fs::path beside = fs::path(file).parent_path() / p;
      return pathExists(beside) ? fs::absolute(beside).string() : p;
    };
    if (run.scene.find('/') != std::string::npos || fs::path(run.scene).extension() == ".json") run.scene = besideSuite(run.scene);
    run.dataset = besideSuite(run.dataset);
    run.quality = r.has("quality") ? parseQuality(r.object("quality"), suite_quality) : suite_quality;
    run.render = r.has("render") ? parseRender(r.raw("render"), suite_render, "runs." + run.name + ".render") : suite_render;
    run.export_meshes = r.boolean("export_meshes", top.boolean("export_meshes", true));
    parseRunTruth(r, run);
    parseRunSensing(r, run);
    parseRunFrames(r, run);
    const std::vector<MethodSpec> variants = runMethods(r, suite_methods, file);
    for (int rep = 0; rep < reps; ++rep) s.runs.push_back(repetition(r, run, variants, grid_swept, rep, reps, names, file));
    }  // grid
  }
  return s;
}

SuiteSpec loadSuite(const std::string& name_or_path) {
  std::string path = name_or_path;
  if (!pathExists(path)) {
    const fs::path builtin = fs::path(suiteDir()) / (name_or_path + ".json");
    if (name_or_path.find('/') == std::string::npos && pathExists(builtin))
      path = builtin.string();
    else
      throw IoError(name_or_path + ": suite not found; expected a suite JSON path or a built-in suite (" +
                    joinNames(builtinSuiteNames()) + ")");
  }
  return parseSuite(readJsonFile(path), path);
}

namespace {

// --set LABEL.PARAM=VALUE on one run's methods (a JSON list VALUE: a grid), each variant validated.
void applySets(RunSpec& r, const std::vector<std::string>& sets) {
  for (const auto& set : sets) {
    const auto dot = set.find('.'), eq = set.find('=');
    if (dot == std::string::npos || eq == std::string::npos || eq < dot)
      throw ConfigError("--set", "--set", "\"" + set + "\"", "METHOD.PARAM=VALUE, e.g. tsdf.voxel_size_m=0.02");
    const std::string label = set.substr(0, dot), param = set.substr(dot + 1, eq - dot - 1), value = set.substr(eq + 1);
    json v;
    try {
      v = json::parse(value);
    } catch (...) {
      v = value;  // a bare word is a string
    }
    bool found = false;
    std::vector<MethodSpec> methods;
    for (auto m : r.methods) {
      if (m.label == label || m.method == label || m.base_label == label) {
        m.params[param] = v;
        found = true;
        for (auto& var : expandMethod(m, "--set " + set)) {  // a list: a grid
          validateMethodParams(var.method, var.params, "--set " + set);
          methods.push_back(var);
        }
      } else {
        methods.push_back(m);
      }
    }
    r.methods = methods;
    if (!found) {
      std::vector<std::string> labels;
      for (const auto& m : r.methods) labels.push_back(m.label);
      throw ConfigError("--set", "--set", "\"" + set + "\"", "METHOD.PARAM=VALUE with METHOD one of: " + joinNames(labels));
    }
  }
}

// The --repetitions: every run of the suite's first repetition R times, seeds seed, seed+1, ...
std::vector<RunSpec> repeated(const std::vector<RunSpec>& runs_in, int repetitions) {
  std::vector<RunSpec> runs;
  for (const auto& r : runs_in) {
    if (r.rep != 0) continue;  // the suite's own repetitions are replaced
    for (int k = 0; k < repetitions; ++k) {
      RunSpec e = r;
      e.rep = k;
      e.seed = r.seed + static_cast<std::uint64_t>(k);
      json parts = r.swept;
      if (repetitions > 1) parts["rep"] = k;
      e.name = r.base_name + gridSuffix(parts);
      runs.push_back(e);
    }
  }
  return runs;
}

}  // namespace

void applyOverrides(SuiteSpec& suite, const SuiteOverrides& o) {
  if (o.export_meshes)
    for (auto& r : suite.runs) r.export_meshes = true;
  if (!o.runs.empty()) {
    std::vector<RunSpec> kept;
    for (const auto& r : suite.runs) {
      const std::string& base = r.base_name;
      if (std::find(o.runs.begin(), o.runs.end(), r.name) != o.runs.end() ||
          std::find(o.runs.begin(), o.runs.end(), base) != o.runs.end())
        kept.push_back(r);
    }
    if (kept.empty()) {
      std::vector<std::string> names;
      for (const auto& r : suite.runs) names.push_back(r.name);
      throw ConfigError("--runs", "runs", joinNames(o.runs), "names of runs of suite '" + suite.name + "': " + joinNames(names));
    }
    suite.runs = kept;
  }
  for (auto& r : suite.runs) {
    if (!o.methods.empty()) {
      std::vector<MethodSpec> kept;
      for (const auto& m : r.methods)
        if (std::find(o.methods.begin(), o.methods.end(), m.label) != o.methods.end() ||
            std::find(o.methods.begin(), o.methods.end(), m.method) != o.methods.end())
          kept.push_back(m);
      if (kept.empty()) {
        std::vector<std::string> labels;
        for (const auto& m : r.methods) labels.push_back(m.label);
        throw ConfigError("--methods", "methods", joinNames(o.methods), "methods of the suite: " + joinNames(labels));
      }
      r.methods = kept;
    }
    if (o.frames > 0) r.frames = o.frames;
    if (o.quality_every >= 0) r.quality.every = o.quality_every;
    if (o.no_quality) r.quality.enabled = false;
    if (o.no_render) r.render.enabled = false;
    if (o.seed >= 0) r.seed = static_cast<std::uint64_t>(o.seed) + static_cast<std::uint64_t>(r.rep);
    applySets(r, o.sets);
  }
  if (o.repetitions > 0) suite.runs = repeated(suite.runs, o.repetitions);
}

}  // namespace mabdi
