#include "harness/outputs/report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/process.hpp"
#include "harness/outputs/sysinfo.hpp"

namespace mabdi {

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  const double pos = q * (v.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  // The lo-th and (lo+1)-th order statistics, without sorting the rest (a million distances
  // sorted took 80 ms, six times per quality block).
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(lo), v.end());
  const double v_lo = v[lo];
  const double v_hi = lo + 1 < v.size() ? *std::min_element(v.begin() + static_cast<std::ptrdiff_t>(lo) + 1, v.end()) : v_lo;
  return v_lo + (v_hi - v_lo) * (pos - lo);
}

json reportContext(int threads) {
  return {{"git_sha", MABDI_GIT_SHA},
          {"compiler", compilerVersion()},
          {"build_type", std::string(MABDI_BUILD_TYPE).empty() ? "unspecified" : MABDI_BUILD_TYPE},
          {"threads", threads},
          {"cpu", cpuModel()},
          {"malloc_huge_pages", hugePageMallocState()},
          {"transparent_huge_pages", transparentHugePages()}};
}

json summarizeReport(const json& rep) {
  json out = {{"name", rep["run"]["name"]}, {"status", rep.value("status", "ok")}, {"methods", json::object()}};
  if (rep.contains("wall_s")) out["wall_s"] = rep["wall_s"];
  for (auto it = rep["methods"].begin(); it != rep["methods"].end(); ++it) {
    json s = it.value()["summary"];
    s["status"] = it.value()["status"];
    s["error"] = it.value()["error"];
    s["method"] = it.value()["method"];
    out["methods"][it.key()] = s;
  }
  return out;
}

namespace {
std::string num(const json& v, const char* fmt) {
  if (v.is_null()) return "-";
  char buf[64];
  std::snprintf(buf, sizeof buf, fmt, v.get<double>());
  return buf;
}
// A mesh method's faces; an octree's nodes ("1234 n") when it counts nodes, not faces.
std::string facesOrNodes(const json& m) {
  if (m["faces"].is_null() && m.contains("nodes") && m["nodes"].is_number()) return num(m["nodes"], "%.0f") + " n";
  return num(m["faces"], "%.0f");
}
}  // namespace

std::string formatRunLines(const json& run, int i, int n) {
  std::ostringstream os;
  const json wall = run.contains("wall_s") ? run["wall_s"].value("total", json(nullptr)) : json(nullptr);
  if (run["methods"].empty())
    os << "[run " << i << "/" << n << "] " << run["name"].get<std::string>() << ": " << run.value("status", "failed") << "\n";
  for (auto it = run["methods"].begin(); it != run["methods"].end(); ++it) {
    const json& m = it.value();
    json fscore = nullptr;
    const json q = m.value("quality", json(nullptr));
    if (q.is_object() && q.contains("per_tau") && !q["per_tau"].empty()) fscore = q["per_tau"][0].value("fscore", json(nullptr));
    char line[512];
    std::snprintf(line, sizeof line, "[run %d/%d] %s %s: %s, %s faces, F-score %s, method %s s, run %s s\n", i, n,
                  run["name"].get<std::string>().c_str(), it.key().c_str(), m["status"].get<std::string>().c_str(),
                  facesOrNodes(m).c_str(), num(fscore, "%.3f").c_str(), num(m.value("total_s", json(nullptr)), "%.2f").c_str(),
                  num(wall, "%.1f").c_str());
    os << line;
  }
  return os.str();
}

std::string formatTable(const json& summary) {
  std::ostringstream os;
  char line[512];
  std::snprintf(line, sizeof line, "%-28s %-14s %-8s %12s %10s %10s %10s %8s %8s %8s\n", "run", "method", "status", "faces|nodes",
                "map MB", "median ms", "p95 ms", "F-score", "complete", "cracks");
  os << line;
  for (const auto& run : summary["runs"]) {
    if (run["methods"].empty()) {
      std::snprintf(line, sizeof line, "%-28s %-14s %-8s\n", run["name"].get<std::string>().c_str(), "-", "failed");
      os << line;
      continue;
    }
    for (auto it = run["methods"].begin(); it != run["methods"].end(); ++it) {
      const json& m = it.value();
      const json mb = m["map_bytes"].is_null() ? json(nullptr) : json(m["map_bytes"].get<double>() / (1024.0 * 1024.0));
      // Quality at the first tau: F-score and completion (simulated), or the fraction of measured
      // pixels the map explains (recorded data, shown under "complete").
      json fscore = nullptr, complete = nullptr;
      const json q = m.value("quality", json(nullptr));
      if (q.is_object() && q.contains("per_tau") && !q["per_tau"].empty()) {
        const json& t0 = q["per_tau"][0];
        if (t0.contains("fscore")) fscore = t0["fscore"];
        complete = t0.contains("completion_ratio") ? t0["completion_ratio"] : t0.value("explained_ratio", json(nullptr));
      }
      std::snprintf(line, sizeof line, "%-28s %-14s %-8s %12s %10s %10s %10s %8s %8s %8s\n", run["name"].get<std::string>().c_str(),
                    it.key().c_str(), m["status"].get<std::string>().c_str(), facesOrNodes(m).c_str(),
                    num(mb, "%.1f").c_str(), num(m["frame_ms_median"], "%.2f").c_str(),
                    num(m["frame_ms_p95"], "%.2f").c_str(), num(fscore, "%.3f").c_str(), num(complete, "%.3f").c_str(),
                    num(m.value("crack_pixels_median", json(nullptr)), "%.0f").c_str());
      os << line;
    }
  }
  return os.str();
}

