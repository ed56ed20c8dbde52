#pragma once
// `mabdi-bench compare A B`: two result folders, cell by cell (as Google Benchmark's compare.py
// does for benchmarks). Cells match by configuration: the run's name without its repetition and
// the method's label, and within those by seed. Per figure it prints old, new and the relative
// change:
//   - counts (faces, vertices, voxels, frames done) are compared exactly, seed by seed;
//   - timings (frame median ms, method s) are compared over the repetitions with a two-sided
//     Mann-Whitney U test (exact without ties, normal approximation with tie correction
//     otherwise), significant below alpha; with too few repetitions for any p below alpha it says
//     so rather than guess;
//   - map MB and quality (F-score, accuracy) as information.
// Exit status 1 when a count differs or a timing is significantly slower by more than the
// threshold; 0 otherwise. A folder holds cells (DIR/cells/*.json) or, from versions before cells,
// run reports (DIR/**/report.json, three levels deep at most).
#include <iosfwd>
#include <string>
#include <vector>

#include "core/json_util.hpp"

namespace mabdi {

struct CompareOptions {
  double alpha = 0.05;      // significance level of the U test
  double threshold = 0.05;  // a relative slow-down that counts as a regression (0.05: 5%)
};

struct UTest {
  double u = 0;        // U of the first sample (pairs a > b, ties a half)
  double p = 1;        // two-sided
  bool exact = true;   // exact distribution (no ties) or normal approximation
  double min_p = 1;    // the smallest two-sided p these sample sizes allow (exact)
};
/// Two-sided Mann-Whitney U test of a against b.
UTest mannWhitneyU(const std::vector<double>& a, const std::vector<double>& b);

int compareResults(const std::string& dir_a, const std::string& dir_b, const CompareOptions& opt, std::ostream& out);

namespace detail {
/// The run name without its repetition ("bunnies+noise=kinect,rep=2" -> "bunnies+noise=kinect").
std::string withoutRep(const std::string& run_name);
/// One entry per method of a run: {"group", "run", "label", "seed", "status", "summary"}.
std::vector<json> compareEntries(const std::string& dir);
}  // namespace detail

}  // namespace mabdi
