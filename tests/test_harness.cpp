#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>

#include "core/errors.hpp"
#include "core/json_util.hpp"
#include "harness/config/registry.hpp"
#include "harness/outputs/report.hpp"
#include "harness/run/runner.hpp"
#include "harness/config/suite.hpp"
#ifdef MABDI_WITH_PYTHON
#include "python/host/python_methods.hpp"
#endif
#include "test_util.hpp"

using namespace mabdi;
namespace fs = std::filesystem;

namespace {
const std::string kData = MABDI_TEST_DATA_DIR;

RunOptions options(const std::string& dir) {
  RunOptions o;
  o.out_dir = dir;
  o.plots = false;
  return o;
}

bool anyTmpFile(const std::string& dir) {
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.path().string().find(".tmp") != std::string::npos) return true;
  return false;
}

std::string suiteError(const std::string& text) {
  const std::string dir = test::tempDir("suite_err");
  test::writeText(dir + "/s.json", text);
  try {
    loadSuite(dir + "/s.json");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(Harness, TinySuiteRunsEndToEndAndMatchesTheSchema) {
  SuiteSpec suite = loadSuite(kData + "/tiny_suite.json");
  ASSERT_EQ(suite.runs.size(), 2u);
  const std::string dir = test::tempDir("tiny");
  EXPECT_EQ(runSuite(suite, options(dir)), 0);
  for (const char* run : {"static", "noisy"}) {
    const json rep = readJsonFile(dir + "/" + run + "/report.json");
    EXPECT_EQ(validateReport(rep), "") << run;
    EXPECT_EQ(rep["run"]["camera"]["width_px"], 64);
    for (const char* m : {"mabdi", "mabdi_sampled", "append", "tsdf"}) {
      const json& mj = rep["methods"][m];
      EXPECT_EQ(mj["status"], "ok") << m;
      EXPECT_EQ(mj["frames"].size(), rep["run"]["frames"].get<std::size_t>()) << m;
      EXPECT_TRUE(fs::exists(dir + "/" + run + "/" + m + ".ply")) << m;
      EXPECT_GT(mj["summary"]["faces"].get<double>(), 0) << m;
    }
    EXPECT_TRUE(rep["methods"]["mabdi"]["frames"][0]["voxels"].is_null());
    EXPECT_TRUE(rep["methods"]["tsdf"]["frames"][0]["faces"].is_null());  // no mesh before frame 2
    EXPECT_TRUE(rep["methods"]["tsdf"]["frames"][1]["faces"].is_number());
    EXPECT_GT(rep["methods"]["mabdi"]["frames"][0]["novel_pixels"].get<double>(), 0);
    EXPECT_EQ(rep["run"]["events"], json::array({2}));
    // Quality against the observed true surface, at both default taus.
    const json& q = rep["methods"]["tsdf"]["summary"]["quality"];
    ASSERT_TRUE(q.is_object());
    EXPECT_EQ(q["kind"], "ground_truth");
    EXPECT_EQ(q["per_tau"].size(), 2u);
    EXPECT_GT(q["per_tau"][1]["fscore"].get<double>(), 0.5);
    EXPECT_GT(rep["run"]["quality"]["reference_points"].get<double>(), 100);
  }
  const json summary = readJsonFile(dir + "/summary.json");
  EXPECT_EQ(summary["runs"].size(), 2u);
  EXPECT_FALSE(anyTmpFile(dir));
}

TEST(Harness, SameSuiteAndSeedGiveTheSameCounts) {
  SuiteSpec suite = loadSuite(kData + "/tiny_suite.json");
  SuiteOverrides o;
  o.runs = {"noisy"};
  applyOverrides(suite, o);
  const std::string a = test::tempDir("det_a"), b = test::tempDir("det_b");
  runSuite(suite, options(a));
  runSuite(suite, options(b));
  const json ra = readJsonFile(a + "/noisy/report.json"), rb = readJsonFile(b + "/noisy/report.json");
  for (const char* m : {"mabdi", "append", "tsdf"})
    for (std::size_t k = 0; k < ra["methods"][m]["frames"].size(); ++k) {
      EXPECT_EQ(ra["methods"][m]["frames"][k]["faces"], rb["methods"][m]["frames"][k]["faces"]) << m << k;
      EXPECT_EQ(ra["methods"][m]["frames"][k]["vertices"], rb["methods"][m]["frames"][k]["vertices"]) << m << k;
    }
}

TEST(Harness, OneAndTwoThreadsGiveIdenticalCountersAndPlyBytesForEveryMethod) {
  // The box of tiny_removed vanishes at frame 2 (adaptive MABDI removes it), at 160 x 120 pixels
  // so that the parallel loops split; kinect noise. Every per-frame figure that is not a time or
  // the process's memory, and every PLY byte, must match.
  const std::string dir = test::tempDir("threads");
  json scene = readJsonFile(kData + "/tiny_removed.json");
  scene["sensor"]["width_px"] = 160;
  scene["sensor"]["height_px"] = 120;
  writeJsonFileAtomic(dir + "/scene.json", scene);
  test::writeText(dir + "/suite.json", R"({"name": "threads",
    "methods": {"mabdi": {"units": "zbuffer"}, "mabdi_adaptive": {"method": "mabdi", "removal.method": "immediate"},
                "mabdi_sampled_qem": {"method": "mabdi", "removal.method": "immediate", "triangulate.method": "sampled", "adapt.method": "qem"},
                "append": {}, "tsdf": {"voxel_size_m": 0.04, "extract_every": 2}},
    "runs": [{"name": "r", "scene": "scene.json", "frames": 5, "noise": "kinect", "seed": 7, "quality": {"enabled": false},
              "render": {"enabled": false}}]})");
  const SuiteSpec suite = loadSuite(dir + "/suite.json");
  json reports[2];
  for (int threads : {1, 2}) {
    RunOptions opt = options(dir + "/t" + std::to_string(threads));
    opt.threads = threads;
    ASSERT_EQ(runSuite(suite, opt), 0);
    reports[threads - 1] = readJsonFile(opt.out_dir + "/r/report.json");
  }
  auto isTiming = [](const std::string& k) {
    // index_bytes too: Embree's build blocks are allocated per worker thread.
    return k == "rss_bytes" || k == "index_bytes" || k == "stages_ms" || (k.size() > 3 && k.compare(k.size() - 3, 3, "_ms") == 0);
  };
  for (const char* m : {"mabdi", "mabdi_adaptive", "mabdi_sampled_qem", "append", "tsdf"}) {
    const json& a = reports[0]["methods"][m]["frames"];
    const json& b = reports[1]["methods"][m]["frames"];
    ASSERT_EQ(a.size(), 5u) << m;
    ASSERT_EQ(b.size(), a.size()) << m;
    std::size_t compared = 0;
    for (std::size_t k = 0; k < a.size(); ++k)
      for (auto it = a[k].begin(); it != a[k].end(); ++it) {
        if (isTiming(it.key())) continue;
        EXPECT_EQ(it.value(), b[k].value(it.key(), json("missing"))) << m << " frame " << k << " " << it.key();
        ++compared;
      }
    EXPECT_GT(compared, 5u * 4) << m;
    const std::string ply = std::string(m) + ".ply";
    std::ifstream fa(dir + "/t1/r/" + ply, std::ios::binary), fb(dir + "/t2/r/" + ply, std::ios::binary);
    const std::string ba((std::istreambuf_iterator<char>(fa)), {}), bb((std::istreambuf_iterator<char>(fb)), {});
    EXPECT_GT(ba.size(), 1000u) << m;
    EXPECT_TRUE(ba == bb) << m << ": the PLY files differ";
  }
  EXPECT_GT(reports[0]["methods"]["mabdi_adaptive"]["frames"][2]["faces_removed"].get<double>(), 0);
}

TEST(Harness, ABrokenRunKeepsTheOthersAndFails) {
  const std::string dir = test::tempDir("broken");
  test::writeText(dir + "/suite.json", R"({"name": "b", "methods": {"mabdi": {}, "append": {}},
    "runs": [{"name": "bad", "scene": "missing_scene.json", "frames": 2},
             {"name": "good", "scene": ")" + kData + R"(/tiny_scene.json", "frames": 2}]})");
  const SuiteSpec suite = loadSuite(dir + "/suite.json");
  const std::string out = dir + "/out";
  EXPECT_NE(runSuite(suite, options(out)), 0);
  const json good = readJsonFile(out + "/good/report.json");
  EXPECT_EQ(validateReport(good), "");
  EXPECT_EQ(good["methods"]["mabdi"]["status"], "ok");
  const json bad = readJsonFile(out + "/bad/report.json");
  EXPECT_EQ(validateReport(bad), "");  // a run that never started still reports in the schema
  EXPECT_EQ(bad["status"], "failed");
  EXPECT_EQ(bad["run"]["frames_read"], 0);
  EXPECT_NE(bad["error"].get<std::string>().find("missing_scene.json"), std::string::npos);
  EXPECT_FALSE(anyTmpFile(out));
}

