// mabdi-bench: the command line.
//   run [SUITE] ...          run a benchmark suite (default: main) or a recorded --dataset
//   simulate SCENE ...       export a simulated sequence in the TUM RGB-D layout
//   twin DATASET ...         the twin of a recorded clip (its TSDF mesh, poses, camera) and the comparison
//   calibrate DATASET ...    a recording's noise, quantisation, pose error and clock offset, from its frames
//   plot DIR                 redraw the plots from the reports under DIR
//   render DIR ...           draw the pictures of the meshes again from the PLY files under DIR
//   cells [SUITE] ...        list the suite's cells (id, run, method; their state with --out)
//   merge DIR... [--out O]   reports, summary.json, results.csv, plots and index.html from cells
//   compare A B              two result folders, cell by cell (counts exactly, timings by U test)
//   slurm [SUITE] --out DIR  the cells not finished as one Slurm job array, and a merge job
#include <malloc.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <csignal>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/interrupt.hpp"
#include "app/commands.hpp"
#include "core/process.hpp"
#include "harness/outputs/plots.hpp"
#include "harness/outputs/sysinfo.hpp"
#include "harness/sweep/cells.hpp"
#include "harness/sweep/compare.hpp"
#include "harness/sweep/merge.hpp"
#include "harness/outputs/pictures.hpp"
#include "harness/config/registry.hpp"
#include "harness/run/runner.hpp"
#include "harness/sweep/slurm.hpp"
#include "harness/config/suite.hpp"
#include "harness/run/twin.hpp"
#include "harness/run/isolate.hpp"
#include "plugin/plugin_host.hpp"
#ifdef MABDI_WITH_PYTHON
#include "python/host/python_methods.hpp"
#endif
#include "scene/scene.hpp"
#include "scene/tum_reader.hpp"

namespace fs = std::filesystem;
using namespace mabdi;

