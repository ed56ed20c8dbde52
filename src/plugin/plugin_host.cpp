#include "plugin/plugin_host.hpp"

#include <dlfcn.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>

#include <mabdi_bench/plugin.h>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/hash.hpp"

namespace mabdi {
namespace fs = std::filesystem;

namespace {

constexpr std::size_t kErrorSize = 1024;

struct Registry {
  std::mutex mutex;
  std::vector<std::string> paths;                          // load order
  std::map<std::string, std::vector<std::string>> by_path;  // file -> its methods
  std::map<std::string, PluginMethodInfo> methods;
};
Registry& registry() {
  static Registry* r = new Registry;  // never destroyed: plugins stay loaded until exit
  return *r;
}

bool isBuiltinName(const std::string& n) { return n == "mabdi" || n == "append" || n == "tsdf" || n == "filtered"; }

bool validMethodName(const char* s) {
  if (!s || !*s) return false;
  for (const char* p = s; *p; ++p)
    if (!(std::isalnum(static_cast<unsigned char>(*p)) || *p == '_')) return false;
  return std::strlen(s) <= 64;
}

// A bound as written: 0, 0.5, 1e-06.
std::string numText(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.10g", x);
  return buf;
}

std::string errorText(const char* buf) {
  const std::size_t n = strnlen(buf, kErrorSize);
  return n == 0 ? std::string("(the plugin gave no message)") : std::string(buf, n);
}

}  // namespace

namespace detail {

void checkPluginAbi(const void* plugin_struct, const std::string& path) {
  const auto* p = static_cast<const mabdi_plugin*>(plugin_struct);
  const std::string knows = "this mabdi-bench knows ABI version " + std::to_string(MABDI_PLUGIN_ABI_VERSION);
  if (!p) throw ConfigError(path + ": " + MABDI_PLUGIN_ENTRY_NAME + "() returned NULL; expected its mabdi_plugin (" + knows + ")");
  if (p->abi_version != MABDI_PLUGIN_ABI_VERSION)
    throw ConfigError(path + ": the plugin's ABI version is " + std::to_string(p->abi_version) + ", " + knows +
                      " (rebuild the plugin against this mabdi-bench's mabdi_bench/plugin.h)");
  if (p->struct_size != sizeof(mabdi_plugin))
    throw ConfigError(path + ": the plugin's mabdi_plugin is " + std::to_string(p->struct_size) + " bytes, ABI version " +
                      std::to_string(MABDI_PLUGIN_ABI_VERSION) + "'s is " + std::to_string(sizeof(mabdi_plugin)) +
                      " (a plugin built against another plugin.h; rebuild it against this mabdi-bench's)");
  if (p->method_count == 0 || !p->methods) throw ConfigError(path + ": the plugin has no methods; expected method_count >= 1 and a methods array");
  if (p->method_count > 1000) throw ConfigError(path + ": method_count " + std::to_string(p->method_count) + "; expected at most 1000");
  for (std::uint32_t i = 0; i < p->method_count; ++i) {
    const mabdi_method& m = p->methods[i];
    const std::string which = path + ": methods[" + std::to_string(i) + "]";
    if (m.abi_version != MABDI_PLUGIN_ABI_VERSION)
      throw ConfigError(which + ": ABI version " + std::to_string(m.abi_version) + ", " + knows);
    if (m.struct_size != sizeof(mabdi_method))
      throw ConfigError(which + ": mabdi_method is " + std::to_string(m.struct_size) + " bytes, ABI version " +
                        std::to_string(MABDI_PLUGIN_ABI_VERSION) + "'s is " + std::to_string(sizeof(mabdi_method)));
    if (!validMethodName(m.name)) throw ConfigError(which + ": name " + (m.name ? "\"" + std::string(m.name) + "\"" : "NULL") + "; expected 1-64 letters, digits and _");
    for (const auto& [fn, what] : {std::pair<const void*, const char*>{reinterpret_cast<const void*>(m.create), "create"},
                                   {reinterpret_cast<const void*>(m.integrate), "integrate"},
                                   {reinterpret_cast<const void*>(m.stats), "stats"},
                                   {reinterpret_cast<const void*>(m.extract_mesh), "extract_mesh"},
                                   {reinterpret_cast<const void*>(m.destroy), "destroy"}})
      if (!fn) throw ConfigError(which + " (" + m.name + "): " + what + " is NULL; expected a function (only render_expected, finish and reset are optional)");
  }
}

std::vector<PluginParam> parseSchema(const char* schema, const std::string& where) {
  nlohmann::ordered_json j;  // the parameters in the plugin's order
  try {
    j = nlohmann::ordered_json::parse(schema ? schema : "{}");
  } catch (const std::exception& e) {
    throw ConfigError(where + ": params_schema is not JSON (" + e.what() + "); expected {\"name\": {\"type\": ..., \"default\": ...}, ...}");
  }
  if (!j.is_object()) throw ConfigError(where, "params_schema", describe(json(j)), "an object of parameter names to {\"type\", \"default\"}");
  std::vector<PluginParam> out;
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string f = "params_schema." + it.key();
    const json s = json(it.value());
    if (!s.is_object() || !s.contains("type") || !s.contains("default"))
      throw ConfigError(where, f, describe(s), "{\"type\": \"number\"|\"integer\"|\"boolean\"|\"string\", \"default\": VALUE}");
    PluginParam p;
    p.name = it.key();
    p.type = s["type"].is_string() ? s["type"].get<std::string>() : "";
    if (p.type != "number" && p.type != "integer" && p.type != "boolean" && p.type != "string")
      throw ConfigError(where, f + ".type", describe(s["type"]), "one of: number, integer, boolean, string");
    for (auto k = s.begin(); k != s.end(); ++k)
      if (k.key() != "type" && k.key() != "default" && k.key() != "minimum" && k.key() != "maximum" && k.key() != "enum" &&
          k.key() != "description")
        throw ConfigError(where, f + "." + k.key(), "an unknown schema key", "one of: type, default, minimum, maximum, enum, description");
    p.default_value = s["default"];
    for (const char* bound : {"minimum", "maximum"})
      if (s.contains(bound)) {
        if (!s[bound].is_number() || (p.type != "number" && p.type != "integer"))
          throw ConfigError(where, f + "." + bound, describe(s[bound]), "a number, on a number or integer parameter");
        (std::strcmp(bound, "minimum") == 0 ? p.minimum : p.maximum) = s[bound].get<double>();
      }
    if (s.contains("enum")) {
      if (!s["enum"].is_array() || s["enum"].empty() || p.type != "string")
        throw ConfigError(where, f + ".enum", describe(s["enum"]), "a non-empty list of strings, on a string parameter");
      for (const auto& v : s["enum"]) {
        if (!v.is_string()) throw ConfigError(where, f + ".enum", describe(v), "strings");
        p.enum_values.push_back(v.get<std::string>());
      }
    }
    if (s.contains("description")) p.description = s["description"].is_string() ? s["description"].get<std::string>() : "";
    out.push_back(p);
  }
  // Every default must pass its own checks.
  for (const auto& p : out) {
    json one = json::object();
    one[p.name] = p.default_value;
    PluginMethodInfo tmp;
    tmp.params = out;
    try {
      completePluginParams(tmp, one, where + ": params_schema");
    } catch (const ConfigError& e) {
      throw ConfigError(std::string(e.what()) + " (the schema's own default)");
    }
  }
  return out;
}

}  // namespace detail