std::string validateReport(const json& r) {
  auto need = [](const json& o, const char* key, bool (json::*pred)() const, const std::string& where) -> std::string {
    if (!o.is_object() || !o.contains(key)) return where + ": missing '" + key + "'";
    if (!(o.at(key).*pred)()) return where + ": '" + key + "' has the wrong type";
    return "";
  };
  std::string e;
  if (!(e = need(r, "schema", &json::is_string, "report")).empty()) return e;
  if (r["schema"] != kReportSchema) return "report: schema is not " + std::string(kReportSchema);
  for (const char* k : {"run", "context", "sensor", "methods"})
    if (!(e = need(r, k, &json::is_object, "report")).empty()) return e;
  if (!(e = need(r, "status", &json::is_string, "report")).empty()) return e;
  const std::string status = r["status"];
  if (status != "ok" && status != "failed" && status != "interrupted") return "report: status '" + status + "' is not ok|failed|interrupted";
  if (r.contains("error") && !r["error"].is_string()) return "report: error must be a string";
  if (status != "ok" && r["methods"].empty() && !r.contains("error"))
    return "report: a run that is not ok and has no methods must say why ('error')";
  for (const char* k : {"name", "frames", "noise", "seed", "camera"})
    if (!r["run"].contains(k)) return std::string("run: missing '") + k + "'";
  if (!r["run"]["name"].is_string()) return "run: 'name' must be a string";
  for (const char* k : {"git_sha", "compiler", "build_type", "threads", "cpu"})
    if (!r["context"].contains(k)) return std::string("context: missing '") + k + "'";
  // A run that read no frame (it failed before the first) has no sensor timing.
  const bool no_frames = status != "ok" && r["run"].value("frames_read", -1) == 0;
  if (!(no_frames && r["sensor"].contains("frame_ms_median") && r["sensor"]["frame_ms_median"].is_null()))
    if (!(e = need(r["sensor"], "frame_ms_median", &json::is_number, "sensor")).empty()) return e;
  for (auto it = r["methods"].begin(); it != r["methods"].end(); ++it) {
    const std::string w = "methods." + it.key();
    const json& m = it.value();
    if (!(e = need(m, "params", &json::is_object, w)).empty()) return e;
    if (!(e = need(m, "status", &json::is_string, w)).empty()) return e;
    const std::string st = m["status"];
    if (st != "ok" && st != "failed" && st != "budget" && st != "interrupted")
      return w + ": status '" + st + "' is not ok|failed|budget|interrupted";
    if (!m.contains("error") || !(m["error"].is_null() || m["error"].is_string())) return w + ": error must be null or a string";
    if (st != "ok" && !m["error"].is_string()) return w + ": status '" + st + "' without an error";
    if (!(e = need(m, "frames", &json::is_array, w)).empty()) return e;
    std::size_t index = 0;
    for (const auto& f : m["frames"]) {
      if (!f.is_object() || !f.contains("frame") || f["frame"] != index++)
        return w + ".frames: record " + std::to_string(index - 1) + " is not frame " + std::to_string(index - 1);
      for (const char* k : {"frame", "map_bytes", "index_bytes", "rss_bytes", "frame_ms"})
        if (!f.contains(k) || !f[k].is_number()) return w + ".frames: '" + k + "' missing or not a number";
      for (const char* k : {"vertices", "faces", "voxels"})
        if (!f.contains(k) || !(f[k].is_null() || f[k].is_number())) return w + ".frames: '" + k + "' must be a number or null";
      if (!f.contains("stages_ms") || !f["stages_ms"].is_object()) return w + ".frames: 'stages_ms' missing";
    }
    if (!(e = need(m, "summary", &json::is_object, w)).empty()) return e;
    if (st != "ok" && status == "ok") return w + ": status '" + st + "' in a run whose status is ok";
    for (const char* k : {"vertices", "faces", "voxels", "map_bytes", "index_bytes", "frame_ms_median", "frame_ms_p95", "total_s", "mesh_file"})
      if (!m["summary"].contains(k)) return w + ".summary: missing '" + k + "'";
  }
  return "";
}

}  // namespace mabdi
