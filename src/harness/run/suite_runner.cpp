// A suite's cells (runSuite): which are due, each run's due cells in one pass over its frames (the
// isolated ones each in a process of its own), under their locks; then the merge. Also the plots.
#include <tbb/global_control.h>

#include <algorithm>
#include <filesystem>
#include <iostream>

#include "core/errors.hpp"
#include "core/interrupt.hpp"
#include "core/process.hpp"
#include "harness/run/isolate.hpp"
#include "harness/sweep/merge.hpp"
#include "harness/outputs/report.hpp"
#include "harness/run/runner.hpp"

namespace mabdi {
namespace fs = std::filesystem;

namespace {

// The cells that this invocation runs: selected (shard, --cell) and not finished (or --force).
struct CellPlan {
  std::vector<char> todo, selected_mask;
  std::size_t selected = 0, skipped = 0;
};

CellPlan planCells(const std::vector<Cell>& cells, const RunOptions& opt) {
  for (const auto& id : opt.cells)
    if (std::none_of(cells.begin(), cells.end(), [&](const Cell& c) { return c.id == id; }))
      throw ConfigError("--cell", "--cell", "\"" + id + "\"", "the id of a cell of this suite (mabdi-bench cells SUITE lists them)");
  CellPlan p;
  p.todo.assign(cells.size(), 0);
  p.selected_mask.assign(cells.size(), 0);
  for (std::size_t i = 0; i < cells.size(); ++i) {
    if (!opt.shard.selects(i)) continue;
    if (!opt.cells.empty() && std::find(opt.cells.begin(), opt.cells.end(), cells[i].id) == opt.cells.end()) continue;
    ++p.selected;
    p.selected_mask[i] = 1;
    if (!opt.force && cellState(opt.out_dir, cells[i]) == CellState::kFinished)
      ++p.skipped;
    else
      p.todo[i] = 1;
  }
  return p;
}

// One pass over a run's frames for the cells of it that are due; each writes its result.
void runPass(const RunSpec& run, const std::vector<const Cell*>& due, const RunOptions& opt, int pass, int passes) {
  RunSpec r = run;
  r.methods.clear();
  for (const Cell* c : due) r.methods.push_back(run.methods[c->method]);
  // A pass over some of a run's methods draws their pictures: the merge puts every cell's panels
  // side by side (the views are the run's, the same in every pass).
  if (interruptRequested()) {
    for (const Cell* c : due)
      writeFailedCell(opt.out_dir, *c, run, "interrupted", "not started: interrupted by signal " + std::to_string(interruptSignal()));
    return;
  }
  RunOptions po = opt;
  po.write_report = false;
  po.plots = false;
  try {
    const json rep = runOne(r, po, pass, passes);
    for (const Cell* c : due) writeCellResult(opt.out_dir, *c, run, rep);
    if (!opt.progress) std::cout << formatRunLines(summarizeReport(rep), pass + 1, passes) << std::flush;
  } catch (const std::exception& e) {
    std::cerr << "run " << run.name << " failed: " << e.what() << "\n";
    for (const Cell* c : due) writeFailedCell(opt.out_dir, *c, run, "failed", e.what());
  }
}

// The cells of one run that are due: each in its own process when it is isolated, the others
// together in one pass here.
void runCells(const RunSpec& run, const std::vector<const Cell*>& cells, const RunOptions& opt, int pass, int passes) {
  std::vector<const Cell*> here, apart;
  for (const Cell* c : cells) (isolatedCell(run, *c, opt) ? apart : here).push_back(c);
  if (!here.empty()) runPass(run, here, opt, pass, passes);
  for (std::size_t i = 0; i < apart.size(); ++i) {
    if (interruptRequested()) {
      writeFailedCell(opt.out_dir, *apart[i], run, "interrupted", "not started: interrupted by signal " + std::to_string(interruptSignal()));
      continue;
    }
    runIsolatedCell(*apart[i], run, opt, static_cast<int>(i), static_cast<int>(apart.size()));
  }
}

// One cell, one writer: the run's due cells whose lock this process gets run now; a cell another
// process holds is waited for, then run only if that process did not finish it.
void runLocked(const RunSpec& run, const std::vector<const Cell*>& due, const RunOptions& opt, int pass, int passes) {
  if (!opt.cell_locks) {
    runCells(run, due, opt, pass, passes);
    return;
  }
  std::vector<const Cell*> mine, busy;
  std::vector<std::unique_ptr<CellLock>> locks;
  for (const Cell* c : due) {
    if (auto l = CellLock::tryAcquire(opt.out_dir, c->id)) {
      locks.push_back(std::move(l));
      mine.push_back(c);
    } else {
      busy.push_back(c);
    }
  }
  if (!mine.empty()) runCells(run, mine, opt, pass, passes);
  locks.clear();
  for (const Cell* c : busy) {
    std::cout << "cell " << c->id << " (" << run.name << " / " << run.methods[c->method].label
              << "): another process is running it (it holds " << cellLockPath(opt.out_dir, c->id) << "); waiting\n"
              << std::flush;
    std::unique_ptr<CellLock> l;
    while (!(l = CellLock::tryAcquire(opt.out_dir, c->id))) {
      if (interruptRequested()) return;  // the other process still runs it: nothing of ours to write
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    if (cellState(opt.out_dir, *c) == CellState::kFinished) {
      std::cout << "cell " << c->id << ": finished by the other process; not run again\n" << std::flush;
      continue;
    }
    runCells(run, {c}, opt, pass, passes);
  }
}

}  // namespace

int runSuite(const SuiteSpec& suite, const RunOptions& opt_in) {
  RunOptions opt = opt_in;
  std::unique_ptr<tbb::global_control> limit;
  if (opt.threads > 0)
    limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, opt.threads);
  else
    opt.threads = static_cast<int>(std::thread::hardware_concurrency());
  std::error_code ec;
  fs::create_directories(opt.out_dir, ec);
  if (ec) throw IoError(opt.out_dir + ": cannot create output folder: " + ec.message());

