// A Python method's object behind the Mapper interface, and the provider of "python:" methods.
#include <chrono>
#include <cmath>

#include "core/errors.hpp"
#include "harness/config/registry.hpp"
#include "python/host/py_host.hpp"
#include "python/host/python_methods.hpp"

namespace mabdi {
namespace pyhost {
namespace {

using Clock = std::chrono::steady_clock;
using namespace pybind11::literals;

// Every call into Python holds the GIL, turns a Python exception into an Error naming the method,
// the call, the exception's type and message and its line, and drops its references under the GIL.
class PythonMapper : public Mapper {
 public:
  PythonMapper(std::shared_ptr<PythonClass> c, json params) : c_(std::move(c)), params_(std::move(params)) {
    py::gil_scoped_acquire gil;
    namespace_ = py::module_::import("types").attr("SimpleNamespace");
    create();
  }
  ~PythonMapper() override {
    py::gil_scoped_acquire gil;
    obj_ = py::object();
    k_obj_ = py::object();
    namespace_ = py::object();
  }
  PythonMapper(const PythonMapper&) = delete;
  PythonMapper& operator=(const PythonMapper&) = delete;

  FrameResult integrate(const Frame& f) override {
    py::gil_scoped_acquire gil;
    FrameResult out;
    try {
      py::array depth = depthView(f.depth);
      py::array pose = poseView(f.T_W_C);
      py::object frame = namespace_("depth_m"_a = depth, "T_W_C"_a = pose, "K"_a = cameraOf(f.K), "index"_a = f.index,
                                    "timestamp_s"_a = f.timestamp_s);
      const auto t0 = Clock::now();
      py::object r = obj_.attr("integrate")(frame);
      const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
      frame = py::object();
      // The views point into the harness's frame, which is gone after this call.
      if (depth.ref_count() > 1 || pose.ref_count() > 1)
        throw Error(where("integrate") + ": it kept a reference to frame.depth_m or frame.T_W_C past the call; expected "
                                         "a copy (numpy.array(frame.depth_m)) of what it keeps: the views are the harness's buffers");
      readResult(r, ms, out);
    } catch (py::error_already_set& e) {
      throw Error(where("integrate") + " raised " + errorText(e, c_->file));
    }
    return out;
  }

  MapStats stats() const override {
    py::gil_scoped_acquire gil;
    MapStats s;
    try {
      const py::object r = obj_.attr("stats")();
      if (!py::isinstance<py::dict>(r))
        throw Error(where("stats") + " returned " + typeName(r) + "; expected a dict: vertices, faces, voxels, nodes (int or "
                                                                      "None), map_bytes, index_bytes (int), and counters of its own (numbers)");
      for (const auto& [k, v] : r.cast<py::dict>()) {
        const std::string key = py::str(k).cast<std::string>();
        if (key == "vertices" || key == "faces" || key == "voxels" || key == "nodes") {
          std::optional<std::size_t>& slot = key == "vertices" ? s.vertices : key == "faces" ? s.faces : key == "voxels" ? s.voxels : s.nodes;
          if (!v.is_none()) slot = count(v, key);
        } else if (key == "map_bytes" || key == "index_bytes") {
          (key == "map_bytes" ? s.map_bytes : s.index_bytes) = count(v, key);
        } else {
          s.counters.emplace_back(key, number(v, "stats()[\"" + key + "\"]"));
        }
      }
    } catch (py::error_already_set& e) {
      throw Error(where("stats") + " raised " + errorText(e, c_->file));
    }
    return s;
  }

  TriangleMesh extractMesh() override {
    py::gil_scoped_acquire gil;
    try {
      return meshOf(obj_.attr("mesh")());
    } catch (py::error_already_set& e) {
      throw Error(where("mesh") + " raised " + errorText(e, c_->file));
    }
  }

  bool renderExpected(const Intrinsics& K, const Isometry3d& T_W_C, DepthImage& out) override {
    if (!c_->has_render) return false;
    py::gil_scoped_acquire gil;
    try {
      const py::object r = obj_.attr("render")(cameraOf(K), poseView(T_W_C));
      const std::string what = where("render") + " returned ";
      if (!py::isinstance<py::array>(r) || r.cast<py::array>().ndim() != 2 || r.cast<py::array>().shape(0) != K.height_px ||
          r.cast<py::array>().shape(1) != K.width_px || r.cast<py::array>().dtype().kind() != 'f')
        throw Error(what + describe(r) + "; expected a float numpy array of shape (" + std::to_string(K.height_px) + ", " +
                    std::to_string(K.width_px) + "): depth in metres, 0 where the map has nothing");
      const auto a = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(r);
      out = DepthImage(K.width_px, K.height_px);
      const float* p = a.data();
      for (std::size_t i = 0; i < out.size(); ++i) out.depth_m[i] = std::isfinite(p[i]) && p[i] > 0 ? p[i] : kInvalidDepth;
      return true;
    } catch (py::error_already_set& e) {
      throw Error(where("render") + " raised " + errorText(e, c_->file));
    }
  }