TEST(Report, TheValidatorRejectsEachKindOfBadReport) {
  const json good = json::parse(R"({
    "schema": "mabdi-bench.report/1", "status": "ok",
    "run": {"name": "r", "frames": 1, "noise": "none", "seed": 1, "camera": {}},
    "context": {"git_sha": "x", "compiler": "x", "build_type": "x", "threads": 1, "cpu": "x"},
    "sensor": {"frame_ms_median": 1.0},
    "methods": {"m": {"params": {}, "status": "ok", "error": null,
      "frames": [{"frame": 0, "map_bytes": 1, "index_bytes": 1, "rss_bytes": 1, "frame_ms": 1.0, "vertices": 3, "faces": 1,
                  "voxels": null, "stages_ms": {}}],
      "summary": {"vertices": 3, "faces": 1, "voxels": null, "map_bytes": 1, "index_bytes": 1, "frame_ms_median": 1.0,
                  "frame_ms_p95": 1.0, "total_s": 0.001, "mesh_file": "m.ply"}}}})");
  ASSERT_EQ(validateReport(good), "");
  const std::vector<std::pair<std::string, std::function<void(json&)>>> bad = {
      {"schema", [](json& r) { r.erase("schema"); }},
      {"schema", [](json& r) { r["schema"] = "mabdi-bench.report/0"; }},
      {"status", [](json& r) { r["status"] = "done"; }},
      {"status", [](json& r) { r.erase("status"); }},
      {"error", [](json& r) { r["error"] = 3; }},
      {"sensor", [](json& r) { r.erase("sensor"); }},
      {"frame_ms_median", [](json& r) { r["sensor"]["frame_ms_median"] = nullptr; }},
      {"camera", [](json& r) { r["run"].erase("camera"); }},
      {"name", [](json& r) { r["run"]["name"] = 5; }},
      {"cpu", [](json& r) { r["context"].erase("cpu"); }},
      {"params", [](json& r) { r["methods"]["m"]["params"] = "none"; }},
      {"status", [](json& r) { r["methods"]["m"]["status"] = "great"; }},
      {"in a run whose status is ok", [](json& r) {
         r["methods"]["m"]["status"] = "failed";
         r["methods"]["m"]["error"] = "x";
       }},
      {"without an error", [](json& r) {
         r["status"] = "failed";
         r["methods"]["m"]["status"] = "failed";
       }},
      {"error", [](json& r) { r["methods"]["m"]["error"] = 1; }},
      {"frame_ms", [](json& r) { r["methods"]["m"]["frames"][0].erase("frame_ms"); }},
      {"faces", [](json& r) { r["methods"]["m"]["frames"][0]["faces"] = "many"; }},
      {"stages_ms", [](json& r) { r["methods"]["m"]["frames"][0].erase("stages_ms"); }},
      {"is not frame 1", [](json& r) {
         json f = r["methods"]["m"]["frames"][0];
         f["frame"] = 2;
         r["methods"]["m"]["frames"].push_back(f);
       }},
      {"mesh_file", [](json& r) { r["methods"]["m"]["summary"].erase("mesh_file"); }},
      {"must say why", [](json& r) {
         r["status"] = "failed";
         r["methods"] = json::object();
       }},
  };
  for (const auto& [needle, corrupt] : bad) {
    json r = good;
    corrupt(r);
    const std::string why = validateReport(r);
    EXPECT_NE(why.find(needle), std::string::npos) << "expected a complaint about '" << needle << "', got '" << why << "'";
  }
}