namespace {

std::vector<std::string> splitCsv(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

// The options that give a suite and how it runs: shared by run, cells and slurm.
struct RunArgs {
  std::string suite_name = "main", out_dir, runs_csv, methods_csv, dataset, format = "tum", camera, shard;
  std::string sensor_model, pose_error;
  bool no_calibrate = false;
  std::optional<double> clock_offset_ms;
  int frames = -1, threads = 0, quality_every = -1, repetitions = 0;
  long long seed = -1;
  double max_map_mb = 0;
  std::vector<std::string> sets, cells, plugins, pythons;
  bool no_plots = false, no_quality = false, no_render = false, force = false, export_meshes = false;
  bool suite_given = false;

  void add(CLI::App* c, bool running) {
    c->add_option("suite", suite_name, "Suite JSON file or built-in suite name")->capture_default_str();
    c->add_option("--out", out_dir, "Output folder (default results/<suite>)");
    c->add_option("--runs", runs_csv, "Only these runs, comma-separated");
    c->add_option("--methods", methods_csv, "Only these methods, comma-separated (mabdi,append,tsdf)");
    c->add_option("--frames", frames, "Frames per run (overrides the suite)")->check(CLI::Range(1, 1000000));
    c->add_option("--seed", seed, "Noise seed (overrides the suite)")->check(CLI::Range(0LL, 9007199254740992LL));
    c->add_option("--set", sets, "METHOD.PARAM=VALUE parameter override (repeatable; a JSON list is a grid)");
    c->add_option("--repetitions", repetitions, "Repeat every run R times, with seeds seed, seed+1, ...")->check(CLI::Range(1, 1000));
    c->add_option("--dataset", dataset, "A recorded sequence folder: run it without a suite, or use it for the suite's dataset runs");
    c->add_option("--format", format, "Dataset format")->capture_default_str();
    c->add_option("--camera", camera, "Dataset intrinsics: camera JSON or fr1|fr2|fr3 (default <dataset>/camera.json)");
    c->add_option("--sensor-model", sensor_model,
                  "Dataset runs: the sensor's noise model (none, zbuffer, kinect, kinect_nguyen, coefficients) over camera.json's");
    c->add_option("--pose-error", pose_error,
                  "Dataset runs: the poses' error (exact, mocap, or \"T_MM,ROT_DEG[,TIME_MS]\") over camera.json's");
    c->add_flag("--no-calibrate", no_calibrate,
                "Dataset runs: do not measure an unnamed sensor from the frames (MABDI's sensor.model auto then takes it as noise-free)");
    c->add_option("--clock-offset-ms", clock_offset_ms,
                  "Dataset runs: the clock offset between depth and poses (a frame's pose is read at its stamp + this), over the calibration's")
        ->check(CLI::Range(-1000.0, 1000.0));
    c->add_option("--plugin", plugins, "Load a method plugin (a .so built against mabdi_bench/plugin.h, or a name N for libmabdi_N.so; repeatable)");
    c->add_option("--python", pythons, "Run a Python method beside the suite's: FILE.py:Class or module:Class (its label the class's name; repeatable)");
    c->add_flag("--no-quality", no_quality, "Do not measure reconstruction quality");
    c->add_option("--quality-every", quality_every, "Also measure quality every K frames (0: final mesh only)")->check(CLI::Range(0, 1000000));
    c->add_flag("--no-render", no_render, "Do not draw the pictures of the meshes (meshes.png, error.png, progression.png)");
    c->add_flag("--export-meshes", export_meshes, "Write every method's final mesh as <label>.ply, also where the suite says \"export_meshes\": false");
    if (!running) return;
    c->add_option("--threads", threads, "Worker threads (default: all cores)")->check(CLI::Range(1, 1024));
    c->add_option("--max-map-mb", max_map_mb, "Map budget per method in MB (default: a quarter of RAM)")->check(CLI::Range(0.001, 1e9));
    c->add_flag("--no-plots", no_plots, "Do not draw plots");
    c->add_flag("--force", force, "Run the cells that are finished with the same key again");
  }

  SuiteSpec suite() const {
    if (format != "tum") throw ConfigError("--format", "--format", "\"" + format + "\"", "tum");
    const std::vector<std::string> plugin_methods = loadPlugins();
    SuiteSpec suite;
    if (!dataset.empty() && !suite_given) {
      RunSpec r;
      r.dataset = dataset;
      r.camera = camera;
      fs::path p(dataset);
      if (p.filename().empty()) p = p.parent_path();
      // The folder's name, made safe as a file name (it names the run's output folder).
      std::string name = p.filename().string();
      for (char& c : name)
        if (!fileNameProblem(std::string(1, c)).empty()) c = '_';
      if (!fileNameProblem(name).empty()) name = "dataset";
      r.name = r.base_name = name;
      for (const auto& m : baseMapperNames()) r.methods.push_back({m, m, json::object(), m, json::object()});
      suite.name = r.name;
      suite.runs.push_back(r);
    } else {
      suite = loadSuite(suite_name);
      if (!dataset.empty() || !camera.empty()) {
        bool any = false;
        for (auto& r : suite.runs)
          if (!r.dataset.empty()) {
            if (!dataset.empty()) r.dataset = dataset;
            if (!camera.empty()) r.camera = camera;
            any = true;
          }
        if (!any) throw ConfigError("--dataset", "--dataset", "\"" + dataset + "\"", "a suite with dataset runs (this suite has only simulated ones)");
      }
    }
    // A --plugin's methods run next to the suite's (with their defaults) in every run that does not
    // name them already; --methods then picks among them all. So do --python's classes.
    for (auto& r : suite.runs)
      for (const auto& n : plugin_methods)
        if (std::none_of(r.methods.begin(), r.methods.end(), [&](const MethodSpec& m) { return m.label == n || m.method == n; }))
          r.methods.push_back({n, n, json::object(), n, json::object()});
    for (const auto& [label, name] : pythonMethods())
      for (auto& r : suite.runs)
        if (std::none_of(r.methods.begin(), r.methods.end(), [&](const MethodSpec& m) { return m.label == label; }))
          r.methods.push_back({label, name, json::object(), label, json::object()});
    if (!sensor_model.empty() || !pose_error.empty()) {
      SigmaModel check;  // named now: a bad name is an error before anything runs
      applySensorNames(check, sensor_model, pose_error, sensor_model.empty() ? "--pose-error" : "--sensor-model");
      bool any = false;
      for (auto& r : suite.runs)
        if (!r.dataset.empty()) {
          if (!sensor_model.empty()) r.sensor_model = sensor_model;
          if (!pose_error.empty()) r.pose_error = pose_error;
          any = true;
        }
      if (!any)
        throw ConfigError(sensor_model.empty() ? "--pose-error" : "--sensor-model", "runs", "only simulated runs",
                          "a suite with dataset runs (a simulated run's sensor model is its noise; its pose error the suite's pose_error)");
    }
    if (no_calibrate || clock_offset_ms) {
      bool any = false;
      for (auto& r : suite.runs)
        if (!r.dataset.empty()) {
          if (no_calibrate) r.calibrate = false;
          if (clock_offset_ms) r.clock_offset_ms = *clock_offset_ms;
          any = true;
        }
      if (!any)
        throw ConfigError(no_calibrate ? "--no-calibrate" : "--clock-offset-ms", "runs", "only simulated runs",
                          "a suite with dataset runs (a simulated run's clock is its pose_error's clock_offset_ms)");
    }
    SuiteOverrides ov;
    ov.runs = splitCsv(runs_csv);
    ov.methods = splitCsv(methods_csv);
    ov.frames = frames;
    ov.seed = seed;
    ov.sets = sets;
    ov.repetitions = repetitions;
    ov.quality_every = quality_every;
    ov.no_quality = no_quality;
    ov.no_render = no_render;
    ov.export_meshes = export_meshes;
    applyOverrides(suite, ov);
    return suite;
  }
  /// The --python classes: (label, registry name), checked (the module imported, the class's form).
  std::vector<std::pair<std::string, std::string>> pythonMethods() const {
    std::vector<std::pair<std::string, std::string>> out;
    for (const auto& p : pythons) {
      const std::string name = pythonMethodName(p, "", "--python", "--python");
      const std::string label = name.substr(name.rfind(':') + 1);  // the class: letters, digits and _
      validateMethodParams(name, json::object(), "--python " + p);
      out.emplace_back(label, name);
    }
    return out;
  }
  /// The --plugin files, loaded (their methods join the built-ins); returns their methods' names.
  std::vector<std::string> loadPlugins() const {
    std::vector<std::string> names;
    for (const auto& p : plugins) {
      try {
        for (const auto& n : loadPlugin(resolvePluginPath(p, ""))) names.push_back(n);
      } catch (const IoError& e) {
        throw IoError(std::string("--plugin: ") + e.what());
      } catch (const ConfigError& e) {
        throw ConfigError(std::string("--plugin: ") + e.what());
      }
    }
    return names;
  }
  std::string outDir(const SuiteSpec& s) const { return out_dir.empty() ? (fs::path("results") / s.name).string() : out_dir; }

  /// The arguments of `run` that give the same suite (for Slurm's tasks): paths made absolute.
  std::vector<std::string> forward() const {
    std::vector<std::string> a;
    auto abs = [](const std::string& p) { return pathExists(p) ? fs::absolute(p).string() : p; };
    if (suite_given || dataset.empty()) a.push_back(abs(suite_name));
    for (const auto& p : plugins) a.insert(a.end(), {"--plugin", resolvePluginPath(p, "")});
    for (const auto& p : pythons) {
      const std::size_t colon = p.rfind(':');
      a.insert(a.end(), {"--python", colon == std::string::npos ? p : abs(p.substr(0, colon)) + p.substr(colon)});
    }
    if (!runs_csv.empty()) a.insert(a.end(), {"--runs", runs_csv});
    if (!methods_csv.empty()) a.insert(a.end(), {"--methods", methods_csv});
    if (frames > 0) a.insert(a.end(), {"--frames", std::to_string(frames)});
    if (seed >= 0) a.insert(a.end(), {"--seed", std::to_string(seed)});
    for (const auto& x : sets) a.insert(a.end(), {"--set", x});
    if (repetitions > 0) a.insert(a.end(), {"--repetitions", std::to_string(repetitions)});
    if (!sensor_model.empty()) a.insert(a.end(), {"--sensor-model", sensor_model});
    if (!pose_error.empty()) a.insert(a.end(), {"--pose-error", pose_error});
    if (no_calibrate) a.push_back("--no-calibrate");
    if (clock_offset_ms) {
      char buf[64];
      std::snprintf(buf, sizeof buf, "%.17g", *clock_offset_ms);
      a.insert(a.end(), {"--clock-offset-ms", buf});
    }
    if (!dataset.empty()) a.insert(a.end(), {std::string("--dataset"), abs(dataset)});
    if (!camera.empty()) a.insert(a.end(), {std::string("--camera"), abs(camera)});
    if (no_quality) a.push_back("--no-quality");
    if (quality_every >= 0) a.insert(a.end(), {"--quality-every", std::to_string(quality_every)});
    if (no_render) a.push_back("--no-render");
    if (export_meshes) a.push_back("--export-meshes");
    if (max_map_mb > 0) a.insert(a.end(), {"--max-map-mb", std::to_string(max_map_mb)});
    return a;
  }
};

// `mabdi-bench methods`: every method with its parameters (a plugin's from its schema).
int printMethods(const std::string& only) {
  const auto names = mapperNames();
  if (!only.empty() && std::find(names.begin(), names.end(), only) == names.end())
    throw ConfigError("methods", "name", "\"" + only + "\"", "one of: " + joinNames(names) + " (a plugin's method needs --plugin)");
  for (const auto& n : names) {
    if (!only.empty() && n != only) continue;
    if (const PluginMethodInfo* p = findPluginMethod(n)) {
      std::cout << n << "  (plugin " << p->plugin_name << (p->plugin_version.empty() ? "" : " " + p->plugin_version) << ", " << p->path
                << ")" << (p->description.empty() ? "" : ": " + p->description) << "\n";
      for (const auto& q : p->params) {
        auto num = [](double x) {
          char buf[32];
          std::snprintf(buf, sizeof buf, "%.10g", x);
          return std::string(buf);
        };
        std::string range;
        if (q.minimum) range += " >= " + num(*q.minimum);
        if (q.maximum) range += std::string(q.minimum ? "," : "") + " <= " + num(*q.maximum);
        if (!q.enum_values.empty()) range += " one of " + joinNames(q.enum_values);
        std::cout << "  " << q.name << " = " << q.default_value.dump() << "  (" << q.type << range << ")"
                  << (q.description.empty() ? "" : " " + q.description) << "\n";
      }
      continue;
    }
    std::cout << n << "  (built-in)\n";
    const json d = defaultParams(n);
    for (auto it = d.begin(); it != d.end(); ++it) std::cout << "  " << it.key() << " = " << it.value().dump() << "\n";
  }
  return 0;
}

// ---- the subcommands: each its options (add) and what it does (exec) ----
struct RunCommand {
  CLI::App* cmd = nullptr;
  RunArgs ra;
  bool isolate = false, no_isolate = false;
  double cell_timeout_s = 0;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("run", "Run a benchmark suite (default: main) or a recorded dataset");
    ra.add(cmd, true);
    cmd->add_option("--shard", ra.shard, "Run every N-th cell from the I-th (I/N, 0 <= I < N); merge the shards' folder afterwards");
    cmd->add_option("--cell", ra.cells, "Run only this cell (its id from `cells`; repeatable)");
    cmd->add_flag("--isolate", isolate, "Run every cell in a child process of its own (a crash or a hang fails that cell only)");
    cmd->add_flag("--no-isolate", no_isolate, "Run every cell in this process, plugin methods' too (isolated by default)");
    cmd->add_option("--cell-timeout", cell_timeout_s, "Time limit per isolated cell in seconds (implies --isolate)")->check(CLI::Range(0.1, 1e7));
  }
  int exec() {
    ra.suite_given = cmd->count("suite") > 0;
    const SuiteSpec suite = ra.suite();
    RunOptions opt;
    opt.out_dir = ra.outDir(suite);
    opt.threads = ra.threads;
    opt.max_map_bytes = static_cast<std::size_t>(ra.max_map_mb * 1024.0 * 1024.0);
    opt.progress = isatty(STDERR_FILENO) != 0;
    opt.plots = !ra.no_plots;
    opt.force = ra.force;
    opt.cells = ra.cells;
    if (!ra.shard.empty()) opt.shard = parseShard(ra.shard);
    if (isolate && no_isolate) throw ConfigError("--isolate", "--isolate", "with --no-isolate", "one of the two");
    if (no_isolate && cell_timeout_s > 0) throw ConfigError("--cell-timeout", "--cell-timeout", "with --no-isolate", "an isolated run (a limit kills a child process)");
    opt.isolate = isolate;
    opt.no_isolate = no_isolate;
    opt.cell_timeout_s = cell_timeout_s;
    opt.child_args = ra.forward();
    if (const char* fd = std::getenv(kCellChildEnv)) {  // an isolated cell's child (harness/run/isolate.hpp)
      opt.progress_fd = std::atoi(fd);
      opt.cell_locks = false;
      signal(SIGPIPE, SIG_IGN);  // a parent gone: the progress write fails, the cell still ends
    }
    installInterruptHandler();  // Ctrl-C: finish the frame, write what is done, mark the rest interrupted
    return runSuite(suite, opt);
  }
};

struct CellsCommand {
  CLI::App* cmd = nullptr;
  RunArgs ca;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("cells", "List the cells of a suite (with --out: whether each is finished there)");
    ca.add(cmd, false);
  }
  int exec() {
    ca.suite_given = cmd->count("suite") > 0;
    const SuiteSpec suite = ca.suite();
    std::cout << formatCellList(listCells(suite), suite, ca.out_dir);
    return 0;
  }
};

