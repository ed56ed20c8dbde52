#pragma once
// The plots and pages that Debian's python3 draws from the reports (tools/*.py).
#include <string>

namespace mabdi {

/// Draws the plots of every report under `dir` (a run folder or a suite folder).
bool drawPlots(const std::string& dir, bool quiet = false);
/// Runs tools/<tool> DIR with Debian's python3 (an argument vector, never a shell); false, with
/// the reason on stderr, when it fails.
bool runPythonTool(const std::string& tool, const std::string& dir, bool quiet = false);

}  // namespace mabdi
