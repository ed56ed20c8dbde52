#pragma once
// `mabdi-bench merge DIR... [--out OUT]`: the cells (harness/sweep/cells.hpp) of one or more result
// folders become
//   - OUT/<run>/report.json per run, as a single pass writes it ("mabdi-bench.report/1"), with a
//     stub per failed or missing cell;
//   - OUT/summary.json, as before, plus the cell counts;
//   - OUT/results.csv: one tidy row per cell (a repetition is a cell), a column per parameter, the
//     figures and the context;
//   - the plots of every run (tools/plot_report.py), the Pareto plots of the sweep
//     (tools/plot_sweep.py: map MB and frame ms against F-score) and OUT/index.html
//     (tools/report_html.py: one self-contained page).
#include <string>
#include <vector>

#include "core/json_util.hpp"

namespace mabdi {

struct MergeOptions {
  bool plots = true;               // plots, Pareto plots and index.html
  bool print_table = true;
  int threads = 0;                 // for the summary's context
  int interrupted_by_signal = 0;   // noted in summary.json
};

/// The cells of the folders, by id: a finished one wins over an unfinished one, and the first
/// folder's over a later's. Each entry is the cell file's JSON plus "dir" (the folder it came
/// from). Cells named by a folder's manifest (cells.json) that have no file are "missing".
std::vector<json> collectCells(const std::vector<std::string>& dirs);

/// One report per run from the cells of that run (in the order given).
json reportFromCells(const std::vector<json>& run_cells, int threads);

/// The tidy table: a header line and one row per cell (RFC 4180 quoting).
std::string resultsCsv(const std::vector<json>& cells);

/// Writes everything above into `out_dir`; returns 0 when every cell is ok, 1 otherwise
/// (a failed, interrupted, missing or over-budget cell).
int mergeResults(const std::vector<std::string>& dirs, const std::string& out_dir, const MergeOptions& opt);

}  // namespace mabdi