struct MergeCommand {
  CLI::App* cmd = nullptr;
  std::vector<std::string> dirs;
  std::string out;
  bool no_plots = false;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("merge", "Merge the cells of result folders: reports, summary.json, results.csv, plots, index.html");
    cmd->add_option("dirs", dirs, "Result folders")->required();
    cmd->add_option("--out", out, "Output folder (default: the first folder)");
    cmd->add_flag("--no-plots", no_plots, "Do not draw plots, Pareto plots or index.html");
  }
  int exec() {
    MergeOptions mo;
    mo.plots = !no_plots;
    return mergeResults(dirs, out.empty() ? dirs.front() : out, mo);
  }
};

struct CompareCommand {
  CLI::App* cmd = nullptr;
  std::string a, b;
  CompareOptions co;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("compare", "Compare two result folders cell by cell: counts exactly, timings by a Mann-Whitney U test");
    cmd->add_option("old", a, "The old result folder")->required();
    cmd->add_option("new", b, "The new result folder")->required();
    cmd->add_option("--threshold", co.threshold, "A significant slow-down beyond this fraction fails (default 0.05)")->check(CLI::Range(0.0, 100.0));
    cmd->add_option("--alpha", co.alpha, "Significance level of the U test (default 0.05)")->check(CLI::Range(1e-9, 0.5));
  }
  int exec() { return compareResults(a, b, co, std::cout); }
};

