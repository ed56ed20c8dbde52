#include "harness/sweep/compare.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <map>
#include <optional>
#include <ostream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "harness/sweep/merge.hpp"
#include "harness/outputs/report.hpp"

namespace mabdi {
namespace fs = std::filesystem;

namespace {

// Number of orderings of n1 a's and n2 b's with each count of (a > b) pairs: counts[u].
std::vector<double> uDistribution(int n1, int n2) {
  // f[i][j][u]: sequences of i a's and j b's with u pairs; built by appending the largest value.
  std::vector<std::vector<std::vector<double>>> f(n1 + 1, std::vector<std::vector<double>>(n2 + 1));
  for (int i = 0; i <= n1; ++i)
    for (int j = 0; j <= n2; ++j) {
      f[i][j].assign(static_cast<std::size_t>(i * j + 1), 0.0);
      if (i == 0 || j == 0) {
        f[i][j][0] = 1;
        continue;
      }
      // The largest is an a (beating all j b's) or a b.
      for (std::size_t u = 0; u < f[i - 1][j].size(); ++u) f[i][j][u + static_cast<std::size_t>(j)] += f[i - 1][j][u];
      for (std::size_t u = 0; u < f[i][j - 1].size(); ++u) f[i][j][u] += f[i][j - 1][u];
    }
  return f[n1][n2];
}

double normalCdf(double z) { return 0.5 * std::erfc(-z / std::sqrt(2.0)); }

}  // namespace

UTest mannWhitneyU(const std::vector<double>& a, const std::vector<double>& b) {
  UTest t;
  const int n1 = static_cast<int>(a.size()), n2 = static_cast<int>(b.size());
  if (n1 == 0 || n2 == 0) return t;
  bool ties = false;
  for (double x : a)
    for (double y : b) {
      if (x > y) t.u += 1;
      else if (x == y) {
        t.u += 0.5;
        ties = true;
      }
    }
  const bool small = n1 <= 30 && n2 <= 30;
  if (small) {
    const std::vector<double> dist = uDistribution(n1, n2);
    double total = 0;
    for (double d : dist) total += d;
    t.min_p = std::min(1.0, 2.0 * dist.front() / total);
    if (!ties) {
      const auto u = static_cast<std::size_t>(t.u);
      double le = 0, ge = 0;
      for (std::size_t k = 0; k < dist.size(); ++k) {
        if (k <= u) le += dist[k];
        if (k >= u) ge += dist[k];
      }
      t.p = std::min(1.0, 2.0 * std::min(le, ge) / total);
      t.exact = true;
      return t;
    }
  }
  // Normal approximation with the tie correction and a continuity correction.
  std::vector<double> all(a);
  all.insert(all.end(), b.begin(), b.end());
  std::sort(all.begin(), all.end());
  double tie_term = 0;
  for (std::size_t i = 0; i < all.size();) {
    std::size_t j = i;
    while (j < all.size() && all[j] == all[i]) ++j;
    const double k = static_cast<double>(j - i);
    tie_term += k * k * k - k;
    i = j;
  }
  const double n = n1 + n2, mu = n1 * n2 / 2.0;
  const double var = n1 * n2 / 12.0 * ((n + 1) - tie_term / (n * (n - 1)));
  t.exact = false;
  if (var <= 0) {
    t.p = 1;
    return t;
  }
  const double z = (std::abs(t.u - mu) - 0.5) / std::sqrt(var);
  t.p = std::min(1.0, 2.0 * (1.0 - normalCdf(std::max(0.0, z))));
  if (!small) t.min_p = 0;
  return t;
}

namespace detail {

std::string withoutRep(const std::string& name) {
  for (std::size_t pos = name.find("rep="); pos != std::string::npos; pos = name.find("rep=", pos + 1)) {
    if (pos == 0 || (name[pos - 1] != '+' && name[pos - 1] != ',')) continue;
    std::size_t end = pos + 4;
    while (end < name.size() && std::isdigit(static_cast<unsigned char>(name[end]))) ++end;
    if (end == pos + 4 || (end < name.size() && name[end] != ',')) continue;
    const char before = name[pos - 1];
    std::string rest = end < name.size() ? name.substr(end + 1) : "";
    std::string head = name.substr(0, pos - 1);
    if (rest.empty()) return head;
    return head + before + rest;
  }
  return name;
}

std::vector<json> compareEntries(const std::string& dir) {
  std::vector<json> out;
  if (!isDirectory(dir)) throw IoError(dir + ": results folder not found (expected a folder that mabdi-bench run wrote)");
  if (isDirectory(fs::path(dir) / "cells")) {
    for (const json& c : collectCells({dir})) {
      const std::string run = c["run"];
      out.push_back({{"group", withoutRep(run) + " " + c["label"].get<std::string>()},
                     {"run", run},
                     {"label", c["label"]},
                     {"seed", c["config"]["run"]["seed"]},
                     {"status", c.value("status", "failed")},
                     {"summary", c.contains("method") && c["method"].is_object() ? c["method"]["summary"] : json(nullptr)}});
    }
    return out;
  }
  std::vector<fs::path> reports;
  std::error_code ec;
  for (fs::recursive_directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (it.depth() > 2) it.disable_recursion_pending();
    if (it->path().filename() == "report.json") reports.push_back(it->path());
  }
  std::sort(reports.begin(), reports.end());
  for (const auto& p : reports) {
    const json rep = readJsonFile(p.string());
    if (!rep.contains("methods") || !rep.contains("run")) continue;
    const std::string run = rep["run"].value("name", p.parent_path().filename().string());
    for (auto it = rep["methods"].begin(); it != rep["methods"].end(); ++it)
      out.push_back({{"group", withoutRep(run) + " " + it.key()},
                     {"run", run},
                     {"label", it.key()},
                     {"seed", rep["run"].value("seed", json(nullptr))},
                     {"status", it.value().value("status", "failed")},
                     {"summary", it.value().value("summary", json(nullptr))}});
  }
  if (out.empty()) throw IoError(dir + ": no results (expected DIR/cells/*.json or run reports DIR/<run>/report.json)");
  return out;
}

}  // namespace detail

namespace {

std::string num(double v) {
  std::ostringstream o;
  if (std::abs(v) >= 1000 || v == std::floor(v)) o << std::fixed << std::setprecision(std::abs(v) >= 1000 || v == std::floor(v) ? 0 : 3) << v;
  else o << std::setprecision(4) << v;
  return o.str();
}

std::string rel(double a, double b) {
  if (a == 0) return b == 0 ? "+0.0%" : "n/a";
  std::ostringstream o;
  o << std::showpos << std::fixed << std::setprecision(1) << 100.0 * (b - a) / a << "%";
  return o.str();
}

double median(std::vector<double> v) { return percentile(std::move(v), 0.5); }

// A figure of a summary: the quality's ones by path.
std::optional<double> figure(const json& s, const std::string& key) {
  if (!s.is_object()) return std::nullopt;
  const json* v = nullptr;
  if (key == "fscore") {
    if (s.contains("quality") && s["quality"].is_object() && s["quality"].contains("per_tau") && !s["quality"]["per_tau"].empty())
      v = &s["quality"]["per_tau"][0]["fscore"];
  } else if (key == "accuracy_median_mm") {
    if (s.contains("quality") && s["quality"].is_object() && s["quality"].contains("accuracy")) v = &s["quality"]["accuracy"]["median_m"];
  } else if (s.contains(key)) {
    v = &s[key];
  }
  if (!v || !v->is_number()) return std::nullopt;
  double x = v->get<double>();
  if (key == "accuracy_median_mm") x *= 1000.0;
  if (key == "map_bytes") x /= 1024.0 * 1024.0;
  return x;
}

}  // namespace

namespace {

using Side = std::vector<const json*>;

std::vector<double> values(const Side& side, const char* key) {
  std::vector<double> v;
  for (const json* e : side)
    if (auto x = figure((*e)["summary"], key)) v.push_back(*x);
  return v;
}

// Counts, seed by seed; returns how many figures differ.
int printCounts(const Side& a, const Side& b, std::ostream& out) {
  int diffs = 0;
  for (const char* k : {"faces", "vertices", "voxels", "frames_done"}) {
    int same = 0, pairs = 0;
    std::string diff;
    for (const json* x : a)
      for (const json* y : b) {
        if ((*x)["seed"] != (*y)["seed"]) continue;
        const auto va = figure((*x)["summary"], k), vb = figure((*y)["summary"], k);
        if (!va && !vb) continue;
        ++pairs;
        if (va && vb && *va == *vb) ++same;
        else if (diff.empty())
          diff = "seed " + (*x)["seed"].dump() + ": " + (va ? num(*va) : "-") + " -> " + (vb ? num(*vb) : "-") +
                 (va && vb ? " (" + rel(*va, *vb) + ")" : "");
      }
    if (pairs == 0) continue;
    out << "  " << std::left << std::setw(22) << k << (same == pairs ? "same" : "DIFFERS") << " (" << same << " of " << pairs
        << " seeds equal)" << (diff.empty() ? "" : "; " + diff) << "\n";
    if (same != pairs) ++diffs;
  }
  return diffs;
}

struct Tally {
  int significant = 0, regressions = 0, too_few = 0;
};

// Timings over the repetitions: medians, change, the U test.
void printTimings(const Side& a, const Side& b, const CompareOptions& opt, std::ostream& out, Tally& tally) {
  for (const char* k : {"frame_ms_median", "total_s"}) {
    const std::vector<double> va = values(a, k), vb = values(b, k);
    if (va.empty() || vb.empty()) continue;
    const double ma = median(va), mb = median(vb);
    const UTest t = mannWhitneyU(va, vb);
    out << "  " << std::left << std::setw(22) << k << num(ma) << " -> " << num(mb) << "  " << rel(ma, mb) << "  U " << t.u << ", p "
        << std::setprecision(3) << t.p << (t.exact ? " (exact)" : " (normal approx.)");
    if (t.min_p >= opt.alpha) {
      out << "  too few repetitions: with " << va.size() << " and " << vb.size() << " the smallest p is " << t.min_p << "\n";
      ++tally.too_few;
      continue;
    }
    const bool sig = t.p < opt.alpha;
    const bool slower = ma > 0 && (mb - ma) / ma > opt.threshold;
    if (sig) ++tally.significant;
    if (sig && slower) ++tally.regressions;
    out << (sig ? (slower ? "  significant: REGRESSION" : (mb < ma ? "  significant: faster" : "  significant")) : "  not significant") << "\n";
  }
}

void printInformation(const Side& a, const Side& b, std::ostream& out) {
  for (const char* k : {"map_bytes", "fscore", "accuracy_median_mm"}) {
    const std::vector<double> va = values(a, k), vb = values(b, k);
    if (va.empty() || vb.empty()) continue;
    const double ma = median(va), mb = median(vb);
    out << "  " << std::left << std::setw(22) << (std::string(k) == "map_bytes" ? "map_mb" : k) << std::setprecision(6) << ma << " -> " << mb
        << "  " << rel(ma, mb) << "\n";
  }
}

}  // namespace

int compareResults(const std::string& dir_a, const std::string& dir_b, const CompareOptions& opt, std::ostream& out) {
  const std::vector<json> ea = detail::compareEntries(dir_a), eb = detail::compareEntries(dir_b);
  std::vector<std::string> groups;
  std::map<std::string, std::pair<Side, Side>> by;
  for (const auto& e : ea) {
    if (!by.count(e["group"])) groups.push_back(e["group"]);
    by[e["group"]].first.push_back(&e);
  }
  for (const auto& e : eb) {
    if (!by.count(e["group"])) groups.push_back(e["group"]);
    by[e["group"]].second.push_back(&e);
  }
  int count_diffs = 0, unmatched = 0;
  Tally tally;
  out << "compare " << dir_a << " (old) -> " << dir_b << " (new); alpha " << opt.alpha << ", regression threshold +"
      << opt.threshold * 100 << "%\n";
  for (const auto& g : groups) {
    const auto& [a, b] = by[g];
    if (a.empty() || b.empty()) {
      out << "\n" << g << ": only in " << (a.empty() ? "new" : "old") << "\n";
      ++unmatched;
      continue;
    }
    out << "\n" << g << " (" << a.size() << " old, " << b.size() << " new)\n";
    count_diffs += printCounts(a, b, out);
    printTimings(a, b, opt, out, tally);
    printInformation(a, b, out);
  }
  out << "\n" << groups.size() - unmatched << " cells matched, " << unmatched << " unmatched; " << count_diffs << " counts differ; "
      << tally.significant << " timings differ significantly, " << tally.regressions << " of them regressions beyond +" << opt.threshold * 100
      << "%; " << tally.too_few << " timings with too few repetitions for the test\n";
  return count_diffs > 0 || tally.regressions > 0 ? 1 : 0;
}

}  // namespace mabdi
