// The plugin ABI (mabdi_bench/plugin.h, plugin/plugin_host.hpp): refusals with clear messages, the
// schema's checks, the append round trip through the ABI (the built-in's counts and PLY bytes
// exactly), the cell lock, and the helpers of isolation. The plugins are tests/plugins/.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/hash.hpp"
#include "core/json_util.hpp"
#include "harness/sweep/cells.hpp"
#include "harness/run/isolate.hpp"
#include "harness/config/registry.hpp"
#include "harness/run/runner.hpp"
#include "harness/config/suite.hpp"
#include "plugin/plugin_host.hpp"
#include "test_util.hpp"

using namespace mabdi;
namespace fs = std::filesystem;

namespace {
const std::string kData = MABDI_TEST_DATA_DIR;
const std::string kPlugins = MABDI_TEST_PLUGIN_DIR;
std::string plugin(const std::string& name) { return kPlugins + "/libmabdi_" + name + ".so"; }

template <class E, class F>
std::string messageOf(F&& f) {
  try {
    f();
  } catch (const E& e) {
    return e.what();
  } catch (const std::exception& e) {
    return std::string("WRONG EXCEPTION TYPE: ") + e.what();
  }
  return "NO EXCEPTION";
}

std::string readBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}
}  // namespace

TEST(PluginAbi, AWrongVersionIsRefusedNamingBothVersions) {
  const std::string m = messageOf<ConfigError>([] { loadPlugin(plugin("wrong_abi")); });
  EXPECT_NE(m.find("libmabdi_wrong_abi.so"), std::string::npos) << m;
  EXPECT_NE(m.find("ABI version is 2"), std::string::npos) << m;
  EXPECT_NE(m.find("knows ABI version 1"), std::string::npos) << m;
  EXPECT_EQ(findPluginMethod("from_the_future"), nullptr);
}

TEST(PluginAbi, AMissingFileAndAFileWithoutTheEntryAreClearErrors) {
  std::string m = messageOf<IoError>([] { loadPlugin("/no/such/libmabdi_x.so"); });
  EXPECT_NE(m.find("/no/such/libmabdi_x.so: plugin not found"), std::string::npos) << m;
  m = messageOf<IoError>([] { resolvePluginPath("no_such_plugin_name", ""); });
  EXPECT_NE(m.find("libmabdi_no_such_plugin_name.so"), std::string::npos) << m;
  m = messageOf<ConfigError>([] { loadPlugin(plugin("no_entry")); });
  EXPECT_NE(m.find("libmabdi_no_entry.so: no symbol 'mabdi_bench_plugin'"), std::string::npos) << m;
  // A file that is not a shared library at all.
  const std::string dir = test::tempDir("plugin_garbage");
  test::writeText(dir + "/libmabdi_garbage.so", "not an ELF file");
  m = messageOf<IoError>([&] { loadPlugin(dir + "/libmabdi_garbage.so"); });
  EXPECT_NE(m.find("cannot be loaded as a plugin"), std::string::npos) << m;
}

TEST(PluginAbi, TheSchemaChecksNamesTypesAndRangesAndFillsTheDefaults) {
  EXPECT_EQ(loadPlugin(plugin("faulty")), (std::vector<std::string>{"segfault_at", "loop_at", "abort_at"}));
  const PluginMethodInfo* info = findPluginMethod("segfault_at");
  ASSERT_NE(info, nullptr);
  EXPECT_EQ(info->file_hash, [] {
    Hasher h;
    h.addFile(fs::canonical(plugin("faulty")).string());
    return h.hex();
  }());
  EXPECT_EQ(completePluginParams(*info, json::object(), "s.json"), json({{"frame", 3}}));
  EXPECT_EQ(completePluginParams(*info, json({{"frame", 7}}), "s.json"), json({{"frame", 7}}));
  std::string m = messageOf<ConfigError>([&] { completePluginParams(*info, json({{"frames", 7}}), "s.json"); });
  EXPECT_NE(m.find("s.json: methods.segfault_at: field 'frames'"), std::string::npos) << m;
  EXPECT_NE(m.find("one of: frame"), std::string::npos) << m;
  m = messageOf<ConfigError>([&] { completePluginParams(*info, json({{"frame", "three"}}), "s.json"); });
  EXPECT_NE(m.find("an integer"), std::string::npos) << m;
  m = messageOf<ConfigError>([&] { completePluginParams(*info, json({{"frame", -1}}), "s.json"); });
  EXPECT_NE(m.find(">= 0"), std::string::npos) << m;
  // The plugin's own check, in create().
  m = messageOf<ConfigError>([&] { makeMapper("segfault_at", json({{"frame", 200000}}), "s.json"); });
  EXPECT_NE(m.find("refused its parameters: frame 200000 is past any run"), std::string::npos) << m;
  // Its methods join the built-ins' names, and a built-in's name stays the built-in's.
  const auto names = mapperNames();
  EXPECT_NE(std::find(names.begin(), names.end(), "loop_at"), names.end());
  EXPECT_TRUE(isPluginMethod("loop_at"));
  EXPECT_FALSE(isPluginMethod("append"));
}

