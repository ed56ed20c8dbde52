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

}  // namespace mabdi
