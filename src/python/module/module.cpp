// The Python module `mabdi_bench` (README, "Python"): the simulator, every built-in mapper, and
// suites run and read, with numpy arrays in and out. Arrays leave as views without a copy (a
// frame's depth, a mesh's vertices and triangles); depth handed in is copied once into the frame
// the mappers read (a Frame owns its buffer).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <fstream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/process.hpp"
#include "harness/run/frame_source.hpp"
#include "harness/config/registry.hpp"
#include "harness/config/suite.hpp"
#include "scene/scene.hpp"
#include "sensor/depth_sensor.hpp"

namespace py = pybind11;
using namespace pybind11::literals;

namespace mabdi {
namespace {

py::object jsonToPy(const json& j) { return py::module_::import("json").attr("loads")(j.dump()); }
json pyToJson(const py::handle& o) {
  if (o.is_none()) return json::object();
  return json::parse(py::module_::import("json").attr("dumps")(o).cast<std::string>());
}

Isometry3d poseFrom(const py::handle& T) {
  const auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(T);
  if (!a || a.ndim() != 2 || a.shape(0) != 4 || a.shape(1) != 4)
    throw ConfigError("T_W_C: expected a 4x4 array (camera-to-world, row-major as numpy prints it)");
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = a.at(r, c);
  Isometry3d T_W_C;
  T_W_C.matrix() = M;
  return T_W_C;
}
py::array poseArray(const Isometry3d& T) {
  py::array_t<double> a({4, 4});
  auto m = a.mutable_unchecked<2>();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = T.matrix()(r, c);
  return a;
}

// A frame as every method gets it; Python sees its depth as a read-only view of this buffer.
struct PyFrame {
  Frame frame;
};

PyFrame frameFromNumpy(const py::array& depth, const Intrinsics& K, const py::handle& T_W_C, int index, double timestamp_s) {
  const auto d = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(depth);
  if (!d || d.ndim() != 2 || d.shape(0) != K.height_px || d.shape(1) != K.width_px)
    throw ConfigError("depth_m: expected a float array of shape (" + std::to_string(K.height_px) + ", " + std::to_string(K.width_px) +
                      ") (K.height_px, K.width_px), metres along the optical axis, 0 = no measurement");
  PyFrame f;
  f.frame.K = K;
  f.frame.T_W_C = poseFrom(T_W_C);
  f.frame.index = index;
  f.frame.timestamp_s = timestamp_s;
  f.frame.depth = DepthImage(K.width_px, K.height_px);
  std::copy(d.data(), d.data() + d.size(), f.frame.depth.depth_m.begin());
  return f;
}

// The mesh moved into a capsule that the vertex and triangle views share: no copy.
py::tuple meshArrays(TriangleMesh&& mesh) {
  auto* owned = new TriangleMesh(std::move(mesh));
  py::capsule base(owned, [](void* p) { delete static_cast<TriangleMesh*>(p); });
  const auto nv = static_cast<py::ssize_t>(owned->vertices_W.size()), nt = static_cast<py::ssize_t>(owned->triangles.size());
  static_assert(sizeof(Vec3f) == 3 * sizeof(float), "Vec3f packs three floats");
  py::array V(py::dtype::of<float>(), {nv, py::ssize_t(3)}, {py::ssize_t(3 * sizeof(float)), py::ssize_t(sizeof(float))},
              owned->vertices_W.empty() ? nullptr : owned->vertices_W.data()->data(), base);
  py::array F(py::dtype::of<std::uint32_t>(), {nt, py::ssize_t(3)},
              {py::ssize_t(3 * sizeof(std::uint32_t)), py::ssize_t(sizeof(std::uint32_t))},
              owned->triangles.empty() ? nullptr : owned->triangles.data()->data(), base);
  return py::make_tuple(V, F);
}

py::dict statsDict(const MapStats& s) {
  auto opt = [](const std::optional<std::size_t>& v) { return v ? py::object(py::int_(*v)) : py::object(py::none()); };
  py::dict d("vertices"_a = opt(s.vertices), "faces"_a = opt(s.faces), "voxels"_a = opt(s.voxels), "nodes"_a = opt(s.nodes),
             "map_bytes"_a = s.map_bytes, "index_bytes"_a = s.index_bytes);
  for (const auto& [k, v] : s.counters) d[k.c_str()] = v;
  return d;
}

// The simulator: a scene (a name, a file, or its JSON as a dict), its sensor and noise; depth
// rendered at any pose, or at frame k of its trajectory (its events applied).
class Simulator {
 public:
  Simulator(const py::object& scene, const std::string& noise, std::uint64_t seed, int frames) {
    spec_ = py::isinstance<py::dict>(scene) ? parseScene(pyToJson(scene), "<scene dict>") : loadScene(scene.cast<std::string>());
    frames_ = frames > 0 ? frames : spec_.frames;
    poses_ = spec_.poses(frames_);
    frames_ = static_cast<int>(poses_.size());
    noise_.model = parseNoiseModel(noise, "noise");
    sim_ = std::make_unique<SimScene>(spec_, frames_);
    sensor_ = std::make_unique<DepthSensor>(sim_->rays(), spec_.K, noise_, seed);
  }
  const Intrinsics& K() const { return spec_.K; }
  int frames() const { return frames_; }
  py::array pose(int k) const { return poseArray(poses_.at(checked(k)).T_W_C); }
  PyFrame frame(int k) { return render(k, poses_.at(checked(k))); }
  PyFrame renderAt(const py::handle& T_W_C, int k) { return render(checked(k), StampedPose{0.0, poseFrom(T_W_C)}); }

