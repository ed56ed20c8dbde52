// The Python path's cost (src/python/host): a Python method that only counts pixels against the
// same count in C++, frame by frame on the bunnies sequence, each frame followed by stats() as the
// harness does. The floors: a method that does nothing, in C++ and in Python (CountOnly reads
// frame.depth_m.size): their difference is what a frame's crossing into Python and back costs.
// Medians of the repetitions; the repetitions interleaved in a random order.
#include <benchmark/benchmark.h>

#include <functional>
#include <string>
#include <vector>

#include "bench_common.hpp"
#include "harness/config/registry.hpp"
#include "python/host/python_methods.hpp"

using namespace mabdi;
using namespace mabdi::bench;

namespace {

// The C++ twin of tests/python/count_pixels.py's CountPixels (min_depth_m 0).
class CountPixelsCpp : public Mapper {
 public:
  explicit CountPixelsCpp(bool count) : count_(count) {}
  FrameResult integrate(const Frame& f) override {
    FrameResult r;
    if (count_) {
      std::size_t n = 0;
      for (float z : f.depth.depth_m) n += z > 0.0f;
      valid_ += n;
      r.counter("valid_px", static_cast<double>(n));
    } else {
      valid_ += f.depth.size();
    }
    ++frames_;
    return r;
  }
  MapStats stats() const override {
    MapStats s;
    s.vertices = valid_;
    s.faces = 0;
    s.map_bytes = 8 * frames_;
    return s;
  }
  TriangleMesh extractMesh() override { return {}; }
  void reset() override { valid_ = frames_ = 0; }
  std::string name() const override { return "count_pixels_cpp"; }
  json params() const override { return json::object(); }

 private:
  bool count_;
  std::size_t valid_ = 0, frames_ = 0;
};

std::string pyMethod(const std::string& cls) { return "python:" + std::string(MABDI_TEST_PYTHON_DIR) + "/count_pixels.py:" + cls; }

void frames(benchmark::State& state, const std::function<std::unique_ptr<Mapper>()>& make) {
  walkSequence<Mapper>(state, make, [](Mapper& m) { benchmark::DoNotOptimize(m.stats()); });
}

}  // namespace

static void BM_CountPixelsCpp(benchmark::State& state) {
  frames(state, [] { return std::make_unique<CountPixelsCpp>(true); });
}
static void BM_CountPixelsPython(benchmark::State& state) {
  frames(state, [] { return makeMapper(pyMethod("CountPixels"), json::object(), "bench"); });
}
static void BM_CallFloorCpp(benchmark::State& state) {
  frames(state, [] { return std::make_unique<CountPixelsCpp>(false); });
}
static void BM_CallFloorPython(benchmark::State& state) {
  frames(state, [] { return makeMapper(pyMethod("CountOnly"), json::object(), "bench"); });
}
// Each repetition is one whole sequence (50 frames) on a new mapper.
BENCHMARK(BM_CountPixelsCpp)->Unit(benchmark::kMicrosecond)->UseRealTime()->Iterations(50)->Repetitions(20)->ReportAggregatesOnly(true);
BENCHMARK(BM_CountPixelsPython)->Unit(benchmark::kMicrosecond)->UseRealTime()->Iterations(50)->Repetitions(20)->ReportAggregatesOnly(true);
BENCHMARK(BM_CallFloorCpp)->Unit(benchmark::kMicrosecond)->UseRealTime()->Iterations(50)->Repetitions(20)->ReportAggregatesOnly(true);
BENCHMARK(BM_CallFloorPython)->Unit(benchmark::kMicrosecond)->UseRealTime()->Iterations(50)->Repetitions(20)->ReportAggregatesOnly(true);

int main(int argc, char** argv) {
  registerPythonMethods();
  bunniesSequence();  // rendered before any benchmark's clock
  return runInterleaved(argc, argv);
}
