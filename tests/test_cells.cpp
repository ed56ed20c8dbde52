// Cells, sweeps, merge, compare and the Slurm scripts (harness/sweep/cells.hpp, merge.hpp, compare.hpp,
// slurm.hpp) on a one-run suite of the tiny scene: two frames, two or three methods.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/json_util.hpp"
#include "harness/sweep/cells.hpp"
#include "harness/sweep/compare.hpp"
#include "harness/sweep/merge.hpp"
#include "harness/run/runner.hpp"
#include "harness/sweep/slurm.hpp"
#include "harness/config/suite.hpp"
#include "test_util.hpp"

using namespace mabdi;
namespace fs = std::filesystem;

namespace {
const std::string kData = MABDI_TEST_DATA_DIR;

// A suite beside a copy of the tiny scene (so that a test may change the scene's bytes).
std::string writeSuite(const std::string& dir, const std::string& methods = R"({"mabdi": {"units": "zbuffer"}, "append": {}})",
                       const std::string& extra = "") {
  fs::copy_file(kData + "/tiny_scene.json", dir + "/scene.json", fs::copy_options::overwrite_existing);
  test::writeText(dir + "/s.json", R"({"name": "c", "quality": {"max_samples": 2000, "max_reference": 2000}, "render": {"enabled": false},
    "methods": )" + methods + R"(, "runs": [{"name": "r", "scene": "scene.json", "frames": 2, "noise": "kinect", "seed": 3)" + extra + "}]}");
  return dir + "/s.json";
}

RunOptions options(const std::string& out) {
  RunOptions o;
  o.out_dir = out;
  o.plots = false;
  return o;
}

int runQuiet(const SuiteSpec& s, const RunOptions& o, std::string* text = nullptr) {
  testing::internal::CaptureStdout();
  const int code = runSuite(s, o);
  const std::string t = testing::internal::GetCapturedStdout();
  if (text) *text = t;
  return code;
}

json faces(const std::string& dir) {
  json out = json::object();
  const json sum = readJsonFile(dir + "/summary.json");
  for (const auto& r : sum["runs"])
    for (auto it = r["methods"].begin(); it != r["methods"].end(); ++it) out[r["name"].get<std::string>() + " " + it.key()] = it.value()["faces"];
  return out;
}
}  // namespace

TEST(Cells, IdsFollowTheConfigurationAndKeysTheInputsToo) {
  const std::string dir = test::tempDir("cells_ids");
  const std::string suite = writeSuite(dir);
  const SuiteSpec s0 = loadSuite(suite);
  const auto a = listCells(s0);
  ASSERT_EQ(a.size(), 2u);
  ASSERT_EQ(s0.runs[0].methods[a[0].method].label, "append");  // methods in key order
  EXPECT_EQ(a[0].id.size(), 12u);
  EXPECT_NE(a[0].id, a[1].id);
  const auto b = listCells(loadSuite(suite));
  EXPECT_EQ(binaryHash().size(), 16u);  // this test binary and the project's libraries
  EXPECT_EQ(binaryHash(), binaryHash());
  EXPECT_EQ(a[0].id, b[0].id);
  EXPECT_EQ(a[0].key, b[0].key);
  // The scene's bytes change: same id, another key.
  std::ofstream(dir + "/scene.json", std::ios::app) << "\n";
  const auto c = listCells(loadSuite(suite));
  EXPECT_EQ(a[0].id, c[0].id);
  EXPECT_NE(a[0].key, c[0].key);
  // A parameter changes: another id.
  SuiteSpec s = loadSuite(suite);
  SuiteOverrides o;
  o.sets = {"mabdi.classify.threshold_zbuf=0.02"};
  applyOverrides(s, o);
  EXPECT_EQ(listCells(s)[0].id, a[0].id);  // append: unchanged
  EXPECT_NE(listCells(s)[1].id, a[1].id);  // mabdi
}