struct SlurmCommand {
  CLI::App* cmd = nullptr;
  RunArgs sa;
  SlurmOptions so;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("slurm", "Submit the suite's unfinished cells to Slurm as a job array, and a merge job after it");
    sa.add(cmd, false);
    cmd->add_option("--partition", so.partition, "Slurm partition (default: the cluster's default)");
    cmd->add_option("--max-parallel", so.max_parallel, "At most K tasks at once (--array=0-N%K)")->check(CLI::Range(1, 100000));
    cmd->add_option("--time", so.time, "Time limit per task (Slurm's form)")->capture_default_str();
    cmd->add_option("--threads", so.cpus_per_task, "CPUs per task (and the task's --threads)")->check(CLI::Range(1, 1024));
    cmd->add_flag("--force", so.force, "Submit the finished cells too");
    cmd->add_flag("--dry-run", so.dry_run, "Write the scripts and print what would be submitted");
  }
  int exec() {
    sa.suite_given = cmd->count("suite") > 0;
    const SuiteSpec suite = sa.suite();
    so.out_dir = sa.outDir(suite);
    return slurmSubmit(suite, sa.forward(), so);
  }
};

struct SimulateCommand {
  CLI::App* cmd = nullptr;
  std::string scene_name, noise = "none", out, pose_error;
  int frames = -1;
  std::uint64_t seed = 1;
  bool pose_walk = false;
  double clock_offset_ms = 0;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("simulate", "Export a simulated sequence in the TUM RGB-D layout");
    cmd->add_option("scene", scene_name, "Scene JSON file or built-in scene name")->required();
    cmd->add_option("--frames", frames, "Number of frames (default: the scene's)")->check(CLI::Range(1, 1000000));
    cmd->add_option("--noise", noise, "none | zbuffer | kinect | structured_light")->capture_default_str();
    cmd->add_option("--seed", seed, "Noise seed")->capture_default_str();
    cmd->add_option("--pose-error", pose_error,
                    "Pose error of the written poses: a preset (exact, mocap) or \"T_MM,ROT_DEG\" (white noise per axis and frame)");
    cmd->add_flag("--pose-walk", pose_walk, "The pose error as a random walk (its steps of --pose-error; needs --pose-error)");
    cmd->add_option("--clock-offset-ms", clock_offset_ms,
                    "A known clock offset of the written poses: frame k's pose is found at its stamp + this (as calibrate reports it)")
        ->check(CLI::Range(-1000.0, 1000.0));
    cmd->add_option("--out", out, "Output folder")->required();
  }
  int exec() { return simulate(scene_name, frames, noise, seed, pose_error, pose_walk, clock_offset_ms, out); }
};

