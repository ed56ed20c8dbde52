#pragma once
// Cells: one method variant of one expanded run (harness/config/suite.hpp), the unit that a sweep caches,
// shards, sends to Slurm, merges and compares.
//   - id: 12 hex digits of the hash of the cell's configuration (cellConfig): stable across
//     versions, so that two result folders' cells match by configuration.
//   - key: the hash of the configuration, the content of the inputs (the scene file and the mesh and
//     trajectory files it names, or the dataset's file list and index files) and the binary.
// A cell's result is DIR/cells/<id>.json ("mabdi-bench.cell/1"): the key, the configuration, the
// run-level part of the report of the pass that ran it, and the method's part. A rerun skips every
// cell whose file holds the same key and status ok.
#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include "core/json_util.hpp"
#include "harness/config/suite.hpp"

namespace mabdi {

constexpr const char* kCellSchema = "mabdi-bench.cell/1";
constexpr const char* kManifestSchema = "mabdi-bench.cells/1";

struct Cell {
  std::size_t run = 0;     // index into SuiteSpec::runs
  std::size_t method = 0;  // index into that run's methods
  std::string id;
  std::string key;
  json config;
};

/// What a cell's id hashes: the run's fields that change its frames and figures (not its pictures)
/// and the method's label, registry name and parameters as the suite gives them.
json cellConfig(const RunSpec& run, const MethodSpec& m);
/// Every cell of the suite, runs in order and methods in order within a run, with ids and keys.
std::vector<Cell> listCells(const SuiteSpec& suite);
/// The hash of the files a run reads (see above), as hex.
std::string inputsHash(const RunSpec& run);
/// The hash of this executable and the project's shared libraries (their bytes), and of the
/// other shared objects it maps (path, size, time), as hex (computed once).
/// Which shared objects a process maps changes as it runs (TBB loads its allocator when its
/// scheduler starts, a plugin its own): main() calls it first thing, so that every process of one
/// binary (a run, its isolated cells, Slurm's tasks with their --threads) hashes the same set.
std::string binaryHash();

std::string cellPath(const std::string& out_dir, const std::string& id);

enum class CellState { kMissing, kFinished, kStale, kUnfinished };
/// kFinished: DIR/cells/<id>.json parses, holds `key` and status ok; kStale: another key;
/// kUnfinished: failed, over budget or interrupted; kMissing: no (readable) file.
CellState cellState(const std::string& out_dir, const Cell& c);
bool finishedStatus(const std::string& status);
/// The status in DIR/cells/<id>.json when it holds this cell's key, else "".
std::string cellStatus(const std::string& out_dir, const Cell& c);

/// Writes DIR/cells/<id>.json atomically from the report of the pass that ran it.
void writeCellResult(const std::string& out_dir, const Cell& c, const RunSpec& run, const json& pass_report);
/// A failed cell (its pass threw before it had a report).
void writeFailedCell(const std::string& out_dir, const Cell& c, const RunSpec& run, const std::string& status,
                     const std::string& error);
/// The manifest DIR/cells.json: every cell of the suite (id, key, run, label, config), so that
/// `merge` knows which are missing.
void writeManifest(const std::string& out_dir, const SuiteSpec& suite, const std::vector<Cell>& cells);

/// One cell, one writer: an exclusive lock (flock) on DIR/cells/.locks/<id>.lock, held while this process
/// runs the cell. Two processes asked for one cell at once (two `--cell` runs, a Slurm task
/// resubmitted while the first still runs) never run it together: the second waits for the lock
/// and then finds the cell finished. The file is removed when the lock is released (and a process
/// that locked a removed file tries again), so no lock file stays behind (but after a SIGKILL: the
/// kernel lets the lock go, the empty file stays, and the next holder removes it).
class CellLock {
 public:
  /// The lock, or nullptr when another process holds it. IoError when it cannot be created.
  static std::unique_ptr<CellLock> tryAcquire(const std::string& out_dir, const std::string& id);
  ~CellLock();
  CellLock(const CellLock&) = delete;
  CellLock& operator=(const CellLock&) = delete;
  const std::string& path() const { return path_; }

 private:
  CellLock(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}
  int fd_;
  std::string path_;
};
std::string cellLockPath(const std::string& out_dir, const std::string& id);

/// `--shard I/N`: 0 <= I < N. Throws ConfigError for another form.
struct Shard {
  int index = 0;
  int count = 1;
  bool selects(std::size_t cell_index) const { return static_cast<int>(cell_index % static_cast<std::size_t>(count)) == index; }
};
Shard parseShard(const std::string& text);

/// One line per cell for `mabdi-bench cells`: "<id>  <run>  <label>  <state>".
std::string formatCellList(const std::vector<Cell>& cells, const SuiteSpec& suite, const std::string& out_dir);

}  // namespace mabdi
