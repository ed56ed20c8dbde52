#include "harness/sweep/cells.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/hash.hpp"
#include "harness/config/registry.hpp"
#include "harness/outputs/report.hpp"
#include "plugin/plugin_host.hpp"
#include "scene/scene.hpp"

namespace mabdi {
namespace fs = std::filesystem;

json cellConfig(const RunSpec& run, const MethodSpec& m) {
  const QualityParams& q = run.quality;
  json r = {{"name", run.name},
            {"base", run.base_name},
            {"rep", run.rep},
            {"scene", run.scene},
            {"dataset", run.dataset},
            {"format", run.format},
            {"camera", run.camera},
            {"frames", run.frames},
            {"first_frame", run.first_frame},
            {"stride", run.stride},
            {"noise", run.noise},
            {"seed", run.seed},
            {"quality",
             {{"enabled", q.enabled}, {"taus_m", q.taus_m}, {"every", q.every}, {"max_samples", q.max_samples},
              {"max_reference", q.max_reference}, {"seed", q.seed}}},
            {"stale_faces", {{"enabled", run.stale_faces}, {"distance_m", run.stale_distance_m}, {"max_samples", run.stale_max_samples}}},
            {"missing_surface",
             {{"enabled", run.missing_surface}, {"spacing_m", run.missing_spacing_m}, {"max_samples", run.missing_max_samples}}}};
  // Added only when set, so that the ids of cells that do not use them stay as they were.
  if (!q.sigmas.empty()) r["quality"]["sigmas"] = q.sigmas;
  if (q.depth_consistency) r["quality"]["depth_consistency"] = true;
  if (run.layers)
    r["layers"] = {{"every", run.layers_every}, {"stride_px", run.layers_stride_px}, {"window_m", run.layers_window_m}};
  if (!run.sensor_model.empty()) r["sensor_model"] = run.sensor_model;
  if (!run.pose_error.empty()) r["pose_error"] = run.pose_error;
  if (!run.dataset.empty() && !run.calibrate) r["calibrate"] = false;
  if (run.clock_offset_ms) r["clock_offset_ms"] = *run.clock_offset_ms;
  if (run.pose_noise.enabled())
    r["pose_noise"] = {{"model", run.pose_noise.model}, {"t_m", run.pose_noise.t_m}, {"rot_rad", run.pose_noise.rot_rad},
                       {"time_s", run.pose_noise.time_s}};
  if (run.pose_noise.clock_offset_s != 0) r["pose_noise"]["clock_offset_s"] = run.pose_noise.clock_offset_s;
  if (!run.structured_light.empty()) r["structured_light"] = run.structured_light;
  if (run.stale_distance_sigmas > 0) r["stale_faces"]["distance_sigmas"] = run.stale_distance_sigmas;
  if (!run.export_meshes) r["export_meshes"] = false;
  return {{"run", r}, {"label", m.label}, {"method", m.method}, {"params", m.params}};
}

namespace {

// Every string of a scene file that names a file beside it (meshes, a TUM trajectory).
void addNamedFiles(const json& j, const fs::path& dir, Hasher& h) {
  if (j.is_string()) {
    const std::string s = j.get<std::string>();
    if (s.empty() || s.size() > 4096) return;
    const fs::path p = fs::path(s).is_absolute() ? fs::path(s) : dir / s;
    if (pathExists(p) && !isDirectory(p)) {
      h.field(s);
      h.addFile(p.string());
    }
  } else if (j.is_structured()) {
    for (const auto& v : j) addNamedFiles(v, dir, h);
  }
}

void addScene(const std::string& name_or_path, Hasher& h) {
  std::string path = name_or_path;
  if (!pathExists(path)) path = (fs::path(sceneDir()) / (name_or_path + ".json")).string();
  h.field("scene").field(name_or_path);
  if (!h.addFile(path)) return;  // the run itself reports the missing scene
  try {
    addNamedFiles(readJsonFile(path), fs::path(path).parent_path(), h);
  } catch (const std::exception&) {
    // a malformed scene: its bytes are hashed; the run reports the error
  }
}

void addDataset(const RunSpec& run, Hasher& h) {
  const fs::path d(run.dataset);
  h.field("dataset").field(run.dataset);
  for (const char* f : {"depth.txt", "groundtruth.txt", "camera.json"})
    if (pathExists(d / f)) h.field(f).addFile((d / f).string());
  if (!run.camera.empty() && pathExists(run.camera)) h.field("camera").addFile(run.camera);
  // The depth images by name and size (their bytes would cost a read of the whole sequence).
  std::vector<std::pair<std::string, std::uintmax_t>> files;
  std::error_code ec;
  for (fs::directory_iterator it(d / "depth", ec), end; !ec && it != end; it.increment(ec)) {
    std::error_code ec2;
    const auto size = it->file_size(ec2);
    files.emplace_back(it->path().filename().string(), ec2 ? 0 : size);
  }
  std::sort(files.begin(), files.end());
  for (const auto& [name, size] : files) h.field(name).field(std::to_string(size));
}

}  // namespace

std::string inputsHash(const RunSpec& run) {
  Hasher h;
  if (!run.dataset.empty())
    addDataset(run, h);
  else
    addScene(run.scene, h);
  return h.hex();
}

std::string binaryHash() {
  static std::once_flag once;
  static std::string hash;
  std::call_once(once, [] {
    Hasher h;
    h.field(MABDI_GIT_SHA);
    h.addFile("/proc/self/exe");
    // The shared objects mapped into the process: the project's own by their bytes, the others
    // (OpenVDB, Embree, TBB, libc...) by path, size and modification time.
    std::ifstream maps("/proc/self/maps");
    std::set<std::string> paths;
    for (std::string line; std::getline(maps, line);) {
      const auto slash = line.find('/');
      if (slash != std::string::npos) paths.insert(line.substr(slash));
    }
    const std::vector<std::string> plugins = loadedPluginPaths();  // a cell's key hashes its own plugin only
    for (const auto& p : paths) {
      if (fs::path(p).extension() != ".so" && p.find(".so.") == std::string::npos) continue;
      if (std::find(plugins.begin(), plugins.end(), p) != plugins.end()) continue;
      h.field(p);
      if (fs::path(p).filename().string().rfind("libmabdi_", 0) == 0) {
        h.addFile(p);
        continue;
      }
      std::error_code ec;
      const auto size = fs::file_size(p, ec);
      const auto time = fs::last_write_time(p, ec);
      h.field(std::to_string(ec ? 0 : size)).field(std::to_string(ec ? 0 : time.time_since_epoch().count()));
    }
    hash = h.hex();
  });
  return hash;
}

std::vector<Cell> listCells(const SuiteSpec& suite) {
  std::vector<Cell> cells;
  // The inputs' hash once per scene or dataset: a grid's runs share them (thesis_grid: 9 runs, 3 scenes).
  std::map<std::string, std::string> inputs_of;
  for (std::size_t r = 0; r < suite.runs.size(); ++r) {
    const RunSpec& run = suite.runs[r];
    const std::string what = run.dataset.empty() ? "scene:" + run.scene : "dataset:" + run.dataset + "|" + run.camera;
    auto it = inputs_of.find(what);
    if (it == inputs_of.end()) it = inputs_of.emplace(what, inputsHash(run)).first;
    const std::string& inputs = it->second;
    for (std::size_t m = 0; m < run.methods.size(); ++m) {
      Cell c;
      c.run = r;
      c.method = m;
      c.config = cellConfig(run, run.methods[m]);
      const std::string dump = c.config.dump();
      c.id = Hasher().add(dump).hex(12);
      Hasher key;
      key.field(dump).field(inputs).field(binaryHash());
      // A plugin's method: the bytes of its file and its parameters completed from its schema.
      if (const PluginMethodInfo* p = findPluginMethod(run.methods[m].method))
        key.field("plugin").field(p->file_hash).field(completePluginParams(*p, run.methods[m].params, "").dump());
      // A provider's method (a Python class): the bytes of its file and its completed parameters.
      if (MethodProvider* p = providerOf(run.methods[m].method))
        key.field("provided").field(p->fileHash(run.methods[m].method))
            .field(p->completeParams(run.methods[m].method, run.methods[m].params, "").dump());
      c.key = key.hex();
      cells.push_back(c);
    }
  }
  return cells;
}

std::string cellPath(const std::string& out_dir, const std::string& id) { return (fs::path(out_dir) / "cells" / (id + ".json")).string(); }

bool finishedStatus(const std::string& status) { return status == "ok"; }

std::string cellStatus(const std::string& out_dir, const Cell& c) {
  const std::string path = cellPath(out_dir, c.id);
  if (!pathExists(path)) return "";
  try {
    const json j = readJsonFile(path);
    return j.value("key", "") == c.key ? j.value("status", "") : "";
  } catch (const std::exception&) {
    return "";
  }
}

CellState cellState(const std::string& out_dir, const Cell& c) {
  const std::string path = cellPath(out_dir, c.id);
  if (!pathExists(path)) return CellState::kMissing;
  try {
    const json j = readJsonFile(path);
    if (j.value("key", "") != c.key) return CellState::kStale;
    return finishedStatus(j.value("status", "")) ? CellState::kFinished : CellState::kUnfinished;
  } catch (const std::exception&) {
    return CellState::kMissing;  // unreadable: run it again
  }
}

namespace {
// What names a cell: in its result file and in the manifest alike.
json cellNames(const Cell& c, const RunSpec& run) {
  const MethodSpec& m = run.methods[c.method];
  return {{"id", c.id},
          {"key", c.key},
          {"run", run.name},
          {"run_base", run.base_name},
          {"rep", run.rep},
          {"run_swept", run.swept},
          {"label", m.label},
          {"label_base", m.base_label.empty() ? m.label : m.base_label},
          {"swept", m.swept},
          {"config", c.config}};
}

json cellHeader(const Cell& c, const RunSpec& run, const std::string& status, const json& error) {
  json h = cellNames(c, run);
  h["schema"] = kCellSchema;
  h["status"] = status;
  h["error"] = error;
  return h;
}
}  // namespace

void writeCellResult(const std::string& out_dir, const Cell& c, const RunSpec& run, const json& pass_report) {
  const std::string& label = run.methods[c.method].label;
  const json& mj = pass_report.at("methods").at(label);
  json cell = cellHeader(c, run, mj.value("status", "failed"), mj.value("error", json(nullptr)));
  json run_part = pass_report;
  run_part.erase("methods");
  cell["report"] = run_part;
  cell["method"] = mj;
  fs::create_directories(fs::path(out_dir) / "cells");
  writeJsonFileAtomic(cellPath(out_dir, c.id), cell, -1);
}

void writeFailedCell(const std::string& out_dir, const Cell& c, const RunSpec& run, const std::string& status,
                     const std::string& error) {
  json cell = cellHeader(c, run, status, error);
  cell["report"] = nullptr;
  cell["method"] = nullptr;
  std::error_code ec;
  fs::create_directories(fs::path(out_dir) / "cells", ec);
  writeJsonFileAtomic(cellPath(out_dir, c.id), cell, -1);
}

void writeManifest(const std::string& out_dir, const SuiteSpec& suite, const std::vector<Cell>& cells) {
  json list = json::array();
  for (const auto& c : cells) list.push_back(cellNames(c, suite.runs[c.run]));
  fs::create_directories(out_dir);
  // Shards and Slurm tasks write it at the same moment, with the same content: each through a
  // temporary of its own (the process id in its name), renamed into place.
  const std::string own = (fs::path(out_dir) / ("cells." + std::to_string(getpid()) + ".tmp.json")).string();
  writeJsonFileAtomic(own, {{"schema", kManifestSchema}, {"suite", suite.name}, {"cells", list}});
  renameIntoPlace(own, (fs::path(out_dir) / "cells.json").string());
}

std::string cellLockPath(const std::string& out_dir, const std::string& id) {
  return (fs::path(out_dir) / "cells" / ".locks" / (id + ".lock")).string();
}

std::unique_ptr<CellLock> CellLock::tryAcquire(const std::string& out_dir, const std::string& id) {
  const std::string path = cellLockPath(out_dir, id);
  for (int attempt = 0; attempt < 100; ++attempt) {
    std::error_code ec;
    fs::create_directories(fs::path(path).parent_path(), ec);
    const int fd = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0 && errno == ENOENT) continue;  // the folder was removed by a holder letting go: again
    if (fd < 0) throw IoError(path + ": cannot create the cell's lock file (" + std::strerror(errno) + ")");
    if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
      const int e = errno;
      close(fd);
      if (e == EWOULDBLOCK || e == EINTR) return nullptr;
      throw IoError(path + ": cannot lock the cell (" + std::strerror(e) + ")");
    }
    // The holder before us removes the file as it lets go: a lock on a removed file locks nothing.
    struct stat held{}, now{};
    if (fstat(fd, &held) == 0 && stat(path.c_str(), &now) == 0 && held.st_ino == now.st_ino && held.st_dev == now.st_dev)
      return std::unique_ptr<CellLock>(new CellLock(fd, path));
    close(fd);
  }
  return nullptr;
}

