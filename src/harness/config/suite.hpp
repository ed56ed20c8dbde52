#pragma once
// Benchmark suites (JSON, see scenes/suites/ and results/README.md): runs (a scene or a recorded
// dataset, frames, noise, seed, per-method overrides) and the methods with their parameters.
// Grids: a list of values for a method parameter expands that method into one variant per value
// (the product over its listed parameters), labelled after them ("tsdf+voxel_size_m=0.01"); a
// list for a run field (scene, noise, seed, frames) expands the run the same way
// ("bunnies+noise=kinect"); "repetitions": R repeats every run with seeds seed, seed+1, ...
// ("bunnies+rep=2"). A cell (harness/sweep/cells.hpp) is one method variant of one expanded run.
#include <optional>
#include <string>
#include <vector>

#include "core/json_util.hpp"
#include "harness/figures/quality.hpp"
#include "harness/outputs/render.hpp"
#include "sensor/trajectory.hpp"

namespace mabdi {

struct MethodSpec {
  std::string label;   // unique name in the report ("mabdi", "tsdf_carving", ...)
  std::string method;  // registry name: mabdi | append | tsdf
  json params = json::object();
  std::string base_label;        // the label in the suite file, before grid suffixes
  json swept = json::object();   // the grid's values of this variant (parameter -> value)
};

struct RunSpec {
  std::string name;
  std::string base_name;      // the name in the suite file, before sweep suffixes
  std::string scene;         // scene name or path (simulated runs)
  std::string dataset;       // recorded sequence folder (real runs); empty for simulated
  std::string format = "tum";
  std::string camera;        // datasets: camera JSON or fr1|fr2|fr3 (empty: <dataset>/camera.json)
  int frames = -1;           // -1: the scene's own count / the whole sequence
  int first_frame = 0;       // datasets: first frame and stride
  int stride = 1;
  std::string noise = "none";
  json structured_light = json::object();  // the structured_light model's parameters over its defaults
  std::uint64_t seed = 1;
  int rep = 0;                  // repetition index (seed = the suite's seed + rep)
  json swept = json::object();  // the grid's run-field values of this run (field -> value)
  std::vector<MethodSpec> methods;
  QualityParams quality;
  RenderParams render;  // the pictures of the meshes (harness/outputs/render.hpp)
  // Stale faces: map faces farther than stale_distance_m from the scene as it is at that frame,
  // counted every frame (simulated runs). Off unless the suite asks for it.
  bool stale_faces = false;
  double stale_distance_m = 0.02;
  double stale_distance_sigmas = 0;  // > 0: the tolerance in sigmas of the run's sensor model instead
  int stale_max_samples = 200000;  // faces tested per frame (uniform stride; exact below this)
  // Missing surface: the area of the surface seen so far, where it is now, that the map does not
  // cover within stale_distance_m (results/README.md), every frame (simulated runs).
  bool missing_surface = false;
  double missing_spacing_m = 0.02;   // surface samples: one per piece no longer than this
  int missing_max_samples = 200000;  // seen samples tested per frame (uniform stride; exact below this)
  // Layers (Mapper::layersAt): every layers_every frames and at the last, each method's surfaces
  // within layers_window_m behind the first hit, over every layers_stride_px-th pixel.
  bool layers = false;
  int layers_every = 1;
  int layers_stride_px = 4;
  double layers_window_m = 0.05;
  /// Datasets: the sensor model and pose error over what the recording says (core/sigma_model.hpp:
  /// a model name; a preset or "T_MM,ROT_DEG[,TIME_MS]"); empty: as it says.
  std::string sensor_model;
  std::string pose_error;
  /// Datasets whose sensor is not named: measure it from the frames (calib/calibration.hpp) and
  /// read the poses at the measured clock offset ("calibrate", --no-calibrate turns it off).
  bool calibrate = true;
  /// Datasets: the clock offset between depth and poses, over the calibration's ("clock_offset_ms",
  /// --clock-offset-ms): a depth frame's pose is the ground truth at its stamp plus this.
  std::optional<double> clock_offset_ms;
  /// Whether every method's final mesh is written as <label>.ply ("export_meshes", --export-meshes):
  /// pictures and figures are made from the meshes in memory either way.
  bool export_meshes = true;
  /// Simulated runs: the error of the poses handed to the mappers (sensor/trajectory.hpp), from
  /// "pose_error" (a preset, "T_MM,ROT_DEG", or {"model": "white"|"walk", "t_mm", "rot_deg"}).
  PoseErrorParams pose_noise;
};

struct SuiteSpec {
  std::string name;
  std::string file;
  std::vector<std::string> plugins;  // "plugins": the files loaded for it (absolute)
  std::vector<RunSpec> runs;  // sweeps already expanded
};

/// Parse and validate a suite (structure, keys, types, method names and parameters). Throws
/// ConfigError naming `file` and the field.
SuiteSpec parseSuite(const json& j, const std::string& file);
/// A Python method's registry name from "FILE.py:Class" (FILE relative to `base_dir` when it is
/// there, else to the working folder; made absolute) or "module:Class": "python:WHERE:Class".
/// ConfigError / IoError naming `file` and `field` for another form, a missing file, or a build
/// without Python.
std::string pythonMethodName(const std::string& target, const std::string& base_dir, const std::string& file,
                             const std::string& field);
/// Why `name` may not become a file or folder name under --out (empty: it may): only letters,
/// digits and _ - . = + , are allowed, and not "." or "..", so a name cannot climb out of the
/// output folder, name a device or hold a shell or control character.
std::string fileNameProblem(const std::string& name);
/// A suite file path, or a built-in name (scenes/suites/<name>.json).
SuiteSpec loadSuite(const std::string& name_or_path);
std::vector<std::string> builtinSuiteNames();
std::string suiteDir();

/// Command-line overrides applied to every run of a parsed suite.
struct SuiteOverrides {
  std::vector<std::string> runs;     // keep only these (base or expanded names)
  std::vector<std::string> methods;  // keep only these labels
  int frames = -1;
  long long seed = -1;
  std::vector<std::string> sets;     // "LABEL.PARAM=VALUE" (a JSON list VALUE is a grid)
  int repetitions = 0;               // > 0: repeat every run this many times (seeds seed, seed+1, ...)
  int quality_every = -1;            // -1: as the suite says
  bool no_quality = false;
  bool no_render = false;
  bool export_meshes = false;        // true: every run writes its meshes, whatever the suite says
};
void applyOverrides(SuiteSpec& suite, const SuiteOverrides& o);

}  // namespace mabdi
