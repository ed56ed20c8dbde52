#pragma once
// Report schema "mabdi-bench.report/1" (documented in results/README.md), summaries and the
// terminal table.
#include <string>
#include <vector>

#include "core/json_util.hpp"

namespace mabdi {

constexpr const char* kReportSchema = "mabdi-bench.report/1";
constexpr const char* kSummarySchema = "mabdi-bench.summary/1";

/// Linear-interpolated percentile (q in [0, 1]) of unsorted values; 0 for none.
double percentile(std::vector<double> v, double q);
json reportContext(int threads);
/// The final figures of one report: {"name", "status", "methods": {label: summary + status}}.
json summarizeReport(const json& report);
/// Fixed-width table of a summary.json: final faces, map MB, median and p95 ms per method and run.
std::string formatTable(const json& summary);
/// One line per method of a finished run (its summary as summarizeReport gives it): run i of n,
/// run and method, status, faces, F-score at the first tau, and the run's wall time. Printed where
/// there is no terminal for the live progress line (a pipe, a Slurm log).
std::string formatRunLines(const json& run_summary, int i, int n);
/// Checks a report against the schema; returns an empty string or what is wrong.
std::string validateReport(const json& report);

}  // namespace mabdi