TEST(Harness, MapBudgetStopsOneMethodAndKeepsItsFrames) {
  SuiteSpec suite = loadSuite(kData + "/tiny_suite.json");
  SuiteOverrides o;
  o.runs = {"static"};
  o.methods = {"mabdi", "append"};
  applyOverrides(suite, o);
  RunOptions opt = options(test::tempDir("budget"));
  // Map plus index bytes: MABDI's pass this at frame 1 (about 24 + 43 kB: Embree's copy of the map
  // and its BVHs count), append's stay below it (63 kB at frame 3, no index).
  opt.max_map_bytes = 64 * 1000;
  EXPECT_NE(runSuite(suite, opt), 0);
  const json rep = readJsonFile(opt.out_dir + "/static/report.json");
  EXPECT_EQ(validateReport(rep), "");
  const json& mabdi = rep["methods"]["mabdi"];
  EXPECT_EQ(mabdi["status"], "budget");
  EXPECT_NE(mabdi["error"].get<std::string>().find("--max-map-mb"), std::string::npos);
  EXPECT_EQ(mabdi["frames"].size(), 2u);  // the frames so far are kept, the last one over budget
  EXPECT_GT(mabdi["frames"][1]["index_bytes"].get<double>(), 0.0);
  EXPECT_TRUE(mabdi["summary"]["mesh_file"].is_null());
  EXPECT_EQ(rep["methods"]["append"]["status"], "ok");  // the other method went on
  EXPECT_EQ(rep["methods"]["append"]["frames"].size(), 4u);
}