// `mabdi-bench calibrate DATASET`: the recording's own sensor (calib/calibration.hpp).
struct CalibrateCommand {
  CLI::App* cmd = nullptr;
  std::string dataset, camera;
  bool as_json = false, no_cache = false;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("calibrate", "Measure a recording's depth noise, quantisation, pose error and clock offset from its frames");
    cmd->add_option("dataset", dataset, "A recorded sequence folder (TUM RGB-D layout)")->required();
    cmd->add_option("--camera", camera, "Intrinsics: camera JSON or fr1|fr2|fr3 (default <dataset>/camera.json)");
    cmd->add_flag("--json", as_json, "Print the sensor block as one JSON object on stdout (camera.json's keys, the offset, the report)");
    cmd->add_flag("--no-cache", no_cache, "Measure again, neither reading nor writing the cache");
  }
  int exec() const { return printCalibration(dataset, camera, as_json, no_cache); }
};

struct TwinCommand {
  CLI::App* cmd = nullptr;
  TwinOptions tw;
  bool no_plots = false;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("twin", "Build the twin of a recorded clip (its TSDF mesh, poses and camera) and compare them");
    cmd->add_option("dataset", tw.dataset, "A recorded sequence folder (TUM RGB-D layout)")->required();
    cmd->add_option("--camera", tw.camera, "Intrinsics: camera JSON or fr1|fr2|fr3 (default <dataset>/camera.json)");
    cmd->add_option("--name", tw.name, "The clip's name in the results (default: its folder's)");
    cmd->add_option("--noise", tw.noises, "The twins' noise models (repeatable; default structured_light and kinect)")
        ->check(CLI::IsMember({"none", "zbuffer", "kinect", "structured_light"}));
    cmd->add_option("--pose-error", tw.pose_error, "The twins' pose error: a preset (exact, mocap) or \"T_MM,ROT_DEG\"")
        ->capture_default_str();
    cmd->add_option("--depth-camera-focal", tw.depth_camera_focal_px,
                    "structured_light: the IR camera's focal length (px) when the clip's depth is registered to a wider camera; "
                    "-1: 585.5 (the Kinect v1's) for the fr1/fr2/fr3 presets (TUM registers depth to colour), else 0")
        ->capture_default_str()->check(CLI::Range(-1.0, 1e5));
    cmd->add_option("--voxel-size", tw.voxel_size_m, "The reconstruction's TSDF voxel size (m)")->capture_default_str()->check(CLI::Range(0.002, 0.2));
    cmd->add_option("--frames", tw.frames, "Frames of the clip (default: all)")->check(CLI::Range(1, 1000000));
    cmd->add_option("--seed", tw.seed, "The twins' noise seed")->capture_default_str();
    cmd->add_option("--threads", tw.threads, "Worker threads (default: all cores)")->check(CLI::Range(1, 1024));
    cmd->add_option("--out", tw.out_dir, "Output folder")->required();
    cmd->add_flag("--no-plots", no_plots, "Skip the plots");
  }
  int exec() {
    tw.plots = !no_plots;
    return runTwin(tw);
  }
};

