#pragma once
// Isolated cells: a cell run in a child process of its own (`mabdi-bench run ... --cell ID`), so
// that a crash, an abort or a hang of its method (a plugin's, most often) fails that cell only.
// The child reports the frame it has reached on its fd 3; the parent holds the cell's lock, kills
// the child's process group at the cell's time limit, writes the failed result the child could
// not write (naming the signal or the limit and the frame), and removes the child's temporaries.
#include <string>

#include "harness/sweep/cells.hpp"
#include "harness/run/runner.hpp"
#include "harness/config/suite.hpp"

namespace mabdi {

/// The environment variable that makes `mabdi-bench run` an isolated cell's child: the fd its
/// progress goes to ("3"). Its parent holds the cell's lock.
constexpr const char* kCellChildEnv = "MABDI_CELL_PROGRESS_FD";

/// Whether this cell runs in a child: --isolate, --cell-timeout, or a plugin's method (unless
/// --no-isolate).
bool isolatedCell(const RunSpec& run, const Cell& c, const RunOptions& opt);

/// Runs the cell in a child and leaves its result in DIR/cells/<id>.json: the child's own, or a
/// failed one when the child died without one. Returns the cell's status.
std::string runIsolatedCell(const Cell& c, const RunSpec& run, const RunOptions& opt, int index, int count);

namespace detail {
/// "in frame 3 (frames 0-2 integrated)" from the child's last progress line ("" or a frame index).
std::string frameReached(const std::string& last_progress);
/// Removes the files under DIR that a process `pid` left as temporaries ("*.<pid>.tmp*"): in DIR,
/// DIR/cells and the run's folder. Returns how many.
int removeTemporariesOf(const std::string& out_dir, const std::string& run_name, int pid);
}  // namespace detail

}  // namespace mabdi
