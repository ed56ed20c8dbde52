// Sensor render speed: 640x480 frames of the three-bunny scene along the reference helix.
#include <benchmark/benchmark.h>

#include "scene/scene.hpp"
#include "sensor/depth_sensor.hpp"

using namespace mabdi;

static void BM_SensorRenderBunnies(benchmark::State& state) {
  const SceneSpec spec = loadScene("bunnies");
  SimScene scene(spec, 50);
  const auto poses = spec.poses(50);
  NoiseParams np;
  np.model = state.range(0) ? NoiseModel::kZBuffer : NoiseModel::kNone;
  DepthSensor sensor(scene.rays(), spec.K, np, 1);
  std::size_t k = 0, valid = 0;
  for (auto _ : state) {
    const Frame f = sensor.capture(static_cast<int>(k), poses[k % poses.size()]);
    valid += f.depth.countValid();
    benchmark::DoNotOptimize(f.depth.depth_m.data());
    ++k;
  }
  state.counters["rays_per_s"] = benchmark::Counter(static_cast<double>(k) * spec.K.numPixels(), benchmark::Counter::kIsRate);
  state.counters["valid_px"] = static_cast<double>(valid) / std::max<std::size_t>(k, 1);
}
BENCHMARK(BM_SensorRenderBunnies)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();
