#pragma once
// The run loop: every frame rendered (or read) once, every method integrates that same frame;
// per-frame counts, memory and times; reports, meshes and plots written atomically.
#include <cstddef>
#include <string>

#include "core/json_util.hpp"
#include "harness/suite.hpp"

namespace mabdi {

struct RunOptions {
  std::string out_dir;             // DIR; each run writes DIR/<run>/
  int threads = 0;                 // 0: all cores
  std::size_t max_map_bytes = 0;   // per method; 0: a quarter of physical memory
  bool progress = false;           // progress line on stderr
  bool plots = true;
};

/// Runs one run; returns its report (also written to DIR/<run>/report.json). Never throws for a
/// method's failure (marked "failed" / "budget"); throws if the run's frame source is bad.
json runOne(const RunSpec& run, const RunOptions& opt, int run_index, int run_count);

/// Runs every run of the suite; a failed run never stops the others. Writes DIR/summary.json,
/// prints the table, returns the process exit code (non-zero if anything failed).
int runSuite(const SuiteSpec& suite, const RunOptions& opt);

/// Draws the plots of every report under `dir` (a run folder or a suite folder).
bool drawPlots(const std::string& dir, bool quiet = false);

}  // namespace mabdi