struct MethodsCommand {
  CLI::App* cmd = nullptr;
  RunArgs ma;
  std::string name;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("methods", "List the methods (built-in and plugins') with their parameters and defaults");
    cmd->add_option("name", name, "Only this method");
    cmd->add_option("--plugin", ma.plugins, "Load a method plugin first (a .so or a name; repeatable)");
  }
  int exec() {
    ma.loadPlugins();
    return printMethods(name);
  }
};

struct PlotCommand {
  CLI::App* cmd = nullptr;
  std::string dir;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("plot", "Redraw the plots from the reports under DIR");
    cmd->add_option("dir", dir, "A run or suite results folder")->required();
  }
  int exec() {
    if (!fs::is_directory(dir)) throw IoError(dir + ": results folder not found");
    return drawPlots(dir) ? 0 : 1;
  }
};

struct RenderCommand {
  CLI::App* cmd = nullptr;
  std::string dir, pose;
  bool no_plots = false;
  RedrawOptions ro;
  void add(CLI::App& app) {
    cmd = app.add_subcommand("render", "Draw the pictures of the meshes again from the PLY files of finished runs");
    cmd->add_option("dir", dir, "A run or suite results folder")->required();
    cmd->add_option("--view", ro.view, "last | overview | pose | all")->capture_default_str()->check(CLI::IsMember({"last", "overview", "pose", "all"}));
    cmd->add_option("--pose", pose, "A camera as a TUM line: [timestamp] tx ty tz qx qy qz qw (camera-to-world)");
    cmd->add_option("--width", ro.render.width_px, "Picture width in pixels")->capture_default_str()->check(CLI::Range(16, 8192));
    cmd->add_option("--height", ro.render.height_px, "Picture height in pixels")->capture_default_str()->check(CLI::Range(16, 8192));
    cmd->add_flag("--no-plots", no_plots, "Only the panels (renders/), not meshes.png, error.png, progression.png");
  }
  int exec() {
    if (!pose.empty()) ro.pose = parseTumPose(pose, "--pose");
    const int drawn = redrawPictures(dir, ro);
    std::cout << "drew " << drawn << " pictures under " << dir << "\n";
    return no_plots || drawPlots(dir) ? 0 : 1;
  }
};

