#pragma once
// Child processes without a shell: an argument vector goes to posix_spawnp as it is, so no byte of
// a path (quotes, ';', '$()', spaces) is ever interpreted.
#include <string>
#include <vector>

namespace mabdi {

struct ProcessResult {
  int exit_code = -1;       // the child's exit status; 128 + N when killed by signal N; -1 if it never ran
  std::string stderr_text;  // everything the child wrote to stderr
  std::string error;        // why it could not be started (empty otherwise)
};

/// Runs argv[0] (looked up on PATH when it has no '/') with argv, waits for it. stdout is passed
/// through, or discarded with `quiet_stdout`, or written to `stdout_file` when one is named;
/// stderr is captured.
ProcessResult runProcess(const std::vector<std::string>& argv, bool quiet_stdout, const std::string& stdout_file = "");

/// A child watched while it runs (an isolated cell): its stderr kept (the last 8 KiB), the lines it
/// writes to its fd 3 (progress) read as they come, a time limit, and a stop request forwarded.
struct WatchOptions {
  double timeout_s = 0;                  // > 0: SIGKILL to its process group when it has run this long
  std::vector<std::string> extra_env;    // NAME=VALUE added to this process's environment
  bool quiet_stdout = true;              // its stdout to /dev/null (else passed through)
  /// Polled about every 100 ms: true asks the child to stop (SIGTERM, then SIGKILL 10 s later).
  bool (*stop_requested)() = nullptr;
};
struct WatchedResult {
  int pid = -1;
  int exit_code = -1;        // its exit status when it exited
  int term_signal = 0;       // the signal that ended it (0: it exited)
  bool timed_out = false;    // killed for the time limit
  bool stopped = false;      // asked to stop (stop_requested)
  double wall_s = 0;
  std::string last_progress; // the last complete line it wrote to fd 3 ("" if none)
  std::string stderr_tail;
  std::string error;         // why it could not be started (empty otherwise)
};
/// Runs argv in a process group of its own with a pipe as its fd 3, and waits for it.
WatchedResult runWatched(const std::vector<std::string>& argv, const WatchOptions& opt);
/// "SIGSEGV", "SIGABRT", ... ("signal N" for one without a name here).
std::string signalName(int sig);

/// Large heap blocks on transparent huge pages. glibc's malloc asks the kernel for them (madvise)
/// only under the tunable `glibc.malloc.hugetlb=1`, and tunables are read when a process starts:
/// so this re-executes the program (/proc/self/exe, the same argv) once with the tunable added to
/// GLIBC_TUNABLES. It returns without exec when MABDI_HUGE_PAGES=0, when GLIBC_TUNABLES already
/// sets glibc.malloc.hugetlb (to anything), or when the exec fails (the run goes on as it is).
/// Why: a big map grows by page faults, one per 4 KiB page, and on a virtual machine each costs
/// microseconds (the thesis suite's wall time fell from 90 to 58 s with 2 MiB pages).
void reexecWithHugePageMalloc(char** argv);

/// Whether this process's malloc puts large blocks on huge pages: "on" (the tunable is 1 or 2),
/// "off". The kernel's own mode (/sys/kernel/mm/transparent_hugepage/enabled) is reported apart.
std::string hugePageMallocState();

namespace detail {
/// GLIBC_TUNABLES with glibc.malloc.hugetlb=1 added, or "" when `tunables` already sets it.
std::string withHugePageTunable(const std::string& tunables);
}  // namespace detail

}  // namespace mabdi