TEST(Cells, ARerunSkipsFinishedCellsAndForceRunsThemAgain) {
  const std::string dir = test::tempDir("cells_rerun");
  const SuiteSpec s = loadSuite(writeSuite(dir));
  const std::string out = dir + "/out";
  std::string text;
  ASSERT_EQ(runQuiet(s, options(out), &text), 0);
  EXPECT_NE(text.find("2 selected, 0 skipped"), std::string::npos) << text;
  const auto cells = listCells(s);
  for (const auto& c : cells) EXPECT_EQ(cellState(out, c), CellState::kFinished);
  const auto t0 = fs::last_write_time(cellPath(out, cells[0].id));
  const json faces0 = faces(out);
  ASSERT_EQ(runQuiet(s, options(out), &text), 0);
  EXPECT_NE(text.find("2 skipped"), std::string::npos) << text;
  EXPECT_NE(text.find("0 to run"), std::string::npos) << text;
  EXPECT_EQ(fs::last_write_time(cellPath(out, cells[0].id)), t0);
  EXPECT_EQ(faces(out), faces0);  // merged again from the same cells
  // A cell whose file is gone (a kill before it was written) is the only one that runs.
  fs::remove(cellPath(out, cells[1].id));
  ASSERT_EQ(runQuiet(s, options(out), &text), 0);
  EXPECT_NE(text.find("1 skipped"), std::string::npos) << text;
  EXPECT_EQ(fs::last_write_time(cellPath(out, cells[0].id)), t0);
  EXPECT_EQ(faces(out), faces0);  // deterministic
  RunOptions f = options(out);
  f.force = true;
  ASSERT_EQ(runQuiet(s, f, &text), 0);
  EXPECT_NE(text.find("0 skipped"), std::string::npos) << text;
}

TEST(Cells, ShardsSplitTheCellsAndTheirMergeEqualsOneRun) {
  const std::string dir = test::tempDir("cells_shard");
  const SuiteSpec s = loadSuite(writeSuite(dir, R"({"mabdi": {"classify.threshold_zbuf": [0.005, 0.02]}, "append": {}})"));
  ASSERT_EQ(listCells(s).size(), 3u);
  RunOptions o = options(dir + "/sharded");
  std::string text;
  o.shard = parseShard("0/2");
  ASSERT_EQ(runQuiet(s, o, &text), 0);
  EXPECT_NE(text.find("2 selected"), std::string::npos) << text;
  EXPECT_FALSE(pathExists(dir + "/sharded/summary.json"));  // a shard leaves the merge to `merge`
  o.shard = parseShard("1/2");
  ASSERT_EQ(runQuiet(s, o, &text), 0);
  EXPECT_NE(text.find("1 selected"), std::string::npos) << text;
  MergeOptions mo;
  mo.plots = false;
  mo.print_table = false;
  EXPECT_EQ(mergeResults({dir + "/sharded"}, dir + "/sharded", mo), 0);
  ASSERT_EQ(runQuiet(s, options(dir + "/whole")), 0);
  EXPECT_EQ(faces(dir + "/sharded"), faces(dir + "/whole"));
  EXPECT_EQ(faces(dir + "/whole").size(), 3u);
  // The tidy table: a header and a row per cell, a column per parameter.
  std::ifstream csv(dir + "/whole/results.csv");
  std::string header, line;
  std::getline(csv, header);
  int rows = 0;
  while (std::getline(csv, line)) ++rows;
  EXPECT_EQ(rows, 3);
  EXPECT_NE(header.find("param.classify.threshold_zbuf"), std::string::npos) << header;
  EXPECT_NE(header.find("fscore_1cm"), std::string::npos) << header;
  EXPECT_NE(header.find("git_sha"), std::string::npos) << header;
  EXPECT_THROW(parseShard("2/2"), ConfigError);
  EXPECT_THROW(parseShard("1"), ConfigError);
  EXPECT_THROW(parseShard("a/3"), ConfigError);
}