TEST(PluginAbi, BadSchemasAreRefusedNamingTheField) {
  EXPECT_NE(messageOf<ConfigError>([] { detail::parseSchema("{\"a\": {\"type\": \"float\", \"default\": 1}}", "p.so"); }).find("a.type"),
            std::string::npos);
  EXPECT_NE(messageOf<ConfigError>([] { detail::parseSchema("{\"a\": {\"type\": \"number\"}}", "p.so"); }).find("field 'params_schema.a'"),
            std::string::npos);
  EXPECT_NE(messageOf<ConfigError>([] { detail::parseSchema("{\"a\": {\"type\": \"number\", \"default\": 5, \"maximum\": 1}}", "p.so"); })
                .find("the schema's own default"),
            std::string::npos);
  EXPECT_NE(messageOf<ConfigError>([] { detail::parseSchema("not json", "p.so"); }).find("not JSON"), std::string::npos);
  EXPECT_EQ(detail::parseSchema("{\"s\": {\"type\": \"string\", \"default\": \"a\", \"enum\": [\"a\", \"b\"]}}", "p.so").front().enum_values,
            (std::vector<std::string>{"a", "b"}));
}

TEST(PluginAbi, TheAppendRoundTripGivesTheBuiltinsCountsAndPlyBytes) {
  const std::string dir = test::tempDir("plugin_round_trip");
  fs::copy_file(kData + "/tiny_scene.json", dir + "/scene.json");
  test::writeText(dir + "/s.json", R"({"name": "rt", "plugins": [")" + plugin("append_abi") + R"("],
    "quality": {"max_samples": 2000, "max_reference": 2000}, "render": {"enabled": false},
    "methods": {"append": {}, "append_abi": {}},
    "runs": [{"name": "r", "scene": "scene.json", "frames": 4, "noise": "kinect", "seed": 3}]})");
  const SuiteSpec s = loadSuite(dir + "/s.json");
  EXPECT_EQ(s.plugins, std::vector<std::string>{fs::canonical(plugin("append_abi")).string()});
  RunOptions o;
  o.out_dir = dir + "/out";
  o.plots = false;
  o.no_isolate = true;  // in this process: the test reads its report
  testing::internal::CaptureStdout();
  ASSERT_EQ(runSuite(s, o), 0);
  testing::internal::GetCapturedStdout();
  const json rep = readJsonFile(dir + "/out/r/report.json");
  const json& a = rep["methods"]["append"];
  const json& b = rep["methods"]["append_abi"];
  ASSERT_EQ(a["status"], "ok");
  ASSERT_EQ(b["status"], "ok") << b["error"];
  ASSERT_EQ(a["frames"].size(), 4u);
  ASSERT_EQ(b["frames"].size(), 4u);
  for (std::size_t k = 0; k < 4; ++k)
    for (const char* f : {"vertices", "faces", "voxels", "map_bytes", "index_bytes"}) EXPECT_EQ(a["frames"][k][f], b["frames"][k][f]) << f << " frame " << k;
  EXPECT_GT(a["frames"][3]["faces"].get<int>(), 1000);
  EXPECT_EQ(a["summary"]["quality"]["per_tau"], b["summary"]["quality"]["per_tau"]);
  const std::string pa = readBytes(dir + "/out/r/append.ply"), pb = readBytes(dir + "/out/r/append_abi.ply");
  EXPECT_GT(pa.size(), 10000u);
  EXPECT_TRUE(pa == pb) << "the PLY files differ: " << pa.size() << " and " << pb.size() << " bytes";
  // The stage times came through the ABI under the built-in's names.
  EXPECT_EQ(a["frames"][0]["stages_ms"].size(), b["frames"][0]["stages_ms"].size());
}

