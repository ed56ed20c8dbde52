#pragma once
// `mabdi-bench slurm SUITE --out DIR`: the suite's cells that are not finished go to Slurm as one
// job array, one cell per task (`mabdi-bench run ... --cell ID`), and a merge job that depends on
// the array (afterany) merges DIR. Written under DIR/slurm/: tasks.txt (the cells' ids, one per
// task), array.sbatch, merge.sbatch and, once submitted, jobs.json. A failed task leaves a failed
// or missing cell that the merge shows; a second `slurm` submits only the cells still not finished.
#include <string>
#include <vector>

#include "harness/config/suite.hpp"

namespace mabdi {

struct SlurmOptions {
  std::string out_dir;
  std::string partition;     // empty: the cluster's default
  int max_parallel = 0;      // --array=0-N%K; 0: no limit
  std::string time = "02:00:00";
  int cpus_per_task = 0;     // --cpus-per-task; 0: Slurm's default. Each task runs with as many
                             // threads as it was given CPUs.
  bool force = false;        // submit finished cells too
  bool dry_run = false;      // write and print, never submit (also when sbatch is not on PATH)
};

/// `run_args`: the arguments of `mabdi-bench run` that give the same suite (the suite, its
/// overrides), without --out. Returns the exit code.
int slurmSubmit(const SuiteSpec& suite, const std::vector<std::string>& run_args, const SlurmOptions& opt);

namespace detail {
/// A POSIX shell word that stands for `s` byte for byte (single quotes).
std::string shellQuote(const std::string& s);
/// The array script for `tasks` cells.
std::string arrayScript(const std::string& binary, const std::vector<std::string>& run_args, const SlurmOptions& opt, std::size_t tasks);
std::string mergeScript(const std::string& binary, const SlurmOptions& opt);
}  // namespace detail

}  // namespace mabdi