 private:
  int checked(int k) const {
    if (k < 0 || k >= frames_) throw py::index_error("frame " + std::to_string(k) + ": expected 0 <= k < " + std::to_string(frames_));
    return k;
  }
  PyFrame render(int k, const StampedPose& pose) {
    py::gil_scoped_release release;
    sim_->setFrame(k);
    return PyFrame{sensor_->capture(k, pose)};
  }
  SceneSpec spec_;
  int frames_ = 0;
  std::vector<StampedPose> poses_;
  NoiseParams noise_;
  std::unique_ptr<SimScene> sim_;
  std::unique_ptr<DepthSensor> sensor_;
};

// A run's frames as the harness reads them: a simulated scene or a recorded sequence, in order.
class Sequence {
 public:
  Sequence(const std::string& scene, const std::string& dataset, const std::string& camera, const std::string& noise,
           std::uint64_t seed, int frames) {
    run_.name = "python";
    run_.scene = scene;
    run_.dataset = dataset;
    run_.camera = camera;
    run_.noise = noise;
    run_.seed = seed;
    run_.frames = frames;
    if (scene.empty() == dataset.empty()) throw ConfigError("Sequence: expected scene=NAME_OR_FILE or dataset=FOLDER, one of them");
    source_ = makeFrameSource(run_);
  }
  int size() const { return source_->numFrames(); }
  const Intrinsics& K() const { return source_->intrinsics(); }
  PyFrame frame(int k) {
    if (k != next_) throw py::index_error("frame " + std::to_string(k) + ": a sequence is read in order; expected frame " + std::to_string(next_));
    if (k >= size()) throw py::index_error("frame " + std::to_string(k) + ": the sequence has " + std::to_string(size()));
    py::gil_scoped_release release;
    PyFrame f{source_->frame(k, nullptr)};
    ++next_;
    return f;
  }

 private:
  RunSpec run_;
  std::unique_ptr<FrameSource> source_;
  int next_ = 0;
};

class PyMapper {
 public:
  PyMapper(const std::string& name, const py::object& params) : mapper_(makeMapper(name, pyToJson(params), "mabdi_bench.Mapper")) {}
  py::dict integrate(const PyFrame& f) {
    FrameResult r;
    {
      py::gil_scoped_release release;
      r = mapper_->integrate(f.frame);
    }
    py::dict stages, counters;
    for (const auto& [k, v] : r.stages_ms) stages[k.c_str()] = v;
    for (const auto& [k, v] : r.counters) counters[k.c_str()] = v;
    return py::dict("stages_ms"_a = stages, "counters"_a = counters);
  }
  py::dict stats() const { return statsDict(mapper_->stats()); }
  py::tuple mesh() {
    TriangleMesh m;
    {
      py::gil_scoped_release release;
      m = mapper_->extractMesh();
    }
    return meshArrays(std::move(m));
  }
  py::object render(const Intrinsics& K, const py::handle& T_W_C) {
    const Isometry3d T = poseFrom(T_W_C);
    auto* img = new DepthImage;
    bool ok;
    {
      py::gil_scoped_release release;
      ok = mapper_->renderExpected(K, T, *img);
    }
    if (!ok) {
      delete img;
      return py::none();
    }
    py::capsule base(img, [](void* p) { delete static_cast<DepthImage*>(p); });
    return py::array(py::dtype::of<float>(), {py::ssize_t(img->height_px), py::ssize_t(img->width_px)},
                     {py::ssize_t(img->width_px * sizeof(float)), py::ssize_t(sizeof(float))}, img->depth_m.data(), base);
  }
  void finish() {
    py::gil_scoped_release release;
    mapper_->finish();
  }
  void reset() { mapper_->reset(); }
  std::string name() const { return mapper_->name(); }
  py::object params() const { return jsonToPy(mapper_->params()); }