std::string resolvePluginPath(const std::string& entry, const std::string& base_dir) {
  if (entry.empty()) throw ConfigError("plugins: an empty entry; expected a path to a plugin's .so or a plugin name");
  const bool bare = entry.find('/') == std::string::npos && fs::path(entry).extension() != ".so";
  std::vector<fs::path> tried;
  if (!bare) {
    fs::path p(entry);
    if (!p.is_absolute() && !base_dir.empty() && pathExists(fs::path(base_dir) / p)) p = fs::path(base_dir) / p;
    tried.push_back(p);
    if (pathExists(p)) return fs::absolute(p).lexically_normal().string();
  } else {
    const std::string file = "libmabdi_" + entry + ".so";
    std::vector<std::string> dirs;
    if (const char* env = std::getenv("MABDI_PLUGIN_PATH")) {
      std::string s = env;
      for (std::size_t a = 0; a <= s.size();) {
        const std::size_t b = std::min(s.find(':', a), s.size());
        if (b > a) dirs.push_back(s.substr(a, b - a));
        a = b + 1;
      }
    }
#ifdef MABDI_PLUGIN_DIR
    dirs.push_back(MABDI_PLUGIN_DIR);
#endif
    for (const auto& d : dirs) {
      const fs::path p = fs::path(d) / file;
      tried.push_back(p);
      if (pathExists(p)) return fs::absolute(p).lexically_normal().string();
    }
  }
  std::string where;
  for (const auto& t : tried) where += (where.empty() ? "" : ", ") + t.string();
  throw IoError(entry + ": plugin not found (looked for " + (where.empty() ? std::string("nothing: no MABDI_PLUGIN_PATH") : where) +
                "); expected a shared library built against mabdi_bench/plugin.h" +
                (bare ? " (a bare name N is libmabdi_N.so on $MABDI_PLUGIN_PATH or in the build's plugins/ folder)" : ""));
}

