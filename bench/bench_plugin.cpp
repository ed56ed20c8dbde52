// The plugin ABI's cost (mabdi_bench/plugin.h): the built-in append mapper against the same mapper
// behind the C ABI (tests/plugins/append_abi.cpp), frame by frame on the bunnies sequence, each
// frame followed by stats() as the harness does. The target: the ABI's per-frame overhead at most
// 1% of append's frame time, as the ratio of the medians of the repetitions. BM_AbiCallFloor is a
// method that does nothing behind the ABI: what a frame costs through it and no more.
#include <benchmark/benchmark.h>

#include <functional>
#include <string>
#include <vector>

#include "baselines/append_mapper.hpp"
#include "bench_common.hpp"
#include "harness/config/registry.hpp"
#include "plugin/plugin_host.hpp"

using namespace mabdi;
using namespace mabdi::bench;

namespace {
const std::string kPlugins = MABDI_TEST_PLUGIN_DIR;

void frames(benchmark::State& state, const std::function<std::unique_ptr<Mapper>()>& make) {
  walkSequence<Mapper>(state, make, [](Mapper& m) { benchmark::DoNotOptimize(m.stats()); });
}

std::unique_ptr<Mapper> viaPlugin(const std::string& file, const std::string& method, const json& params) {
  static bool loaded = [&] {
    loadPlugin(kPlugins + "/libmabdi_append_abi.so");
    loadPlugin(kPlugins + "/libmabdi_faulty.so");
    return true;
  }();
  (void)loaded, (void)file;
  return makeMapper(method, params, "bench");
}
}  // namespace

static void BM_AppendBuiltin(benchmark::State& state) {
  frames(state, [] { return std::make_unique<AppendMapper>(); });
}
static void BM_AppendThroughAbi(benchmark::State& state) {
  frames(state, [] { return viaPlugin("append_abi", "append_abi", json::object()); });
}
static void BM_AbiCallFloor(benchmark::State& state) {
  // faulty's segfault_at fails only at its frame: far past the sequence, it keeps one triangle.
  frames(state, [] { return viaPlugin("faulty", "segfault_at", json({{"frame", 100000}})); });
}
// Each repetition is one whole sequence (50 frames) on a new mapper; the repetitions of the three
// benchmarks run interleaved in a random order (on by default here), so that the heap's and the
// page cache's state late in the run does not fall on one side of the ratio.
BENCHMARK(BM_AppendBuiltin)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(50)->Repetitions(10)->ReportAggregatesOnly(true);
BENCHMARK(BM_AppendThroughAbi)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(50)->Repetitions(10)->ReportAggregatesOnly(true);
BENCHMARK(BM_AbiCallFloor)->Unit(benchmark::kMicrosecond)->UseRealTime()->Iterations(50)->Repetitions(10)->ReportAggregatesOnly(true);

int main(int argc, char** argv) {
  return runInterleaved(argc, argv);
}