 private:
  std::unique_ptr<Mapper> mapper_;
};

// A suite run by the program itself (its isolation, locks and interrupts as on the command line):
// returns the exit code, the folder, its summary and index.html.
py::dict runSuiteCli(const std::string& suite, const std::string& out, const std::vector<std::string>& args) {
  std::vector<std::string> argv = {MABDI_EXECUTABLE, "run", suite, "--out", out};
  argv.insert(argv.end(), args.begin(), args.end());
  ProcessResult r;
  {
    py::gil_scoped_release release;
    r = runProcess(argv, true);
  }
  const std::string summary = out + "/summary.json";
  if (!pathExists(summary))
    throw std::runtime_error("mabdi-bench run " + suite + " wrote no " + summary + " (exit code " + std::to_string(r.exit_code) +
                             "): " + (r.error.empty() ? r.stderr_text : r.error));
  return py::dict("exit_code"_a = r.exit_code, "out_dir"_a = out, "summary"_a = jsonToPy(readJsonFile(summary)),
                  "index_html"_a = pathExists(out + "/index.html") ? py::object(py::str(out + "/index.html")) : py::object(py::none()),
                  "stderr"_a = r.stderr_text);
}

}  // namespace
}  // namespace mabdi

// Stays whole: the module's table of bindings, one declaration per name.
PYBIND11_MODULE(mabdi_bench, m) {
  using namespace mabdi;
  m.doc() = "mabdi-bench from Python: the simulator, the built-in mappers, suites and reports (README, \"Python\")";
  // The most general first: pybind11 tries the translators last registered first.
  py::register_exception<Error>(m, "Error", PyExc_RuntimeError);
  py::register_exception<ConfigError>(m, "ConfigError", PyExc_ValueError);
  py::register_exception<IoError>(m, "IoError", PyExc_OSError);

  py::class_<Intrinsics>(m, "Intrinsics", "Pinhole intrinsics and the sensor's working range")
      .def(py::init([](int width_px, int height_px, double fx, double fy, double cx, double cy, double min_depth_m, double max_depth_m) {
             Intrinsics K{width_px, height_px, fx, fy, cx, cy, min_depth_m, max_depth_m};
             K.validate("mabdi_bench.Intrinsics");
             return K;
           }),
           "width_px"_a = 640, "height_px"_a = 480, "fx"_a = Intrinsics{}.fx, "fy"_a = Intrinsics{}.fy, "cx"_a = 319.5, "cy"_a = 239.5,
           "min_depth_m"_a = 0.8, "max_depth_m"_a = 4.0)
      .def_readwrite("width_px", &Intrinsics::width_px)
      .def_readwrite("height_px", &Intrinsics::height_px)
      .def_readwrite("fx", &Intrinsics::fx)
      .def_readwrite("fy", &Intrinsics::fy)
      .def_readwrite("cx", &Intrinsics::cx)
      .def_readwrite("cy", &Intrinsics::cy)
      .def_readwrite("min_depth_m", &Intrinsics::min_depth_m)
      .def_readwrite("max_depth_m", &Intrinsics::max_depth_m)
      .def("__repr__", [](const Intrinsics& K) {
        std::ostringstream s;
        s << "Intrinsics(width_px=" << K.width_px << ", height_px=" << K.height_px << ", fx=" << K.fx << ", fy=" << K.fy
          << ", cx=" << K.cx << ", cy=" << K.cy << ", min_depth_m=" << K.min_depth_m << ", max_depth_m=" << K.max_depth_m << ")";
        return s.str();
      });

  py::class_<PyFrame>(m, "Frame", "One depth frame: depth_m (a read-only view of its buffer), K, T_W_C, index, timestamp_s")
      .def(py::init(&frameFromNumpy), "depth_m"_a, "K"_a, "T_W_C"_a, "index"_a = 0, "timestamp_s"_a = 0.0)
      .def_property_readonly("depth_m", [](py::object self) {
        const Frame& f = self.cast<const PyFrame&>().frame;
        py::array a(py::dtype::of<float>(), {py::ssize_t(f.depth.height_px), py::ssize_t(f.depth.width_px)},
                    {py::ssize_t(f.depth.width_px * sizeof(float)), py::ssize_t(sizeof(float))}, f.depth.depth_m.data(), self);
        py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
        return a;
      })
      .def_property_readonly("K", [](const PyFrame& f) { return f.frame.K; })
      .def_property_readonly("T_W_C", [](const PyFrame& f) { return poseArray(f.frame.T_W_C); })
      .def_property_readonly("index", [](const PyFrame& f) { return f.frame.index; })
      .def_property_readonly("timestamp_s", [](const PyFrame& f) { return f.frame.timestamp_s; })
      .def_property_readonly("valid_px", [](const PyFrame& f) { return f.frame.depth.countValid(); });

  py::class_<Simulator>(m, "Simulator", "The Embree depth simulator over a scene (name, file, or dict)")
      .def(py::init<const py::object&, const std::string&, std::uint64_t, int>(), "scene"_a, "noise"_a = "none", "seed"_a = 1,
           "frames"_a = -1)
      .def_property_readonly("K", &Simulator::K)
      .def_property_readonly("frames", &Simulator::frames)
      .def("pose", &Simulator::pose, "k"_a, "Camera-to-world pose of trajectory frame k (4x4)")
      .def("frame", &Simulator::frame, "k"_a, "Frame k of the scene's trajectory, its events applied")
      .def("render", &Simulator::renderAt, "T_W_C"_a, "k"_a = 0, "Depth at a pose (4x4 camera-to-world), the scene as at frame k");

  py::class_<Sequence>(m, "Sequence", "A run's frames as the harness reads them (scene= or dataset=), in order")
      .def(py::init<const std::string&, const std::string&, const std::string&, const std::string&, std::uint64_t, int>(),
           "scene"_a = "", "dataset"_a = "", "camera"_a = "", "noise"_a = "none", "seed"_a = 1, "frames"_a = -1)
      .def("__len__", &Sequence::size)
      .def_property_readonly("K", &Sequence::K)
      .def("frame", &Sequence::frame, "k"_a);

  py::class_<PyMapper>(m, "Mapper", "A mapping method by name (mapper_names()) with its parameters")
      .def(py::init<const std::string&, const py::object&>(), "name"_a, "params"_a = py::none())
      .def("integrate", &PyMapper::integrate, "frame"_a, "Integrate a Frame; returns {'stages_ms', 'counters'}")
      .def("integrate",
           [](PyMapper& self, const py::array& depth, const Intrinsics& K, const py::handle& T, int index, double ts) {
             return self.integrate(frameFromNumpy(depth, K, T, index, ts));
           },
           "depth_m"_a, "K"_a, "T_W_C"_a, "index"_a = 0, "timestamp_s"_a = 0.0)
      .def("stats", &PyMapper::stats)
      .def("mesh", &PyMapper::mesh, "(vertices (N, 3) float32, triangles (M, 3) uint32), views of the extracted mesh")
      .def("render", &PyMapper::render, "K"_a, "T_W_C"_a, "The depth the map predicts, or None")
      .def("finish", &PyMapper::finish)
      .def("reset", &PyMapper::reset)
      .def_property_readonly("name", &PyMapper::name)
      .def_property_readonly("params", &PyMapper::params);

  m.def("mapper_names", &mapperNames);
  m.def("default_params", [](const std::string& name) { return jsonToPy(defaultParams(name)); }, "name"_a);
  m.def("builtin_suites", &builtinSuiteNames);
  m.def("run_suite", &runSuiteCli, "suite"_a, "out"_a, "args"_a = std::vector<std::string>{},
        "Run a suite with mabdi-bench (extra command-line arguments in args); returns exit_code, out_dir, summary, index_html (None without plots), stderr");
  m.def("read_report", [](const std::string& path) {
    std::string p = path;
    if (isDirectory(p)) p = pathExists(p + "/summary.json") ? p + "/summary.json" : p + "/report.json";
    return jsonToPy(readJsonFile(p));
  }, "path"_a, "A report (report.json, summary.json, or a folder holding one) as a dict");
}