std::vector<std::string> loadPlugin(const std::string& path_in) {
  requireRegularFile(path_in, "plugin", "a shared library (.so) built against mabdi_bench/plugin.h");
  const std::string path = fs::canonical(path_in).string();
  Registry& reg = registry();
  std::lock_guard<std::mutex> lock(reg.mutex);
  if (auto it = reg.by_path.find(path); it != reg.by_path.end()) return it->second;
  // RTLD_LOCAL: the plugin's symbols stay its own; RTLD_NOW: an unresolved symbol fails here.
  void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!handle) {
    const char* why = dlerror();
    throw IoError(path + ": cannot be loaded as a plugin (" + std::string(why ? why : "dlopen failed") +
                  "); expected a shared library built against mabdi_bench/plugin.h");
  }
  dlerror();
  void* sym = dlsym(handle, MABDI_PLUGIN_ENTRY_NAME);
  if (!sym) {
    dlclose(handle);
    throw ConfigError(path + ": no symbol '" + MABDI_PLUGIN_ENTRY_NAME +
                      "'; expected a mabdi-bench plugin exporting it (extern \"C\", see mabdi_bench/plugin.h)");
  }
  mabdi_plugin_entry entry = nullptr;
  static_assert(sizeof(entry) == sizeof(sym), "function and object pointers differ in size");
  std::memcpy(&entry, &sym, sizeof(entry));
  const mabdi_plugin* p = entry();
  try {
    detail::checkPluginAbi(p, path);
  } catch (...) {
    dlclose(handle);
    throw;
  }
  const std::string hash = [&] {
    Hasher h;
    h.addFile(path);
    return h.hex();
  }();
  std::vector<PluginMethodInfo> infos;
  for (std::uint32_t i = 0; i < p->method_count; ++i) {
    const mabdi_method& m = p->methods[i];
    PluginMethodInfo info;
    info.name = m.name;
    info.description = m.description ? m.description : "";
    info.plugin_name = p->name ? p->name : fs::path(path).stem().string();
    info.plugin_version = p->version ? p->version : "";
    info.path = path;
    info.file_hash = hash;
    info.abi = &m;
    info.params = detail::parseSchema(m.params_schema, path + ": method " + info.name);
    if (isBuiltinName(info.name))
      throw ConfigError(path + ": method \"" + info.name + "\" is a built-in method's name; expected a name of its own");
    if (auto it = reg.methods.find(info.name); it != reg.methods.end())
      throw ConfigError(path + ": method \"" + info.name + "\" is also given by " + it->second.path + "; expected one plugin per method name");
    for (const auto& o : infos)
      if (o.name == info.name) throw ConfigError(path + ": method \"" + info.name + "\" twice; expected each method once");
    infos.push_back(info);
  }
  std::vector<std::string> names;
  for (auto& info : infos) {
    names.push_back(info.name);
    reg.methods.emplace(info.name, std::move(info));
  }
  reg.paths.push_back(path);
  reg.by_path[path] = names;
  return names;  // the handle stays open: the methods' function pointers live in it
}

const PluginMethodInfo* findPluginMethod(const std::string& name) {
  Registry& reg = registry();
  std::lock_guard<std::mutex> lock(reg.mutex);
  auto it = reg.methods.find(name);
  return it == reg.methods.end() ? nullptr : &it->second;
}

std::vector<std::string> pluginMethodNames() {
  Registry& reg = registry();
  std::lock_guard<std::mutex> lock(reg.mutex);
  std::vector<std::string> out;
  for (const auto& p : reg.paths)
    for (const auto& n : reg.by_path[p]) out.push_back(n);
  return out;
}

std::vector<std::string> loadedPluginPaths() {
  Registry& reg = registry();
  std::lock_guard<std::mutex> lock(reg.mutex);
  return reg.paths;
}

json pluginDefaultParams(const PluginMethodInfo& info) {
  json j = json::object();
  for (const auto& p : info.params) j[p.name] = p.default_value;
  return j;
}