CellLock::~CellLock() {
  unlink(path_.c_str());  // while still held: a waiter then finds the file gone and tries again
  close(fd_);
  rmdir(fs::path(path_).parent_path().c_str());  // the last one out removes the folder (else: not empty)
}

Shard parseShard(const std::string& text) {
  Shard s;
  const auto slash = text.find('/');
  auto bad = [&] { throw ConfigError("--shard", "--shard", "\"" + text + "\"", "I/N with 0 <= I < N, e.g. 0/4 (every 4th cell from the first)"); };
  if (slash == std::string::npos) bad();
  try {
    std::size_t a = 0, b = 0;
    s.index = std::stoi(text.substr(0, slash), &a);
    s.count = std::stoi(text.substr(slash + 1), &b);
    if (a != slash || b != text.size() - slash - 1) bad();
  } catch (const ConfigError&) {
    throw;
  } catch (const std::exception&) {
    bad();
  }
  if (s.count < 1 || s.index < 0 || s.index >= s.count) bad();
  return s;
}

std::string formatCellList(const std::vector<Cell>& cells, const SuiteSpec& suite, const std::string& out_dir) {
  std::ostringstream out;
  for (std::size_t i = 0; i < cells.size(); ++i) {
    const Cell& c = cells[i];
    out << i << "  " << c.id << "  " << suite.runs[c.run].name << "  " << suite.runs[c.run].methods[c.method].label;
    if (!out_dir.empty()) {
      static const char* kNames[] = {"missing", "finished", "stale", "unfinished"};
      out << "  " << kNames[static_cast<int>(cellState(out_dir, c))];
    }
    out << "\n";
  }
  return out.str();
}

}  // namespace mabdi
