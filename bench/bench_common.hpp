#pragma once
// Pre-rendered frame sequences for the microbenchmarks: every benchmark walks a sequence, never
// one frame repeated (a second MABDI pass over the same frame is a no-op).
#include <benchmark/benchmark.h>

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "scene/scene.hpp"
#include "sensor/depth_sensor.hpp"

namespace mabdi::bench {

struct Sequence {
  SceneSpec spec;
  std::vector<Frame> frames;
};

/// The thesis' bunnies run: 640x480, the reference helix, z-buffer noise, seed 1.
inline const Sequence& bunniesSequence(int n = 50) {
  static Sequence seq = [n] {
    Sequence s;
    s.spec = loadScene("bunnies");
    SimScene scene(s.spec, n);
    const auto poses = s.spec.poses(n);
    NoiseParams np;
    np.model = NoiseModel::kZBuffer;
    DepthSensor sensor(scene.rays(), s.spec.K, np, 1);
    for (int k = 0; k < n; ++k) {
      scene.setFrame(k);
      s.frames.push_back(sensor.capture(k, poses[k]));
    }
    return s;
  }();
  return seq;
}

/// One frame of a method per iteration: each integrates the next frame of the sequence (then
/// `each(mapper)`, timed too); at the end of the sequence a fresh mapper is built outside the timed
/// region. Returns the number of frames integrated.
template <class M, class Each>
std::size_t walkSequence(benchmark::State& state, const std::function<std::unique_ptr<M>()>& make, Each&& each) {
  const auto& seq = bunniesSequence();
  std::unique_ptr<M> m = make();
  std::size_t k = 0, i = 0;
  for (auto _ : state) {
    if (i == seq.frames.size()) {
      state.PauseTiming();
      m = make();
      i = 0;
      state.ResumeTiming();
    }
    benchmark::DoNotOptimize(m->integrate(seq.frames[i]));
    each(*m);
    ++i;
    ++k;
  }
  return k;
}

/// Runs the registered benchmarks with their repetitions interleaved in a random order unless the
/// command line says otherwise, so that the heap's and the page cache's state late in the run does
/// not fall on one side of a ratio. Returns main's exit status.
inline int runInterleaved(int argc, char** argv) {
  std::vector<char*> args(argv, argv + argc);
  std::string interleave = "--benchmark_enable_random_interleaving=true";
  bool given = false;
  for (int i = 1; i < argc; ++i) given |= std::string(argv[i]).rfind("--benchmark_enable_random_interleaving", 0) == 0;
  if (!given) args.insert(args.begin() + 1, interleave.data());
  int n = static_cast<int>(args.size());
  benchmark::Initialize(&n, args.data());
  if (benchmark::ReportUnrecognizedArguments(n, args.data())) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}

}  // namespace mabdi::bench