TEST(Suite, GridsExpandMethodsIntoVariantsAndRunsIntoRuns) {
  const std::string dir = test::tempDir("grid");
  test::writeText(dir + "/s.json", R"({"name": "sw", "methods": {"tsdf": {"voxel_size_m": [0.02, 0.04], "truncation_vox": [3, 4]},
    "mabdi": {}}, "runs": [{"name": "r", "scene": "table", "frames": 2, "noise": ["none", "kinect"], "seed": 7}]})");
  const SuiteSpec s = loadSuite(dir + "/s.json");
  // Run fields: one run per value; method parameters: one variant per combination, in one run.
  ASSERT_EQ(s.runs.size(), 2u);
  EXPECT_EQ(s.runs[0].name, "r+noise=none");
  EXPECT_EQ(s.runs[1].name, "r+noise=kinect");
  EXPECT_EQ(s.runs[1].noise, "kinect");
  EXPECT_EQ(s.runs[1].swept, json({{"noise", "kinect"}}));
  const auto& ms = s.runs[1].methods;
  ASSERT_EQ(ms.size(), 5u);  // 2 x 2 TSDF variants and MABDI
  std::vector<std::string> labels;
  for (const auto& m : ms) labels.push_back(m.label);
  EXPECT_EQ(labels, (std::vector<std::string>{"mabdi", "tsdf+truncation_vox=3,voxel_size_m=0.02", "tsdf+truncation_vox=3,voxel_size_m=0.04",
                                              "tsdf+truncation_vox=4,voxel_size_m=0.02", "tsdf+truncation_vox=4,voxel_size_m=0.04"}));
  EXPECT_EQ(ms[2].params["voxel_size_m"], 0.04);
  EXPECT_EQ(ms[2].params["truncation_vox"], 3);
  EXPECT_EQ(ms[2].base_label, "tsdf");
  EXPECT_EQ(ms[2].swept, json({{"truncation_vox", 3}, {"voxel_size_m", 0.04}}));
  EXPECT_EQ(ms[0].label, "mabdi");
  EXPECT_EQ(ms[0].base_label, "mabdi");
  test::writeText(dir + "/empty.json", R"({"methods": {"tsdf": {"voxel_size_m": []}}, "runs": [{"name": "r", "scene": "table"}]})");
  EXPECT_THROW(loadSuite(dir + "/empty.json"), ConfigError);
}