// The command line parsed: 0 to go on; else the exit status, with `done` set: help or the version
// printed (status 0), or a wrong flag or value (status 2 and the flag's message, its range, its form).
int parseCommandLine(CLI::App& app, int argc, char** argv, bool& done) {
  done = true;
  // An unknown subcommand is named, with the valid ones (CLI11 would only say one is required).
  const std::vector<std::string> subcommands = {"run", "simulate", "twin", "calibrate", "plot", "render", "cells", "merge", "compare", "slurm", "methods"};
  if (argc < 2 || (argv[1][0] != '-' && std::find(subcommands.begin(), subcommands.end(), argv[1]) == subcommands.end())) {
    std::cerr << "error: " << (argc < 2 ? std::string("a subcommand is required") : "unknown subcommand '" + std::string(argv[1]) + "'")
              << "; expected one of: run, simulate, twin, calibrate, plot, render, cells, merge, compare, slurm, methods (mabdi-bench --help)\n";
    return 2;
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "error: " << e.what() << " (mabdi-bench " << (argc > 1 ? argv[1] : "") << " --help)\n";
    return 2;
  }
  done = false;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  reexecWithHugePageMalloc(argv);  // large blocks on 2 MiB pages (MABDI_HUGE_PAGES=0: not)
  binaryHash();  // now, before TBB or a plugin maps more (harness/sweep/cells.hpp)
#ifdef MABDI_WITH_PYTHON
  registerPythonMethods();  // "python": "FILE.py:Class" in suites; the interpreter starts on first use
#endif
  // glibc raises its mmap threshold whenever a large block is freed, after which big buffers (frame
  // images, meshes in the making) come from the heap, where the space they leave stays resident.
  // A fixed threshold (glibc's initial 128 KiB) keeps them mapped, so that a freed one goes back to
  // the system and the resident set that the reports log follows the memory in use (long_run:
  // MABDI's RSS beyond its map and index grew 8.3 MB per 1,000 frames with the moving threshold,
  // 3.8 MB with the fixed one).
  mallopt(M_MMAP_THRESHOLD, 128 * 1024);
  CLI::App app{"mabdi-bench: map size, memory, time and quality of MABDI, append-everything and a TSDF"};
  app.require_subcommand(1);
  app.set_version_flag("--version", [] { return versionText(); }, "Print the version, the commit and the libraries' versions");
  RunCommand run;
  CellsCommand cells;
  MergeCommand merge;
  CompareCommand compare;
  SlurmCommand slurm;
  SimulateCommand simulate_cmd;
  TwinCommand twin;
  CalibrateCommand calibrate_cmd;
  MethodsCommand methods;
  PlotCommand plot;
  RenderCommand render;
  run.add(app);
  cells.add(app);
  merge.add(app);
  compare.add(app);
  slurm.add(app);
  simulate_cmd.add(app);
  twin.add(app);
  calibrate_cmd.add(app);
  methods.add(app);
  plot.add(app);
  render.add(app);
  bool done = false;
  if (const int status = parseCommandLine(app, argc, argv, done); done) return status;
  try {
    if (*simulate_cmd.cmd) return simulate_cmd.exec();
    if (*twin.cmd) return twin.exec();
    if (*calibrate_cmd.cmd) return calibrate_cmd.exec();
    if (*plot.cmd) return plot.exec();
    if (*render.cmd) return render.exec();
    if (*merge.cmd) return merge.exec();
    if (*compare.cmd) return compare.exec();
    if (*methods.cmd) return methods.exec();
    if (*cells.cmd) return cells.exec();
    if (*slurm.cmd) return slurm.exec();
    return run.exec();
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 2;
  }
}
