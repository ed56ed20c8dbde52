#include "harness/outputs/plots.hpp"

#include <cstdlib>
#include <filesystem>
#include <iostream>

#include "core/process.hpp"

namespace mabdi {
namespace fs = std::filesystem;

bool drawPlots(const std::string& dir, bool quiet) { return runPythonTool("plot_report.py", dir, quiet); }

bool runPythonTool(const std::string& tool, const std::string& dir, bool quiet) {
  std::string script = std::string(MABDI_TOOLS_DIR) + "/" + tool;
  if (const char* env = std::getenv("MABDI_TOOLS_DIR")) script = std::string(env) + "/" + tool;
  const std::string python = fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  // An argument vector, never a shell: the folder's name reaches the plotter byte for byte.
  const ProcessResult pr = runProcess({python, script, dir}, quiet);
  if (pr.exit_code == 0) return true;
  std::string why = !pr.error.empty() ? pr.error : "exit status " + std::to_string(pr.exit_code);
  if (pr.stderr_text.find("No module named") != std::string::npos && pr.stderr_text.find("matplotlib") != std::string::npos)
    why += "; python3-matplotlib is missing (apt-get install python3-matplotlib)";
  std::cerr << (quiet ? "warning: plots not drawn for " : "plotting failed for ") << dir << " (" << script << ": " << why << ")\n";
  if (!pr.stderr_text.empty()) std::cerr << pr.stderr_text << (pr.stderr_text.back() == '\n' ? "" : "\n");
  return false;
}

}  // namespace mabdi