json completePluginParams(const PluginMethodInfo& info, const json& params, const std::string& context) {
  const std::string ctx = (context.empty() ? std::string() : context + ": ") + "methods." + info.name;
  json out = pluginDefaultParams(info);
  if (params.is_null()) return out;
  if (!params.is_object()) throw ConfigError(ctx, "params", describe(params), "an object of parameter names to values");
  std::vector<std::string> names;
  for (const auto& p : info.params) names.push_back(p.name);
  for (auto it = params.begin(); it != params.end(); ++it) {
    auto p = std::find_if(info.params.begin(), info.params.end(), [&](const PluginParam& x) { return x.name == it.key(); });
    if (p == info.params.end())
      throw ConfigError(ctx, it.key(), "an unknown parameter", names.empty() ? "none: the method has no parameters" : "one of: " + joinNames(names));
    const json& v = it.value();
    const std::string desc = p->description.empty() ? "" : " (" + p->description + ")";
    if (p->type == "boolean" && !v.is_boolean()) throw ConfigError(ctx, it.key(), describe(v), "true or false" + desc);
    if (p->type == "string" && !v.is_string()) throw ConfigError(ctx, it.key(), describe(v), "a string" + desc);
    if (p->type == "integer" && !(v.is_number_integer() || (v.is_number_float() && std::floor(v.get<double>()) == v.get<double>())))
      throw ConfigError(ctx, it.key(), describe(v), "an integer" + desc);
    if (p->type == "number" && !(v.is_number() && std::isfinite(v.get<double>())))
      throw ConfigError(ctx, it.key(), describe(v), "a finite number" + desc);
    if (v.is_number()) {
      const double x = v.get<double>();
      if ((p->minimum && x < *p->minimum) || (p->maximum && x > *p->maximum))
        throw ConfigError(ctx, it.key(), describe(v),
                          std::string("a value") + (p->minimum ? " >= " + numText(*p->minimum) : "") +
                              (p->minimum && p->maximum ? " and" : "") + (p->maximum ? " <= " + numText(*p->maximum) : "") + desc);
    }
    if (!p->enum_values.empty() && std::find(p->enum_values.begin(), p->enum_values.end(), v.get<std::string>()) == p->enum_values.end())
      throw ConfigError(ctx, it.key(), describe(v), "one of: " + joinNames(p->enum_values));
    out[it.key()] = (p->type == "integer") ? json(static_cast<long long>(v.get<double>())) : v;
  }
  return out;
}

namespace {

// A plugin's map behind the Mapper interface: every call through the method's function pointers,
// every error of theirs an exception naming the plugin and the call.
class PluginMapper : public Mapper {
 public:
  PluginMapper(const PluginMethodInfo& info, json params, void* map) : info_(info), params_(std::move(params)), map_(map) {}
  ~PluginMapper() override {
    if (map_) info_.abi->destroy(map_);
  }
  PluginMapper(const PluginMapper&) = delete;
  PluginMapper& operator=(const PluginMapper&) = delete;

  FrameResult integrate(const Frame& f) override {
    mabdi_frame fr{};
    fr.camera = camera(f.K);
    fr.depth_m = f.depth.depth_m.data();
    fr.row_stride_px = f.depth.width_px;
    rowMajor(f.T_W_C, fr.T_W_C);
    fr.timestamp_s = f.timestamp_s;
    fr.index = f.index;
    mabdi_frame_result res{};
    error_[0] = '\0';
    if (info_.abi->integrate(map_, &fr, &res, error_, kErrorSize) != 0) fail("integrate");
    FrameResult out;
    copyValues(res.stages_ms, res.stage_count, "stages_ms", out.stages_ms);
    copyValues(res.counters, res.counter_count, "counters", out.counters);
    return out;
  }

  MapStats stats() const override {
    mabdi_stats s{};
    s.vertices = s.faces = s.voxels = s.nodes = -1;
    error_[0] = '\0';
    if (info_.abi->stats(map_, &s, error_, kErrorSize) != 0) fail("stats");
    MapStats out;
    auto count = [](std::int64_t v) { return v < 0 ? std::optional<std::size_t>() : std::optional<std::size_t>(static_cast<std::size_t>(v)); };
    out.vertices = count(s.vertices);
    out.faces = count(s.faces);
    out.voxels = count(s.voxels);
    out.nodes = count(s.nodes);
    out.map_bytes = static_cast<std::size_t>(s.map_bytes);
    out.index_bytes = static_cast<std::size_t>(s.index_bytes);
    copyValues(s.counters, s.counter_count, "stats counters", out.counters);
    return out;
  }

