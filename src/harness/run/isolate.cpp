#include "harness/run/isolate.hpp"

#include <csignal>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/interrupt.hpp"
#include "core/process.hpp"
#include "harness/config/registry.hpp"

namespace mabdi {
namespace fs = std::filesystem;

bool isolatedCell(const RunSpec& run, const Cell& c, const RunOptions& opt) {
  if (opt.progress_fd >= 0) return false;  // a child runs its cell itself
  if (opt.isolate || opt.cell_timeout_s > 0) return true;
  return !opt.no_isolate && isPluginMethod(run.methods[c.method].method);
}

namespace detail {

std::string frameReached(const std::string& last_progress) {
  if (last_progress.empty()) return "before its first frame (while loading its inputs or creating its map)";
  try {
    const int k = std::stoi(last_progress);
    if (k == 0) return "in frame 0 (no frame integrated)";
    return "in frame " + std::to_string(k) + " (frames 0-" + std::to_string(k - 1) + " integrated)";
  } catch (const std::exception&) {
    return "after '" + last_progress + "'";
  }
}

int removeTemporariesOf(const std::string& out_dir, const std::string& run_name, int pid) {
  const std::string mark = "." + std::to_string(pid) + ".tmp";
  int removed = 0;
  auto consider = [&](const fs::path& p) {
    if (p.filename().string().find(mark) == std::string::npos) return;
    std::error_code ec;
    if (fs::remove(p, ec)) ++removed;
  };
  std::error_code ec;
  for (const fs::path& d : {fs::path(out_dir), fs::path(out_dir) / "cells"})
    for (fs::directory_iterator it(d, ec), end; !ec && it != end; it.increment(ec)) consider(it->path());
  const fs::path run_dir = fs::path(out_dir) / run_name;
  ec.clear();
  for (fs::recursive_directory_iterator it(run_dir, ec), end; !ec && it != end; it.increment(ec)) consider(it->path());
  return removed;
}

}  // namespace detail

namespace {

// The last few lines the child wrote to stderr, on one line.
std::string stderrTail(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);)
    if (l.find_first_not_of(" \t\r") != std::string::npos) lines.push_back(l);
  std::string out;
  for (std::size_t i = lines.size() > 3 ? lines.size() - 3 : 0; i < lines.size(); ++i) out += (out.empty() ? "" : " | ") + lines[i];
  if (out.size() > 600) out = "..." + out.substr(out.size() - 600);
  return out;
}

// What a sanitizer said: UBSan's "faulty.c:20:5: runtime error: store to null pointer ...", or the
// line AddressSanitizer ends its report with ("SUMMARY: AddressSanitizer: SEGV ... in integrate"),
// or its first report line; empty if none. A fault that a sanitizer catches ends the process with
// an exit status or an abort, not with the fault's signal.
std::string sanitizerReport(const std::string& text) {
  std::string first;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) {
    if (l.find("runtime error:") != std::string::npos) return l.substr(l.find_first_not_of(' '), 300);
    if (const auto at = l.find("SUMMARY: "); at != std::string::npos && l.find("Sanitizer", at) != std::string::npos)
      return l.substr(at + 9, 300);
    for (const char* mark : {"ERROR: AddressSanitizer", "ERROR: LeakSanitizer"})
      if (const auto at = l.find(mark); first.empty() && at != std::string::npos) first = l.substr(at, 300);
  }
  return first;
}

fs::file_time_type writeTime(const std::string& path) {
  std::error_code ec;
  const auto t = fs::last_write_time(path, ec);
  return ec ? fs::file_time_type::min() : t;
}

std::string fmtSeconds(double s) {
  std::ostringstream o;
  o.precision(s < 10 ? 2 : 3);
  o << s;
  return o.str();
}

}  // namespace

std::string runIsolatedCell(const Cell& c, const RunSpec& run, const RunOptions& opt, int index, int count) {
  const MethodSpec& m = run.methods[c.method];
  if (opt.child_args.empty())
    throw ConfigError("--isolate", "--isolate", "a run without its command line",
                      "mabdi-bench run (an isolated cell is a child `mabdi-bench run ... --cell ID`)");
  std::error_code ec;
  const std::string exe = fs::read_symlink("/proc/self/exe", ec).string();
  if (ec) throw IoError("/proc/self/exe: cannot find this program to run an isolated cell (" + ec.message() + ")");
  std::vector<std::string> argv = {exe, "run"};
  argv.insert(argv.end(), opt.child_args.begin(), opt.child_args.end());
  argv.insert(argv.end(), {"--out", opt.out_dir, "--cell", c.id, "--force", "--no-plots", "--no-isolate"});
  if (opt.threads > 0) argv.insert(argv.end(), {"--threads", std::to_string(opt.threads)});

  const std::string path = cellPath(opt.out_dir, c.id);
  const auto before = writeTime(path);
  WatchOptions wo;
  wo.timeout_s = opt.cell_timeout_s;
  wo.extra_env = {std::string(kCellChildEnv) + "=3"};
  wo.stop_requested = &interruptRequested;
  const WatchedResult r = runWatched(argv, wo);
  const std::string what = "cell " + c.id + " (" + run.name + " / " + m.label + ")";
  std::string status, error;
  if (!r.error.empty()) {
    status = "failed";
    error = "its process could not be started: " + r.error;
  } else if (r.timed_out) {
    status = "failed";
    error = "timed out: killed after " + fmtSeconds(opt.cell_timeout_s) + " s (--cell-timeout) " + detail::frameReached(r.last_progress);
  } else if (const std::string report = sanitizerReport(r.stderr_tail);
             !report.empty() && (r.exit_code != 0 || r.term_signal != 0) && !r.stopped) {
    status = "failed";  // a fault a sanitizer caught ends in its exit status or its abort, after its report
    error = "its process stopped on a sanitizer report " + detail::frameReached(r.last_progress) + ": " + report;
  } else if (r.term_signal != 0 && !(r.stopped && r.term_signal == SIGTERM)) {
    status = "failed";
    error = "its process was killed by signal " + std::to_string(r.term_signal) + " (" + signalName(r.term_signal) + ") " +
            detail::frameReached(r.last_progress);
  } else if (writeTime(path) == before || cellStatus(opt.out_dir, c).empty()) {
    status = r.stopped ? "interrupted" : "failed";
    error = (r.stopped ? "interrupted by signal " + std::to_string(interruptSignal()) + "; " : std::string()) +
            "its process exited with status " + std::to_string(r.exit_code) + " without writing its result " +
            detail::frameReached(r.last_progress);
  }
  if (!status.empty()) {
    const std::string tail = error.find("sanitizer report") == std::string::npos ? stderrTail(r.stderr_tail) : std::string();
    if (!tail.empty()) error += "; its last output: " + tail;
    writeFailedCell(opt.out_dir, c, run, status, error);
  } else {
    status = cellStatus(opt.out_dir, c);
  }
  if (r.pid > 0) detail::removeTemporariesOf(opt.out_dir, run.name, r.pid);
  std::cout << "[cell " << index + 1 << "/" << count << "] " << run.name << " " << m.label << ": " << status
            << " (own process, " << fmtSeconds(r.wall_s) << " s)" << (error.empty() ? "" : ": " + error) << "\n"
            << std::flush;
  return status;
}

}  // namespace mabdi
