#include "harness/sweep/merge.hpp"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "harness/sweep/cells.hpp"
#include "harness/outputs/report.hpp"
#include "harness/outputs/plots.hpp"

namespace mabdi {
namespace fs = std::filesystem;

namespace {

json readCellFile(const fs::path& p) {
  json j = readJsonFile(p.string());
  if (!j.is_object() || j.value("schema", "") != kCellSchema || !j.contains("id") || !j["id"].is_string() || !j.contains("run") ||
      !j.contains("label"))
    throw ConfigError(p.string(), "schema", describe(j.is_object() && j.contains("schema") ? j["schema"] : j),
                      std::string("a cell result (\"schema\": \"") + kCellSchema + "\")");
  return j;
}

bool finished(const json& c) { return finishedStatus(c.value("status", "")); }

}  // namespace

std::vector<json> collectCells(const std::vector<std::string>& dirs) {
  std::vector<std::string> order;
  std::map<std::string, json> by_id;
  auto put = [&](json c) {
    const std::string id = c.value("id", "");
    auto it = by_id.find(id);
    if (it == by_id.end()) {
      order.push_back(id);
      by_id[id] = std::move(c);
    } else if (!finished(it->second) && finished(c)) {
      it->second = std::move(c);
    }
  };
  for (const auto& dir : dirs) {
    if (!isDirectory(dir)) throw IoError(dir + ": results folder not found (expected a folder that mabdi-bench run wrote)");
    // The manifest's order first; its cells without a file are missing.
    std::vector<json> manifest;
    const fs::path mpath = fs::path(dir) / "cells.json";
    if (pathExists(mpath)) {
      const json m = readJsonFile(mpath.string());
      if (m.value("schema", "") != kManifestSchema || !m.contains("cells") || !m["cells"].is_array())
        throw ConfigError(mpath.string(), "schema", describe(m.value("schema", json(nullptr))), std::string("\"") + kManifestSchema + "\" with a list 'cells'");
      manifest = m["cells"].get<std::vector<json>>();
    }
    std::vector<fs::path> files;
    std::error_code ec;
    for (fs::directory_iterator it(fs::path(dir) / "cells", ec), end; !ec && it != end; it.increment(ec))
      if (it->path().extension() == ".json") files.push_back(it->path());
    std::sort(files.begin(), files.end());
    std::map<std::string, json> read;
    for (const auto& f : files) {
      try {
        json c = readCellFile(f);
        c["dir"] = dir;
        const std::string id = c["id"];
        read[id] = std::move(c);
      } catch (const std::exception& e) {
        std::cerr << "warning: skipped " << e.what() << "\n";
      }
    }
    for (const auto& m : manifest) {
      const std::string id = m.value("id", "");
      if (auto it = read.find(id); it != read.end()) {
        put(it->second);
        read.erase(it);
      } else {
        json c = m;
        c["schema"] = kCellSchema;
        c["status"] = "missing";
        c["error"] = "no result: the cell never finished (killed, or its task failed before it wrote one)";
        c["report"] = nullptr;
        c["method"] = nullptr;
        c["dir"] = dir;
        put(c);
      }
    }
    for (auto& [id, c] : read) put(c);  // cells of another suite version, not in the manifest
  }
  std::vector<json> out;
  for (const auto& id : order) out.push_back(by_id[id]);
  return out;
}

json reportFromCells(const std::vector<json>& run_cells, int threads) {
  const json* base = nullptr;
  for (const auto& c : run_cells)
    if (c.contains("report") && c["report"].is_object()) {
      base = &c;
      break;
    }
  const json& first = run_cells.front();
  json rep;
  if (base) {
    rep = (*base)["report"];
  } else {
    const json& rc = first["config"]["run"];
    rep = {{"schema", kReportSchema},
           {"run", {{"name", first["run"]}, {"scene", rc.value("scene", "").empty() ? json(nullptr) : rc["scene"]},
                    {"dataset", rc.value("dataset", "").empty() ? json(nullptr) : rc["dataset"]},
                    {"frames", rc.value("frames", -1) > 0 ? rc["frames"] : json(nullptr)}, {"frames_read", 0}, {"noise", rc["noise"]},
                    {"seed", rc["seed"]}, {"camera", nullptr}}},
           {"context", reportContext(threads)},
           {"sensor", {{"frame_ms_median", nullptr}, {"frame_ms_p95", nullptr}, {"total_s", 0.0}, {"frame_ms", json::array()}}}};
  }
  json methods = json::object(), cells = json::array(), errors = json::array();
  std::string status = "ok";
  for (const auto& c : run_cells) {
    const std::string st = c.value("status", "failed");
    const std::string label = c["label"];
    cells.push_back({{"id", c["id"]}, {"label", label}, {"status", st}});
    if (st == "interrupted") status = "interrupted";
    else if (st != "ok" && status == "ok") status = "failed";
    if (c.contains("error") && c["error"].is_string()) errors.push_back(label + ": " + c["error"].get<std::string>());
    if (c.contains("method") && c["method"].is_object()) {
      methods[label] = c["method"];
      continue;
    }
    json summary = json::object();
    for (const char* k : {"vertices", "faces", "voxels", "map_bytes", "index_bytes", "frame_ms_median", "frame_ms_p95", "total_s", "mesh_file"})
      summary[k] = nullptr;
    methods[label] = {{"method", c["config"]["method"]}, {"params", c["config"]["params"]}, {"status", st},
                      {"error", c.value("error", json(nullptr))}, {"frames", json::array()}, {"summary", summary}};
  }
  rep["methods"] = methods;
  // Each cell's own pictures (cells of one run may come from passes of their own: an isolated cell,
  // a rerun of some): the panels of every label from the pass that ran it.
  for (const auto& c : run_cells) {
    const std::string label = c["label"];
    if (!c.contains("report") || !c["report"].is_object() || !c["report"].contains("pictures")) continue;
    const json& pics = c["report"]["pictures"];
    if (!pics.is_object() || !pics.value("enabled", false) || !pics.contains("panels") || !pics["panels"].contains(label)) continue;
    if (!rep.contains("pictures") || !rep["pictures"].is_object() || !rep["pictures"].value("enabled", false)) {
      json p = pics;
      p["panels"] = json::object();
      rep["pictures"] = p;
    }
    rep["pictures"]["panels"][label] = pics["panels"][label];
  }
  rep["cells"] = cells;
  rep["status"] = status;
  if (status != "ok") {
    std::string e;
    for (const auto& x : errors) e += (e.empty() ? "" : "; ") + x.get<std::string>();
    rep["error"] = e.empty() ? std::string("a cell did not finish") : e;
  } else {
    rep.erase("error");
  }
  return rep;
}

namespace {

std::string csvField(const json& v) {
  std::string s;
  if (v.is_null()) return "";
  if (v.is_string()) s = v.get<std::string>();
  else if (v.is_number_float()) {
    std::ostringstream o;
    o.precision(9);
    o << v.get<double>();
    s = o.str();
  } else s = v.dump();
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string q = "\"";
  for (char ch : s) q += ch == '"' ? std::string("\"\"") : std::string(1, ch);
  return q + "\"";
}

// The figures of one cell, by column name.
std::vector<std::pair<std::string, json>> figures(const json& c) {
  std::vector<std::pair<std::string, json>> f;
  const json none;
  const json& m = c.contains("method") && c["method"].is_object() ? c["method"] : none;
  const json& s = m.is_object() ? m["summary"] : none;
  auto get = [](const json& o, const char* k) { return o.is_object() && o.contains(k) ? o[k] : json(nullptr); };
  auto mb = [&](const char* k) {
    const json v = get(s, k);
    return v.is_number() ? json(v.get<double>() / (1024.0 * 1024.0)) : json(nullptr);
  };
  f.emplace_back("faces", get(s, "faces"));
  f.emplace_back("vertices", get(s, "vertices"));
  f.emplace_back("voxels", get(s, "voxels"));
  f.emplace_back("nodes", get(s, "nodes"));
  f.emplace_back("map_mb", mb("map_bytes"));
  f.emplace_back("index_mb", mb("index_bytes"));
  f.emplace_back("frame_ms_median", get(s, "frame_ms_median"));
  f.emplace_back("frame_ms_p95", get(s, "frame_ms_p95"));
  f.emplace_back("method_s", get(s, "total_s"));
  f.emplace_back("frames_done", get(s, "frames_done"));
  f.emplace_back("crack_pixels_median", get(s, "crack_pixels_median"));
  const json q = get(s, "quality");
  const std::vector<double> taus = c["config"]["run"]["quality"].value("taus_m", std::vector<double>{0.01, 0.05});
  for (std::size_t t = 0; t < taus.size(); ++t) {
    const std::string cm = csvField(json(taus[t] * 100.0)) + "cm";
    const json pt = q.is_object() && q.contains("per_tau") && t < q["per_tau"].size() ? q["per_tau"][t] : json(nullptr);
    for (const char* k : {"fscore", "precision", "recall"}) f.emplace_back(std::string(k) + "_" + cm, get(pt, k));
  }
  auto mm = [&](const json& v) { return v.is_number() ? json(v.get<double>() * 1000.0) : json(nullptr); };
  f.emplace_back("accuracy_median_mm", mm(get(get(q, "accuracy"), "median_m")));
  f.emplace_back("completeness_median_mm", mm(get(get(q, "completeness"), "median_m")));
  f.emplace_back("chamfer_l1_mm", mm(get(q, "chamfer_l1_m")));
  return f;
}

}  // namespace

std::string resultsCsv(const std::vector<json>& cells) {
  // Parameter columns: every parameter any cell gives, as "param.<name>".
  std::set<std::string> params;
  for (const auto& c : cells)
    for (auto it = c["config"]["params"].begin(); it != c["config"]["params"].end(); ++it) params.insert(it.key());
  std::ostringstream out;
  const std::vector<std::string> lead = {"cell_id", "run", "run_base", "rep", "scene", "dataset", "noise", "frames", "seed",
                                         "label", "label_base", "method", "status"};
  std::vector<std::string> header = lead;
  for (const auto& p : params) header.push_back("param." + p);
  if (!cells.empty())
    for (const auto& [k, v] : figures(cells.front())) header.push_back(k);
  for (const char* k : {"git_sha", "compiler", "build_type", "cpu", "threads", "error"}) header.push_back(k);
  for (std::size_t i = 0; i < header.size(); ++i) out << (i ? "," : "") << csvField(json(header[i]));
  out << "\n";
  for (const auto& c : cells) {
    const json& rc = c["config"]["run"];
    std::vector<json> row = {c["id"], c["run"], c.value("run_base", json(nullptr)), c.value("rep", json(nullptr)), rc["scene"],
                             rc["dataset"], rc["noise"], rc["frames"], rc["seed"], c["label"], c.value("label_base", json(nullptr)),
                             c["config"]["method"], c.value("status", "")};
    for (const auto& p : params) row.push_back(c["config"]["params"].contains(p) ? c["config"]["params"][p] : json(nullptr));
    for (const auto& [k, v] : figures(c)) row.push_back(v);
    const json ctx = c.contains("report") && c["report"].is_object() ? c["report"].value("context", json::object()) : json::object();
    for (const char* k : {"git_sha", "compiler", "build_type", "cpu", "threads"}) row.push_back(ctx.value(k, json(nullptr)));
    row.push_back(c.value("error", json(nullptr)));
    for (std::size_t i = 0; i < row.size(); ++i) out << (i ? "," : "") << csvField(row[i]);
    out << "\n";
  }
  return out.str();
}

int mergeResults(const std::vector<std::string>& dirs, const std::string& out_dir, const MergeOptions& opt) {
  const std::vector<json> cells = collectCells(dirs);
  if (cells.empty())
    throw IoError(joinNames(dirs) + ": no cells to merge (expected <DIR>/cells/*.json, written by mabdi-bench run or its Slurm tasks)");
  fs::create_directories(out_dir);
  // By run, in the order of their first cell.
  std::vector<std::string> run_order;
  std::map<std::string, std::vector<json>> by_run;
  for (const auto& c : cells) {
    const std::string run = c["run"];
    if (!by_run.count(run)) run_order.push_back(run);
    by_run[run].push_back(c);
  }
  json runs = json::array();
  std::map<std::string, int> counts;
  for (const auto& c : cells) ++counts[c.value("status", "failed")];
  for (const auto& name : run_order) {
    json rep = reportFromCells(by_run[name], opt.threads);
    // Meshes stay where their cells wrote them: a merge into another folder names them from there.
    for (auto it = rep["methods"].begin(); it != rep["methods"].end(); ++it) {
      json& mf = it.value()["summary"]["mesh_file"];
      const auto src = std::find_if(by_run[name].begin(), by_run[name].end(), [&](const json& c) { return c["label"] == it.key(); });
      if (!mf.is_string() || src == by_run[name].end()) continue;
      const fs::path from = fs::absolute(fs::path((*src)["dir"].get<std::string>()) / name / mf.get<std::string>());
      const fs::path to_dir = fs::absolute(fs::path(out_dir) / name);
      if (from.parent_path().lexically_normal() != to_dir.lexically_normal()) mf = from.lexically_relative(to_dir).string();
    }
    const fs::path d = fs::path(out_dir) / name;
    fs::create_directories(d);
    writeJsonFileAtomic((d / "report.json").string(), rep);
    runs.push_back(summarizeReport(rep));
  }
  std::string suite = "merged";
  if (pathExists(fs::path(dirs.front()) / "cells.json")) suite = readJsonFile((fs::path(dirs.front()) / "cells.json").string()).value("suite", suite);
  json summary = {{"schema", kSummarySchema},
                  {"suite", suite},
                  {"context", reportContext(opt.threads > 0 ? opt.threads : static_cast<int>(std::thread::hardware_concurrency()))},
                  {"merged_from", dirs},
                  {"cells", {{"total", cells.size()}, {"by_status", counts}}},
                  {"runs", runs}};
  if (opt.interrupted_by_signal) summary["interrupted_by_signal"] = opt.interrupted_by_signal;
  const std::string summary_path = (fs::path(out_dir) / "summary.json").string();
  writeJsonFileAtomic(summary_path, summary);
  const std::string csv = resultsCsv(cells);
  writeFileAtomic((fs::path(out_dir) / "results.csv").string(), [&](std::ostream& o) { o << csv; });
  if (opt.plots) {
    const auto t0 = std::chrono::steady_clock::now();
    drawPlots(out_dir, true);
    runPythonTool("plot_sweep.py", out_dir, true);
    runPythonTool("report_html.py", out_dir, true);
    summary["plots_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    writeJsonFileAtomic(summary_path, summary);
  }
  if (opt.print_table) {
    std::cout << formatTable(summary);
    std::cout << "cells: " << cells.size();
    for (const auto& [st, n] : counts) std::cout << ", " << n << " " << st;
    std::cout << "\nresults: " << out_dir << "\n";
    const fs::path html = fs::absolute(fs::path(out_dir) / "index.html");
    if (pathExists(html)) std::cout << "open " << html.lexically_normal().string() << "\n";
  }
  return counts["ok"] == static_cast<int>(cells.size()) ? 0 : 1;
}

}  // namespace mabdi