  TriangleMesh extractMesh() override {
    mabdi_mesh m{};
    error_[0] = '\0';
    if (info_.abi->extract_mesh(map_, &m, error_, kErrorSize) != 0) fail("extract_mesh");
    if ((m.vertex_count > 0 && !m.vertices_W) || (m.triangle_count > 0 && !m.triangles))
      throw Error(where("extract_mesh") + ": a NULL array with a non-zero count; expected arrays valid until the next call");
    TriangleMesh out;
    out.vertices_W.resize(m.vertex_count);
    for (std::uint64_t v = 0; v < m.vertex_count; ++v)
      out.vertices_W[v] = Vec3f(m.vertices_W[3 * v], m.vertices_W[3 * v + 1], m.vertices_W[3 * v + 2]);
    out.triangles.resize(m.triangle_count);
    for (std::uint64_t t = 0; t < m.triangle_count; ++t) {
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t i = m.triangles[3 * t + k];
        if (i >= m.vertex_count)
          throw Error(where("extract_mesh") + ": triangle " + std::to_string(t) + " names vertex " + std::to_string(i) + " of " +
                      std::to_string(m.vertex_count) + "; expected indices below vertex_count");
        out.triangles[t][k] = i;
      }
    }
    return out;
  }

  bool renderExpected(const Intrinsics& K, const Isometry3d& T_W_C, DepthImage& out) override {
    if (!info_.abi->render_expected) return false;
    const mabdi_camera cam = camera(K);
    double T[16];
    rowMajor(T_W_C, T);
    out = DepthImage(K.width_px, K.height_px);
    error_[0] = '\0';
    if (info_.abi->render_expected(map_, &cam, T, out.depth_m.data(), error_, kErrorSize) != 0) fail("render_expected");
    return true;
  }

  void finish() override {
    if (!info_.abi->finish) return;
    error_[0] = '\0';
    if (info_.abi->finish(map_, error_, kErrorSize) != 0) fail("finish");
  }

  void reset() override {
    error_[0] = '\0';
    if (info_.abi->reset) {
      if (info_.abi->reset(map_, error_, kErrorSize) != 0) fail("reset");
      return;
    }
    // No reset of its own: a new map from the same parameters.
    void* fresh = info_.abi->create(params_.dump().c_str(), error_, kErrorSize);
    if (!fresh) fail("create (for reset)");
    info_.abi->destroy(map_);
    map_ = fresh;
  }

  std::string name() const override { return info_.name; }
  json params() const override { return params_; }

 private:
  static mabdi_camera camera(const Intrinsics& K) {
    mabdi_camera c{};
    c.width_px = K.width_px;
    c.height_px = K.height_px;
    c.fx = K.fx;
    c.fy = K.fy;
    c.cx = K.cx;
    c.cy = K.cy;
    c.min_depth_m = K.min_depth_m;
    c.max_depth_m = K.max_depth_m;
    return c;
  }
  static void rowMajor(const Isometry3d& T, double* out) {
    const Eigen::Matrix4d M = T.matrix();
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) out[4 * r + c] = M(r, c);
  }
  std::string where(const char* call) const { return "plugin method " + info_.name + " (" + info_.path + "): " + call; }
  [[noreturn]] void fail(const char* call) const {
    error_[kErrorSize - 1] = '\0';
    throw Error(where(call) + " failed: " + errorText(error_));
  }
  void copyValues(const mabdi_named_value* v, std::int32_t n, const char* what,
                  std::vector<std::pair<std::string, double>>& out) const {
    if (n < 0 || (n > 0 && !v)) throw Error(where(what) + ": count " + std::to_string(n) + " with " + (v ? "an array" : "NULL") + "; expected a count >= 0 and its array");
    for (std::int32_t i = 0; i < n; ++i)
      out.emplace_back(v[i].name ? std::string(v[i].name) : "unnamed_" + std::to_string(i), v[i].value);
  }

  const PluginMethodInfo& info_;
  json params_;
  void* map_;
  mutable char error_[kErrorSize] = {};
};

}  // namespace

std::unique_ptr<Mapper> makePluginMapper(const PluginMethodInfo& info, const json& params, const std::string& context) {
  json full = completePluginParams(info, params, context);
  char error[kErrorSize] = {};
  void* map = info.abi->create(full.dump().c_str(), error, kErrorSize);
  error[kErrorSize - 1] = '\0';
  if (!map)
    throw ConfigError((context.empty() ? std::string() : context + ": ") + "methods." + info.name + ": the plugin " + info.path +
                      " refused its parameters: " + errorText(error));
  return std::make_unique<PluginMapper>(info, std::move(full), map);
}

}  // namespace mabdi