TEST(Cells, AFailedRunBecomesFailedCellsAndAMissingCellShowsInTheMerge) {
  const std::string dir = test::tempDir("cells_fail");
  test::writeText(dir + "/s.json", R"({"name": "f", "render": {"enabled": false}, "methods": {"append": {}},
    "runs": [{"name": "gone", "scene": "no_such_scene.json", "frames": 2}, {"name": "ok", "scene": ")" + kData +
                                       R"(/tiny_scene.json", "frames": 2}]})");
  const SuiteSpec s = loadSuite(dir + "/s.json");
  const std::string out = dir + "/out";
  EXPECT_EQ(runQuiet(s, options(out)), 1);
  const json sum = readJsonFile(out + "/summary.json");
  EXPECT_EQ(sum["cells"]["by_status"]["failed"], 1);
  EXPECT_EQ(sum["cells"]["by_status"]["ok"], 1);
  const json rep = readJsonFile(out + "/gone/report.json");
  EXPECT_EQ(rep["status"], "failed");
  EXPECT_NE(rep["methods"]["append"]["error"].get<std::string>().find("no_such_scene"), std::string::npos);
  EXPECT_EQ(readJsonFile(out + "/ok/report.json")["status"], "ok");  // the other run's results are kept
  // The ok cell's file goes: the merge shows it missing (its manifest names it) and fails.
  const auto cells = listCells(s);
  fs::remove(cellPath(out, cells[1].id));
  MergeOptions mo;
  mo.plots = false;
  mo.print_table = false;
  EXPECT_EQ(mergeResults({out}, out, mo), 1);
  EXPECT_EQ(readJsonFile(out + "/ok/report.json")["methods"]["append"]["status"], "missing");
  EXPECT_THROW(mergeResults({dir + "/nowhere"}, dir + "/x", mo), IoError);
}

TEST(Compare, TheUTestIsExactWithoutTiesAndSaysWhatTheSizesAllow) {
  const UTest t = mannWhitneyU({1, 2, 3}, {4, 5, 6});
  EXPECT_EQ(t.u, 0);
  EXPECT_TRUE(t.exact);
  EXPECT_NEAR(t.p, 2.0 / 20.0, 1e-12);  // the most extreme of C(6,3) = 20 orderings, both tails
  EXPECT_NEAR(t.min_p, 0.1, 1e-12);
  const UTest f = mannWhitneyU({1, 2, 3, 4, 5}, {6, 7, 8, 9, 10});
  EXPECT_NEAR(f.p, 2.0 / 252.0, 1e-12);
  // U = 2 of 25 pairs (7 > 5, 7 > 6): the orderings with U <= 2 are 1 + 1 + 2 of 252, both tails.
  EXPECT_EQ(mannWhitneyU({1, 2, 3, 4, 7}, {5, 6, 8, 9, 10}).u, 2);
  EXPECT_NEAR(mannWhitneyU({1, 2, 3, 4, 7}, {5, 6, 8, 9, 10}).p, 2 * 4.0 / 252.0, 1e-12);
  EXPECT_NEAR(mannWhitneyU({5, 6, 8, 9, 10}, {1, 2, 3, 4, 7}).p, mannWhitneyU({1, 2, 3, 4, 7}, {5, 6, 8, 9, 10}).p, 1e-12);
  const UTest same = mannWhitneyU({1, 2, 3}, {1, 2, 3});
  EXPECT_FALSE(same.exact);  // ties: the normal approximation
  EXPECT_NEAR(same.p, 1.0, 1e-9);
}

TEST(Compare, RepetitionsAreTakenOutOfRunNames) {
  EXPECT_EQ(detail::withoutRep("r+rep=2"), "r");
  EXPECT_EQ(detail::withoutRep("r+noise=kinect,rep=12"), "r+noise=kinect");
  EXPECT_EQ(detail::withoutRep("r+noise=kinect,rep=1,seed=3"), "r+noise=kinect,seed=3");
  EXPECT_EQ(detail::withoutRep("r+rep=1,seed=3"), "r+seed=3");
  EXPECT_EQ(detail::withoutRep("represent"), "represent");
  EXPECT_EQ(detail::withoutRep("r+prep=1"), "r+prep=1");
}