TEST(PluginAbi, ACellOfAPluginMethodIsIsolatedByDefaultAndItsKeyHashesThePlugin) {
  loadPlugin(plugin("faulty"));
  const std::string dir = test::tempDir("plugin_cells");
  fs::copy_file(kData + "/tiny_scene.json", dir + "/scene.json");
  test::writeText(dir + "/s.json", R"({"name": "c", "plugins": [")" + plugin("faulty") + R"("],
    "methods": {"append": {}, "segfault_at": {"frame": 2}},
    "runs": [{"name": "r", "scene": "scene.json", "frames": 2}]})");
  const SuiteSpec s = loadSuite(dir + "/s.json");
  const std::vector<Cell> cells = listCells(s);
  ASSERT_EQ(cells.size(), 2u);
  RunOptions o;
  EXPECT_FALSE(isolatedCell(s.runs[0], cells[0], o));
  EXPECT_TRUE(isolatedCell(s.runs[0], cells[1], o));
  o.no_isolate = true;
  EXPECT_FALSE(isolatedCell(s.runs[0], cells[1], o));
  o.no_isolate = false;
  o.isolate = true;
  EXPECT_TRUE(isolatedCell(s.runs[0], cells[0], o));
  o.progress_fd = 3;  // the child itself
  EXPECT_FALSE(isolatedCell(s.runs[0], cells[1], o));
  // The same configuration without the plugin's field in the key: another key, the same id.
  Cell plain = cells[1];
  EXPECT_EQ(plain.id, Hasher().add(cellConfig(s.runs[0], s.runs[0].methods[1]).dump()).hex(12));
}

TEST(CellLock, OneHolderAtATimeAndNoFileLeftBehind) {
  const std::string dir = test::tempDir("cell_lock");
  auto a = CellLock::tryAcquire(dir, "abc");
  ASSERT_TRUE(a);
  EXPECT_TRUE(fs::exists(cellLockPath(dir, "abc")));
  // flock locks belong to an open file: a second open in this process is refused as another's is.
  EXPECT_FALSE(CellLock::tryAcquire(dir, "abc"));
  EXPECT_TRUE(CellLock::tryAcquire(dir, "other"));
  a.reset();
  EXPECT_FALSE(fs::exists(cellLockPath(dir, "abc")));
  auto b = CellLock::tryAcquire(dir, "abc");
  EXPECT_TRUE(b);
  b.reset();
  EXPECT_FALSE(fs::exists(dir + "/cells/.locks"));
}

TEST(Isolate, TheFrameReachedAndTheTemporariesOfAProcess) {
  EXPECT_EQ(detail::frameReached("3"), "in frame 3 (frames 0-2 integrated)");
  EXPECT_EQ(detail::frameReached("0"), "in frame 0 (no frame integrated)");
  EXPECT_NE(detail::frameReached("").find("before its first frame"), std::string::npos);
  const std::string dir = test::tempDir("isolate_tmp");
  fs::create_directories(dir + "/cells");
  fs::create_directories(dir + "/r/renders");
  for (const char* f : {"/cells/x.json.4242.tmp", "/r/renders/a.png.4242.tmp", "/cells.4242.tmp.json", "/r/keep.json",
                        "/r/m.ply.4243.tmp"})
    test::writeText(dir + f, "x");
  EXPECT_EQ(detail::removeTemporariesOf(dir, "r", 4242), 3);
  EXPECT_TRUE(fs::exists(dir + "/r/keep.json"));
  EXPECT_TRUE(fs::exists(dir + "/r/m.ply.4243.tmp"));  // another process's
  EXPECT_EQ(temporaryPath("/a/b.json"), "/a/b.json." + std::to_string(getpid()) + ".tmp");
}