TEST(Suite, RepetitionsRepeatEveryRunWithTheNextSeeds) {
  const std::string dir = test::tempDir("reps");
  test::writeText(dir + "/s.json", R"({"name": "rp", "repetitions": 3, "methods": {"mabdi": {}},
    "runs": [{"name": "r", "scene": "table", "frames": 2, "seed": 7}, {"name": "q", "scene": "table", "repetitions": 1}]})");
  SuiteSpec s = loadSuite(dir + "/s.json");
  ASSERT_EQ(s.runs.size(), 4u);
  EXPECT_EQ(s.runs[0].name, "r+rep=0");
  EXPECT_EQ(s.runs[2].name, "r+rep=2");
  EXPECT_EQ(s.runs[2].seed, 9u);
  EXPECT_EQ(s.runs[2].rep, 2);
  EXPECT_EQ(s.runs[3].name, "q");
  // --repetitions and --seed on the command line, and a list in --set: a grid too.
  SuiteOverrides o;
  o.repetitions = 2;
  o.seed = 100;
  o.sets = {"mabdi.classify.threshold_zbuf=[0.005,0.02]"};
  applyOverrides(s, o);
  ASSERT_EQ(s.runs.size(), 4u);
  EXPECT_EQ(s.runs[1].name, "r+rep=1");
  EXPECT_EQ(s.runs[1].seed, 101u);
  ASSERT_EQ(s.runs[1].methods.size(), 2u);
  EXPECT_EQ(s.runs[1].methods[1].label, "mabdi+classify.threshold_zbuf=0.02");
  EXPECT_EQ(s.runs[1].methods[1].params["classify.threshold_zbuf"], 0.02);
  test::writeText(dir + "/bad.json", R"({"repetitions": 0, "methods": {"mabdi": {}}, "runs": [{"name": "r", "scene": "table"}]})");
  EXPECT_THROW(loadSuite(dir + "/bad.json"), ConfigError);
}

TEST(Suite, ARunCanRunOnlySomeMethods) {
  const std::string dir = test::tempDir("only");
  test::writeText(dir + "/s.json", R"({"name": "o", "methods": {"tsdf": {}, "mabdi": {}, "append": {}},
    "runs": [{"name": "a", "scene": "table", "frames": 2, "only": ["mabdi", "tsdf"]}, {"name": "b", "scene": "table", "frames": 2}]})");
  const SuiteSpec s = loadSuite(dir + "/s.json");
  ASSERT_EQ(s.runs.size(), 2u);
  ASSERT_EQ(s.runs[0].methods.size(), 2u);
  EXPECT_EQ(s.runs[0].methods[0].label, "mabdi");
  EXPECT_EQ(s.runs[0].methods[1].label, "tsdf");
  EXPECT_EQ(s.runs[1].methods.size(), 3u);
  test::writeText(dir + "/bad.json", R"({"name": "o", "methods": {"tsdf": {}}, "runs": [{"name": "a", "scene": "table", "only": ["tdsf"]}]})");
  try {
    loadSuite(dir + "/bad.json");
    FAIL();
  } catch (const ConfigError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("bad.json"), std::string::npos) << m;
    EXPECT_NE(m.find("only"), std::string::npos) << m;
    EXPECT_NE(m.find("tdsf"), std::string::npos) << m;
  }
}

TEST(Suite, EveryBuiltinSuiteLoadsAndMakesItsMappers) {
  const auto names = builtinSuiteNames();
  for (const char* expected : {"adapt", "adaptive_static", "dynamic", "main", "sampled", "thesis", "tum_fr1_xyz"})
    EXPECT_NE(std::find(names.begin(), names.end(), expected), names.end()) << expected;
#ifdef MABDI_WITH_PYTHON
  static const bool registered = (registerPythonMethods(), true);
  (void)registered;
#endif
  for (const auto& name : names) {
#ifndef MABDI_WITH_PYTHON
    if (name == "peers") {  // its Open3D method is a Python class: a build without Python says so
      try {
        loadSuite(name);
        ADD_FAILURE() << "peers loaded without Python";
      } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("MABDI_BUILD_PYTHON=ON"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("open3d_tsdf"), std::string::npos) << e.what();
      }
      continue;
    }
#endif
    const SuiteSpec s = loadSuite(name);
    ASSERT_FALSE(s.runs.empty()) << name;
    for (const auto& m : s.runs[0].methods) EXPECT_NE(makeMapper(m.method, m.params), nullptr) << name << " " << m.label;
  }
}

