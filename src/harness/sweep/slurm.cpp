#include "harness/sweep/slurm.hpp"

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/process.hpp"
#include "harness/sweep/cells.hpp"

namespace mabdi {
namespace fs = std::filesystem;

namespace detail {

std::string shellQuote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

std::string arrayScript(const std::string& binary, const std::vector<std::string>& run_args, const SlurmOptions& opt, std::size_t tasks) {
  std::ostringstream s;
  s << "#!/bin/bash\n"
    << "# mabdi-bench: one cell of the suite per array task (" << tasks << " tasks); the cell ids are in tasks.txt beside this file.\n"
    << "set -eu\n"
    << "id=$(sed -n \"$((SLURM_ARRAY_TASK_ID + 1))p\" " << shellQuote((fs::path(opt.out_dir) / "slurm").string()) << "/\"$MABDI_SUBMISSION\"/tasks.txt)\n"
    << "[ -n \"$id\" ] || { echo \"no cell for array task $SLURM_ARRAY_TASK_ID\" >&2; exit 2; }\n"
    << "# As many threads as the task was given CPUs (task/none would not stop it using more).\n"
    << "threads=${SLURM_CPUS_PER_TASK:-${SLURM_JOB_CPUS_PER_NODE:-0}}\n"
    << "threads=${threads%%[!0-9]*}\n"
    << "if [ \"${threads:-0}\" -ge 1 ]; then set -- --threads \"$threads\"; else set --; fi\n"
    << "exec " << shellQuote(binary) << " run";
  for (const auto& a : run_args) s << " " << shellQuote(a);
  s << " --out " << shellQuote(opt.out_dir) << " --cell \"$id\" \"$@\"\n";
  return s.str();
}

std::string mergeScript(const std::string& binary, const SlurmOptions& opt) {
  return "#!/bin/bash\n# mabdi-bench: merge the cells once the array has ended (afterany).\nset -eu\nexec " + shellQuote(binary) + " merge " +
         shellQuote(opt.out_dir) + "\n";
}

}  // namespace detail

namespace {

std::string onPath(const std::string& name) {
  const char* path = std::getenv("PATH");
  std::stringstream ss(path ? path : "");
  std::string dir;
  while (std::getline(ss, dir, ':')) {
    if (dir.empty()) continue;
    const fs::path p = fs::path(dir) / name;
    if (access(p.c_str(), X_OK) == 0 && !isDirectory(p)) return p.string();
  }
  return "";
}

std::string quoted(const std::vector<std::string>& argv) {
  std::string s;
  for (const auto& a : argv) s += (s.empty() ? "" : " ") + detail::shellQuote(a);
  return s;
}

// sbatch --parsable prints "<job id>[;<cluster>]".
std::string submit(const std::vector<std::string>& argv, const fs::path& sub_dir, const std::string& what) {
  const std::string out_file = (sub_dir / (what + ".sbatch.out")).string();
  const ProcessResult pr = runProcess(argv, false, out_file);
  std::ifstream in(out_file);
  std::string line;
  std::getline(in, line);
  const std::string id = line.substr(0, line.find(';'));
  if (pr.exit_code != 0 || id.empty() || id.find_first_not_of("0123456789") != std::string::npos)
    throw IoError("sbatch (" + what + ") failed: " + (pr.error.empty() ? "exit status " + std::to_string(pr.exit_code) : pr.error) +
                  (pr.stderr_text.empty() ? "" : ": " + pr.stderr_text) + "; command: " + quoted(argv));
  return id;
}

}  // namespace

int slurmSubmit(const SuiteSpec& suite, const std::vector<std::string>& run_args, const SlurmOptions& opt_in) {
  SlurmOptions opt = opt_in;
  opt.out_dir = fs::absolute(opt.out_dir).lexically_normal().string();
  if (!opt.time.empty() && opt.time.find_first_not_of("0123456789:-") != std::string::npos)
    throw ConfigError("--time", "--time", "\"" + opt.time + "\"", "a Slurm time limit such as 30, 01:30:00 or 1-00:00:00");
  const std::vector<Cell> cells = listCells(suite);
  writeManifest(opt.out_dir, suite, cells);
  std::vector<std::string> due;
  for (const auto& c : cells)
    if (opt.force || cellState(opt.out_dir, c) != CellState::kFinished) due.push_back(c.id);
  // A folder per submission: the tasks of an earlier array still read their own list.
  const fs::path slurm_dir = fs::path(opt.out_dir) / "slurm";
  int n = 1;
  while (pathExists(slurm_dir / ("sub-" + std::to_string(n)))) ++n;
  const std::string sub_name = "sub-" + std::to_string(n);
  const fs::path sub = slurm_dir / sub_name;
  fs::create_directories(sub / "logs");
  const std::string binary = fs::read_symlink("/proc/self/exe").string();
  writeFileAtomic((sub / "tasks.txt").string(), [&](std::ostream& o) {
    for (const auto& id : due) o << id << "\n";
  });
  writeFileAtomic((sub / "array.sbatch").string(), [&](std::ostream& o) { o << detail::arrayScript(binary, run_args, opt, due.size()); });
  writeFileAtomic((sub / "merge.sbatch").string(), [&](std::ostream& o) { o << detail::mergeScript(binary, opt); });
  std::cout << "slurm: " << cells.size() << " cells, " << due.size() << " to run, " << cells.size() - due.size()
            << " skipped (finished with the same key" << (cells.size() > due.size() ? "; --force submits them too" : "") << ")\n"
            << "slurm: wrote " << sub.string() << "/{tasks.txt,array.sbatch,merge.sbatch}\n";

  std::vector<std::string> common;
  if (!opt.partition.empty()) common.push_back("--partition=" + opt.partition);
  if (!opt.time.empty()) common.push_back("--time=" + opt.time);
  common.push_back("--export=ALL,MABDI_SUBMISSION=" + sub_name);
  std::vector<std::string> array_cmd = {"sbatch", "--parsable", "--job-name=mabdi-cells"};
  if (!due.empty())
    array_cmd.push_back("--array=0-" + std::to_string(due.size() - 1) + (opt.max_parallel > 0 ? "%" + std::to_string(opt.max_parallel) : ""));
  if (opt.cpus_per_task > 0) array_cmd.push_back("--cpus-per-task=" + std::to_string(opt.cpus_per_task));
  array_cmd.insert(array_cmd.end(), common.begin(), common.end());
  array_cmd.push_back("--output=" + (sub / "logs" / "cell_%A_%a.log").string());
  array_cmd.push_back((sub / "array.sbatch").string());
  std::vector<std::string> merge_cmd = {"sbatch", "--parsable", "--job-name=mabdi-merge"};
  merge_cmd.insert(merge_cmd.end(), common.begin(), common.end());
  merge_cmd.push_back("--output=" + (sub / "logs" / "merge_%j.log").string());

  const std::string sbatch = onPath("sbatch");
  if (opt.dry_run || sbatch.empty()) {
    std::cout << (sbatch.empty() ? "slurm: sbatch is not on the PATH; " : "slurm: --dry-run; ") << "would submit:\n";
    if (!due.empty()) std::cout << "  " << quoted(array_cmd) << "\n";
    if (!due.empty()) merge_cmd.push_back("--dependency=afterany:<array job id>");
    merge_cmd.push_back((sub / "merge.sbatch").string());
    std::cout << "  " << quoted(merge_cmd) << "\n";
    return 0;
  }
  json jobs = {{"submission", sub_name}, {"cells", due.size()}};
  if (!due.empty()) {
    const std::string array_id = submit(array_cmd, sub, "array");
    jobs["array_job"] = array_id;
    merge_cmd.push_back("--dependency=afterany:" + array_id);
    std::cout << "slurm: submitted array job " << array_id << " (" << due.size() << " tasks"
              << (opt.max_parallel > 0 ? ", at most " + std::to_string(opt.max_parallel) + " at once" : "") << ")\n";
  }
  merge_cmd.push_back((sub / "merge.sbatch").string());
  const std::string merge_id = submit(merge_cmd, sub, "merge");
  jobs["merge_job"] = merge_id;
  writeJsonFileAtomic((sub / "jobs.json").string(), jobs);
  std::cout << "slurm: submitted merge job " << merge_id << (due.empty() ? "" : " (after the array)") << "; results: " << opt.out_dir << "\n";
  return 0;
}

}  // namespace mabdi