TEST(Compare, EqualFoldersPassAndAChangedCountFails) {
  const std::string dir = test::tempDir("compare");
  const SuiteSpec s = loadSuite(writeSuite(dir, R"({"append": {}})", R"(, "repetitions": 2)"));
  ASSERT_EQ(runQuiet(s, options(dir + "/a")), 0);
  fs::copy(dir + "/a", dir + "/b", fs::copy_options::recursive);
  std::ostringstream out;
  EXPECT_EQ(compareResults(dir + "/a", dir + "/b", CompareOptions{}, out), 0) << out.str();
  EXPECT_NE(out.str().find("faces                 same (2 of 2 seeds equal)"), std::string::npos) << out.str();
  EXPECT_NE(out.str().find("too few repetitions"), std::string::npos) << out.str();
  // One count changes in b.
  const auto cells = listCells(s);
  json c = readJsonFile(cellPath(dir + "/b", cells[1].id));
  c["method"]["summary"]["faces"] = c["method"]["summary"]["faces"].get<int>() + 1;
  writeJsonFileAtomic(cellPath(dir + "/b", cells[1].id), c);
  std::ostringstream out2;
  EXPECT_EQ(compareResults(dir + "/a", dir + "/b", CompareOptions{}, out2), 1);
  EXPECT_NE(out2.str().find("DIFFERS"), std::string::npos) << out2.str();
  // Run reports without cells (an older version's folder) compare too.
  fs::remove_all(dir + "/a/cells");
  std::ostringstream out3;
  EXPECT_EQ(compareResults(dir + "/a", dir + "/a", CompareOptions{}, out3), 0) << out3.str();
  EXPECT_NE(out3.str().find("r append (2 old, 2 new)"), std::string::npos) << out3.str();
}

TEST(Slurm, ScriptsQuoteEveryArgumentAndWithoutSbatchNothingIsSubmitted) {
  EXPECT_EQ(detail::shellQuote("a'b c;$(x)"), "'a'\\''b c;$(x)'");
  const std::string dir = test::tempDir("slurm dry");
  const SuiteSpec s = loadSuite(writeSuite(dir));
  SlurmOptions o;
  o.out_dir = dir + "/out $(touch pwned)";
  o.max_parallel = 2;
  const std::string old_path = std::getenv("PATH") ? std::getenv("PATH") : "";
  setenv("PATH", "/nonexistent", 1);
  testing::internal::CaptureStdout();
  const int code = slurmSubmit(s, {dir + "/s.json", "--frames", "2"}, o);
  const std::string text = testing::internal::GetCapturedStdout();
  setenv("PATH", old_path.c_str(), 1);
  EXPECT_EQ(code, 0);
  EXPECT_NE(text.find("sbatch is not on the PATH"), std::string::npos) << text;
  EXPECT_NE(text.find("--array=0-1%2"), std::string::npos) << text;
  EXPECT_NE(text.find("--dependency=afterany:"), std::string::npos) << text;
  std::ifstream in(o.out_dir + "/slurm/sub-1/array.sbatch");
  std::stringstream script;
  script << in.rdbuf();
  EXPECT_NE(script.str().find("'" + o.out_dir + "'"), std::string::npos) << script.str();
  EXPECT_NE(script.str().find("--cell \"$id\""), std::string::npos) << script.str();
  std::ifstream tasks(o.out_dir + "/slurm/sub-1/tasks.txt");
  std::string id;
  int n = 0;
  while (tasks >> id) ++n;
  EXPECT_EQ(n, 2);
  EXPECT_FALSE(pathExists(dir + "/pwned"));
  EXPECT_FALSE(pathExists("pwned"));
}