TEST(Suite, OverridesFilterAndSetParameters) {
  SuiteSpec s = loadSuite("thesis");
  ASSERT_EQ(s.runs.size(), 3u);
  SuiteOverrides o;
  o.runs = {"table_static"};
  o.methods = {"mabdi", "tsdf"};
  o.frames = 3;
  o.seed = 9;
  o.sets = {"tsdf.voxel_size_m=0.05", "mabdi.units=metric"};
  applyOverrides(s, o);
  ASSERT_EQ(s.runs.size(), 1u);
  EXPECT_EQ(s.runs[0].frames, 3);
  EXPECT_EQ(s.runs[0].seed, 9u);
  ASSERT_EQ(s.runs[0].methods.size(), 2u);
  EXPECT_EQ(s.runs[0].methods[1].params["voxel_size_m"], 0.05);
  EXPECT_EQ(s.runs[0].methods[0].params["units"], "metric");
  SuiteOverrides bad;
  bad.sets = {"tsdf.voxel=1"};
  EXPECT_THROW(applyOverrides(s, bad), ConfigError);
  bad.sets = {"nonsense"};
  EXPECT_THROW(applyOverrides(s, bad), ConfigError);
}

TEST(Suite, BadSuiteFilesNameFileFieldAndForm) {
  std::string e = suiteError(R"({"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table"}], "extra": 1})");
  EXPECT_NE(e.find("s.json: field 'extra'"), std::string::npos) << e;
  EXPECT_NE(e.find("one of: name, description, plugins, methods, runs"), std::string::npos) << e;
  e = suiteError(R"({"methods": {"voxblox": {}}, "runs": [{"name": "a", "scene": "table"}]})");
  EXPECT_NE(e.find("methods.voxblox.method"), std::string::npos) << e;
  e = suiteError(R"({"methods": {"tsdf": {"voxel_size_m": -1}}, "runs": [{"name": "a", "scene": "table"}]})");
  EXPECT_NE(e.find("voxel_size_m"), std::string::npos) << e;
  EXPECT_NE(e.find("s.json"), std::string::npos) << e;
  e = suiteError(R"({"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "frames": 0}]})");
  EXPECT_NE(e.find("runs[0].frames"), std::string::npos) << e;
  e = suiteError(R"({"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": "table", "noise": "loud"}]})");
  EXPECT_NE(e.find("runs[0].noise"), std::string::npos) << e;
  e = suiteError(R"({"methods": {"mabdi": {}}, "runs": [{"name": "a"}]})");
  EXPECT_NE(e.find("exactly one of 'scene'"), std::string::npos) << e;
  e = suiteError("[1, 2]");
  EXPECT_NE(e.find("a JSON object"), std::string::npos) << e;
}

TEST(Suite, SensorModelsPoseErrorsAndTheNewRunFieldsAreChecked) {
  const std::string base = R"({"methods": {"mabdi": {}}, "runs": [)";
  std::string e = suiteError(base + R"({"name": "a", "dataset": "x", "sensor_model": "kinect2"}]})");
  EXPECT_NE(e.find("sensor_model"), std::string::npos) << e;
  EXPECT_NE(e.find("kinect_nguyen"), std::string::npos) << e;
  e = suiteError(base + R"({"name": "a", "dataset": "x", "pose_error": "3,a"}]})");
  EXPECT_NE(e.find("pose_error"), std::string::npos) << e;
  EXPECT_NE(e.find("T_MM,ROT_DEG"), std::string::npos) << e;
  e = suiteError(base + R"({"name": "a", "dataset": "x", "pose_error": {"model": "white", "t_mm": 3}}]})");
  EXPECT_NE(e.find("a recording's poses carry their own error"), std::string::npos) << e;
  e = suiteError(base + R"({"name": "a", "scene": "table", "pose_error": {"model": "brown"}}]})");
  EXPECT_NE(e.find("one of: white, walk"), std::string::npos) << e;
  e = suiteError(base + R"({"name": "a", "scene": "table", "noise": "structured_light", "structured_light": {"baseline": 1}}]})");
  EXPECT_NE(e.find("structured_light"), std::string::npos) << e;
  EXPECT_NE(e.find("disparity_constant"), std::string::npos) << e;  // the valid parameters are listed
  e = suiteError(base + R"({"name": "a", "scene": "table", "structured_light": {"max_angle_deg": 95}}]})");
  EXPECT_NE(e.find("max_angle_deg"), std::string::npos) << e;
  e = suiteError(base + R"({"name": "a", "scene": "table", "layers": {"stride_px": 0}}]})");
  EXPECT_NE(e.find("layers.stride_px"), std::string::npos) << e;
  e = suiteError(base + R"({"name": "a", "scene": "table", "quality": {"sigmas": [0]}}]})");
  EXPECT_NE(e.find("quality.sigmas"), std::string::npos) << e;
  e = suiteError(base + R"({"name": "a", "scene": "table", "stale_faces": {"distance_sigmas": -1}}]})");
  EXPECT_NE(e.find("distance_sigmas"), std::string::npos) << e;
  // A good one: a simulated run's pose error preset becomes white noise; a dataset's names its own.
  const std::string dir = test::tempDir("suite_sensing");
  {
    std::ofstream(dir + "/ok.json") << base << R"({"name": "a", "scene": "table", "pose_error": "mocap", "layers": true},
      {"name": "b", "dataset": "x", "sensor_model": "kinect", "pose_error": "2,0.1,5"}]})";
  }
  const SuiteSpec s = loadSuite(dir + "/ok.json");
  EXPECT_EQ(s.runs[0].pose_noise.model, "white");
  EXPECT_NEAR(s.runs[0].pose_noise.t_m, 0.003, 1e-12);
  EXPECT_TRUE(s.runs[0].layers);
  EXPECT_FALSE(s.runs[1].pose_noise.enabled());
  EXPECT_EQ(s.runs[1].sensor_model, "kinect");
  EXPECT_EQ(s.runs[1].pose_error, "2,0.1,5");
}