  void finish() override {
    if (!c_->has_finish) return;
    call("finish");
  }

  void reset() override {
    if (c_->has_reset) {
      call("reset");
      return;
    }
    py::gil_scoped_acquire gil;
    create();  // no reset of its own: a new object from the same parameters
  }

  std::string name() const override { return c_->name; }
  json params() const override { return params_; }

 private:
  void create() {
    try {
      obj_ = c_->cls(**kwargsOf(params_));
    } catch (py::error_already_set& e) {
      throw ConfigError(c_->file + ": class " + c_->cls_name + " refused its parameters " + params_.dump() + ": " + errorText(e, c_->file));
    }
  }
  void call(const char* method) {
    py::gil_scoped_acquire gil;
    try {
      obj_.attr(method)();
    } catch (py::error_already_set& e) {
      throw Error(where(method) + " raised " + errorText(e, c_->file));
    }
  }
  std::string where(const char* call) const { return "python method " + c_->display + " (" + c_->file + "): " + call + "()"; }
  static std::string typeName(const py::handle& h) { return py::str(py::type::handle_of(h).attr("__name__")).cast<std::string>(); }
  static std::string describe(const py::handle& h) {
    if (py::isinstance<py::array>(h)) {
      const auto a = h.cast<py::array>();
      std::string shape;
      for (py::ssize_t i = 0; i < a.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape(i));
      return "a numpy array of dtype " + py::str(a.dtype()).cast<std::string>() + " and shape (" + shape + (a.ndim() == 1 ? ",)" : ")");
    }
    return "a " + typeName(h);
  }
  std::size_t count(const py::handle& v, const std::string& key) const {
    if (!py::isinstance<py::int_>(v) || py::isinstance<py::bool_>(v) || v.cast<long long>() < 0)
      throw Error(where("stats") + ": \"" + key + "\" is " + py::repr(v).cast<std::string>() + "; expected an int >= 0" +
                  (key == "map_bytes" || key == "index_bytes" ? "" : " or None (a count the method does not have)"));
    return static_cast<std::size_t>(v.cast<long long>());
  }
  double number(const py::handle& v, const std::string& field) const {
    if (py::isinstance<py::bool_>(v)) return v.cast<bool>() ? 1 : 0;
    if (!py::isinstance<py::int_>(v) && !py::isinstance<py::float_>(v) && !PyNumber_Check(v.ptr()))
      throw Error(where("stats") + ": " + field + " is " + py::repr(v).cast<std::string>() + "; expected a number");
    return py::cast<double>(v);
  }
  // integrate's return: None, or {"stages_ms": {name: ms}, "counters": {name: value}}.
  void readResult(const py::object& r, double call_ms, FrameResult& out) const {
    if (!r.is_none()) {
      if (!py::isinstance<py::dict>(r))
        throw Error(where("integrate") + " returned " + typeName(r) + "; expected None or a dict {\"stages_ms\": {name: ms}, \"counters\": {name: value}}");
      for (const auto& [k, v] : r.cast<py::dict>()) {
        const std::string key = py::str(k).cast<std::string>();
        if (key != "stages_ms" && key != "counters")
          throw Error(where("integrate") + " returned a dict with \"" + key + "\"; expected only \"stages_ms\" and \"counters\"");
        if (!py::isinstance<py::dict>(v))
          throw Error(where("integrate") + ": \"" + key + "\" is a " + typeName(v) + "; expected a dict of names to numbers");
        for (const auto& [n, x] : v.cast<py::dict>()) {
          const std::string nm = py::str(n).cast<std::string>();
          const double val = number(x, "integrate()[\"" + key + "\"][\"" + nm + "\"]");
          if (key == "stages_ms") out.stage(nm, val);
          else out.counter(nm, val);
        }
      }
    }
    if (out.stages_ms.empty()) out.stage("integrate", call_ms);  // no stages of its own: the call's time
  }
  // mesh()'s return: (vertices (N, 3) float, triangles (M, 3) int), indices below N.
  TriangleMesh meshOf(const py::object& r) const {
    const std::string form = "a tuple (vertices, triangles): numpy arrays of shape (N, 3) float32 or float64 (world frame, metres) "
                             "and (M, 3) of an integer dtype, indices in [0, N)";
    if (!py::isinstance<py::tuple>(r) && !py::isinstance<py::list>(r))
      throw Error(where("mesh") + " returned " + describe(r) + "; expected " + form);
    const py::sequence seq = r.cast<py::sequence>();
    if (seq.size() != 2) throw Error(where("mesh") + " returned " + std::to_string(seq.size()) + " items; expected " + form);
    const py::object V = seq[0], F = seq[1];
    auto bad = [&](const char* which, const py::object& a) {
      return Error(where("mesh") + ": " + which + " is " + describe(a) + "; expected " + form);
    };
    if (!py::isinstance<py::array>(V) || V.cast<py::array>().ndim() != 2 || V.cast<py::array>().shape(1) != 3 ||
        V.cast<py::array>().dtype().kind() != 'f')
      throw bad("vertices (item 0)", V);
    if (!py::isinstance<py::array>(F) || F.cast<py::array>().ndim() != 2 || F.cast<py::array>().shape(1) != 3 ||
        (F.cast<py::array>().dtype().kind() != 'i' && F.cast<py::array>().dtype().kind() != 'u'))
      throw bad("triangles (item 1)", F);
    const auto v = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(V);
    const auto t = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>::ensure(F);
    TriangleMesh m;
    const auto nv = static_cast<std::size_t>(v.shape(0)), nt = static_cast<std::size_t>(t.shape(0));
    m.vertices_W.resize(nv);
    for (std::size_t i = 0; i < nv; ++i) m.vertices_W[i] = Vec3f(v.data()[3 * i], v.data()[3 * i + 1], v.data()[3 * i + 2]);
    m.triangles.resize(nt);
    for (std::size_t i = 0; i < nt; ++i)
      for (int k = 0; k < 3; ++k) {
        const std::int64_t x = t.data()[3 * i + k];
        if (x < 0 || static_cast<std::size_t>(x) >= nv)
          throw Error(where("mesh") + ": triangle " + std::to_string(i) + " names vertex " + std::to_string(x) + " of " +
                      std::to_string(nv) + "; expected " + form);
        m.triangles[i][k] = static_cast<std::uint32_t>(x);
      }
    return m;
  }
  // The camera as a namespace (width_px, height_px, fx, fy, cx, cy, min_depth_m, max_depth_m), kept
  // while it is the same.
  const py::object& cameraOf(const Intrinsics& K) {
    if (!k_obj_ || K.width_px != k_.width_px || K.height_px != k_.height_px || K.fx != k_.fx || K.fy != k_.fy || K.cx != k_.cx ||
        K.cy != k_.cy || K.min_depth_m != k_.min_depth_m || K.max_depth_m != k_.max_depth_m) {
      k_ = K;
      k_obj_ = namespace_("width_px"_a = K.width_px, "height_px"_a = K.height_px, "fx"_a = K.fx, "fy"_a = K.fy, "cx"_a = K.cx,
                          "cy"_a = K.cy, "min_depth_m"_a = K.min_depth_m, "max_depth_m"_a = K.max_depth_m);
    }
    return k_obj_;
  }

  std::shared_ptr<PythonClass> c_;
  json params_;
  py::object obj_, namespace_, k_obj_;
  Intrinsics k_;
};

class PythonProvider : public MethodProvider {
 public:
  std::string prefix() const override { return "python:"; }
  std::unique_ptr<Mapper> make(const std::string& name, const json& params, const std::string& context) override {
    return mabdi::detail::makePythonMapper(name, params, context);
  }
  json completeParams(const std::string& name, const json& params, const std::string& context) override {
    return mabdi::detail::pythonParams(name, params, context);
  }
  std::string fileHash(const std::string& name) override { return classFor(name)->file_hash; }
};

}  // namespace
}  // namespace pyhost

namespace detail {
std::unique_ptr<Mapper> makePythonMapper(const std::string& name, const json& params, const std::string& context) {
  const json full = pythonParams(name, params, context);
  try {
    return std::make_unique<pyhost::PythonMapper>(pyhost::classFor(name), full);
  } catch (const ConfigError& e) {
    throw ConfigError((context.empty() ? std::string() : context + ": ") + e.what());
  }
}
}  // namespace detail

void registerPythonMethods() { registerMethodProvider(std::make_shared<pyhost::PythonProvider>()); }

}  // namespace mabdi