  const std::vector<Cell> cells = listCells(suite);
  const CellPlan plan = planCells(cells, opt);
  writeManifest(opt.out_dir, suite, cells);
  std::size_t due_count = 0;
  for (char t : plan.todo) due_count += t;
  std::cout << "cells: " << cells.size() << " in the suite, " << plan.selected << " selected, " << plan.skipped
            << " skipped (finished with the same key" << (plan.skipped ? "; --force runs them again" : "") << "), " << due_count
            << " to run\n"
            << std::flush;

  // The due cells, grouped by run (one pass over its frames each).
  std::vector<std::vector<const Cell*>> due(suite.runs.size());
  for (std::size_t i = 0; i < cells.size(); ++i)
    if (plan.todo[i]) due[cells[i].run].push_back(&cells[i]);
  int passes = 0;
  for (const auto& d : due) passes += d.empty() ? 0 : 1;
  int pass = 0;
  for (std::size_t r = 0; r < suite.runs.size(); ++r)
    if (!due[r].empty()) runLocked(suite.runs[r], due[r], opt, pass++, passes);

  bool all_finished = true;  // every selected cell ok
  for (std::size_t i = 0; i < cells.size(); ++i)
    if (plan.selected_mask[i]) all_finished = all_finished && cellStatus(opt.out_dir, cells[i]) == "ok";
  const bool partial = opt.shard.count > 1 || !opt.cells.empty();
  int code = all_finished ? 0 : 1;
  if (partial) {
    std::cout << "cells written under " << opt.out_dir << "/cells; the reports come from: mabdi-bench merge " << opt.out_dir << "\n";
  } else {
    MergeOptions mo;
    mo.plots = opt.plots;
    mo.threads = opt.threads;
    if (interruptRequested()) mo.interrupted_by_signal = interruptSignal();
    if (mergeResults({opt.out_dir}, opt.out_dir, mo) != 0) code = 1;
  }
  if (interruptRequested()) return 128 + interruptSignal();
  return code;
}

}  // namespace mabdi