TEST(Suite, RunNamesAndLabelsCannotLeaveTheOutputFolder) {
  // A run name or a method label becomes a folder or file name under --out.
  const std::vector<std::pair<std::string, std::string>> bad = {
      {R"({"methods": {"mabdi": {}}, "runs": [{"name": "../../etc", "scene": "table"}]})", "runs[0].name"},
      {R"({"methods": {"mabdi": {}}, "runs": [{"name": "..", "scene": "table"}]})", "it names a folder"},
      {R"({"methods": {"mabdi": {}}, "runs": [{"name": "/dev/null", "scene": "table"}]})", "the character '/'"},
      {R"({"methods": {"mabdi": {}}, "runs": [{"name": "a b;rm -rf x", "scene": "table"}]})", "the character ' '"},
      {R"({"methods": {"mabdi": {}}, "runs": [{"name": "tab\there", "scene": "table"}]})", "code 9"},
      {R"({"methods": {"../../x": {"method": "mabdi"}}, "runs": [{"name": "a", "scene": "table"}]})", "methods.../../x"},
      {R"({"methods": {"": {"method": "mabdi"}}, "runs": [{"name": "a", "scene": "table"}]})", "it is empty"},
      {R"({"methods": {"mabdi": {"units": ["zbuffer", "x;y"]}}, "runs": [{"name": "a", "scene": "table"}]})",
       "the grid's label \"mabdi+units=x;y\""},
      {R"({"methods": {"mabdi": {}}, "runs": [{"name": "a", "scene": ["table", "x;y"]}]})", "the grid's run name \"a+scene=x;y\""},
  };
  for (const auto& [text, needle] : bad) {
    const std::string e = suiteError(text);
    EXPECT_NE(e.find(needle), std::string::npos) << text << " -> " << e;
    EXPECT_NE(e.find("letters, digits"), std::string::npos) << e;
  }
  EXPECT_EQ(fileNameProblem("bunnies_noise+noise=kinect,rep=2"), "");  // what grids make
  EXPECT_EQ(fileNameProblem("tsdf+truncation_vox=3,voxel_size_m=0.01"), "");
  EXPECT_EQ(suiteError(R"({"methods": {"mabdi-2": {"method": "mabdi"}}, "runs": [{"name": "a.b=c+d,e", "scene": "table"}]})"), "");
}

