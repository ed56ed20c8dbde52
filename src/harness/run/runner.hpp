#pragma once
// The run loop: every frame rendered (or read) once, every method integrates that same frame;
// per-frame counts, memory and times; reports, meshes and plots written atomically.
#include <cstddef>
#include <string>
#include <vector>

#include "core/json_util.hpp"
#include "harness/sweep/cells.hpp"
#include "harness/config/suite.hpp"

namespace mabdi {

struct RunOptions {
  std::string out_dir;             // DIR; each run writes DIR/<run>/
  int threads = 0;                 // 0: all cores
  std::size_t max_map_bytes = 0;   // per method; 0: a quarter of physical memory
  bool progress = false;           // progress line on stderr
  bool plots = true;
  bool write_report = true;        // runOne: DIR/<run>/report.json and its plots (runSuite merges instead)
  // Cells (harness/sweep/cells.hpp): which to run, and whether finished ones run again.
  Shard shard;                     // --shard I/N: every N-th cell from the I-th
  std::vector<std::string> cells;  // --cell ID (repeatable): only these
  bool force = false;              // --force: run finished cells again
  // Isolation (harness/run/isolate.hpp): cells in child processes of their own.
  bool isolate = false;            // --isolate: every cell
  bool no_isolate = false;         // --no-isolate: none, not even plugin methods' cells
  double cell_timeout_s = 0;       // --cell-timeout: an isolated cell's time limit (0: none); implies --isolate
  std::vector<std::string> child_args;  // the `run` arguments that give this suite, for the children
  int progress_fd = -1;            // an isolated cell's child: the frame it reaches, one line each, here
  bool cell_locks = true;          // false in an isolated cell's child: its parent holds the lock
};

/// Runs one run; returns its report (also written to DIR/<run>/report.json). Never throws for a
/// method's failure (marked "failed" / "budget"); throws if the run's frame source is bad.
json runOne(const RunSpec& run, const RunOptions& opt, int run_index, int run_count);

/// Runs the suite's cells that are not finished with the same key (all of them with `force`), the
/// selected ones only (shard, cell ids): the cells of one run that are due run together in one pass
/// over its frames, and each writes DIR/cells/<id>.json. A failed run never stops the others. Then,
/// unless only a shard or some cells were asked for, merges DIR (harness/sweep/merge.hpp: the reports,
/// summary.json, results.csv, plots, index.html) and prints the table. Returns the process exit
/// code: non-zero if a selected cell is not finished.
int runSuite(const SuiteSpec& suite, const RunOptions& opt);

}  // namespace mabdi