TEST(Report, PercentileAndTable) {
  EXPECT_DOUBLE_EQ(percentile({3, 1, 2}, 0.5), 2.0);
  EXPECT_DOUBLE_EQ(percentile({1, 2, 3, 4}, 0.5), 2.5);
  EXPECT_NEAR(percentile({0, 10}, 0.95), 9.5, 1e-12);
  EXPECT_DOUBLE_EQ(percentile({7}, 0.9), 7.0);
  EXPECT_DOUBLE_EQ(percentile({5, 1, 5, 1, 3}, 1.0), 5.0);
  // Order statistics without a sort give what interpolating the sorted values gives, bit for bit.
  std::vector<double> v;
  std::uint32_t x = 12345;
  for (int i = 0; i < 1001; ++i) {
    x = x * 1664525u + 1013904223u;
    v.push_back(static_cast<double>(x % 97) * 0.25);  // many ties
  }
  std::vector<double> sorted = v;
  std::sort(sorted.begin(), sorted.end());
  for (double q : {0.0, 0.1, 0.5, 0.9, 0.95, 0.999, 1.0}) {
    const double pos = q * (sorted.size() - 1);
    const auto lo = static_cast<std::size_t>(pos);
    const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
    EXPECT_EQ(percentile(v, q), sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo)) << q;
  }
  const json summary = {{"runs", json::array({{{"name", "r"}, {"methods", {{"mabdi", {{"status", "ok"}, {"faces", 10}, {"map_bytes", 1048576}, {"frame_ms_median", 1.5}, {"frame_ms_p95", 2.0}}}}}}})}};
  const std::string t = formatTable(summary);
  EXPECT_NE(t.find("mabdi"), std::string::npos);
  EXPECT_NE(t.find("1.0"), std::string::npos);
}

TEST(Harness, StaleFacesAreCountedAgainstTheSceneOfEachFrame) {
  const std::string dir = test::tempDir("stale");
  test::writeText(dir + "/s.json", R"({"name": "st", "quality": {"enabled": false}, "methods": {"mabdi": {}, "adaptive": {"method": "mabdi", "removal.method": "immediate",
      "removal.min_blob_px": 5, "classify.miss_is_free_space": true}},
    "runs": [{"name": "r", "scene": ")" + kData + R"(/tiny_removed.json", "frames": 5, "stale_faces": true}]})");
  const SuiteSpec suite = loadSuite(dir + "/s.json");
  RunOptions opt = options(dir + "/out");
  ASSERT_EQ(runSuite(suite, opt), 0);
  const json rep = readJsonFile(opt.out_dir + "/r/report.json");
  EXPECT_EQ(rep["run"]["stale_faces"]["enabled"], true);
  const auto& ref = rep["methods"]["mabdi"]["frames"];
  const auto& ada = rep["methods"]["adaptive"]["frames"];
  // Before the box vanishes (frames 0-1) its faces are on the scene of their frame: not stale;
  // once it has vanished, reference keeps them (stale), adaptive removes them.
  EXPECT_LT(ref[1]["stale_faces"].get<double>(), 5);
  EXPECT_GT(ref[4]["stale_faces"].get<double>(), 50);
  EXPECT_LT(ada[4]["stale_faces"].get<double>(), 0.2 * ref[4]["stale_faces"].get<double>());
  EXPECT_GT(ada[2]["faces_removed"].get<double>() + ada[3]["faces_removed"].get<double>(), 0);
  EXPECT_TRUE(ada[2].contains("pixels_removed"));
}

TEST(Harness, AnOutputFolderWithShellCharactersIsNeverRunByAShell) {
  // The plotter is started with an argument vector: quotes, ';', '$()' and spaces in --out are
  // bytes of a path, and the results land in that very folder.
  const std::string base = test::tempDir("inject");
  const std::string out = base + "/a b'; touch " + base + "/pwned; echo '$(touch " + base + "/pwned2)\"x";
  test::writeText(base + "/s.json", R"({"name": "i", "quality": {"enabled": false}, "methods": {"append": {}},
      "runs": [{"name": "r", "scene": ")" + kData + R"(/tiny_removed.json", "frames": 2}]})");
  RunOptions opt = options(out);
  opt.plots = true;
  ASSERT_EQ(runSuite(loadSuite(base + "/s.json"), opt), 0);
  EXPECT_FALSE(fs::exists(base + "/pwned"));
  EXPECT_FALSE(fs::exists(base + "/pwned2"));
  EXPECT_TRUE(fs::exists(out + "/r/report.json"));
  EXPECT_TRUE(fs::exists(out + "/r/mesh_progression.png"));  // the plotter got the folder intact
}
