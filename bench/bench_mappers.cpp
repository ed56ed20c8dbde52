// Microbenchmarks of the MABDI steps and of one frame of each method, over the pre-rendered
// thesis bunnies sequence (640x480, z-buffer noise). Rates are reported as counters; run with
// --benchmark_out=FILE --benchmark_out_format=json for JSON.
#include <benchmark/benchmark.h>

#include <functional>
#include <memory>

#include "baselines/append_mapper.hpp"
#include "baselines/tsdf_mapper.hpp"
#include "bench_common.hpp"
#include "mabdi/mabdi_mapper.hpp"
#include "mabdi/steps.hpp"

using namespace mabdi;
using mabdi::bench::bunniesSequence;
using mabdi::bench::walkSequence;

namespace {

// The map grown over the whole sequence, in the mapper's own per-patch Embree layout.
const MabdiMapper& grownMap() {
  static std::unique_ptr<MabdiMapper> m = [] {
    auto mapper = std::make_unique<MabdiMapper>();
    for (const Frame& f : bunniesSequence().frames) mapper->integrate(f);
    return mapper;
  }();
  return *m;
}

void setPixelRate(benchmark::State& state, std::size_t frames) {
  const auto& K = bunniesSequence().spec.K;
  state.counters["pixels_per_s"] = benchmark::Counter(static_cast<double>(frames) * K.numPixels(), benchmark::Counter::kIsRate);
}

}  // namespace

static void BM_ExpectedDepthGrownMap(benchmark::State& state) {
  const auto& seq = bunniesSequence();
  const RayScene& map = grownMap().mapRays();
  const ClassifyParams cp;
  RayHits E;
  std::size_t k = 0;
  for (auto _ : state) {
    expectedDepth(map, seq.frames[k % seq.frames.size()], E, false, &cp);
    benchmark::DoNotOptimize(E.depth.depth_m.data());
    ++k;
  }
  setPixelRate(state, k);
  state.counters["map_faces"] = static_cast<double>(map.numTriangles());
  state.counters["map_patches"] = static_cast<double>(map.numObjects());
}
BENCHMARK(BM_ExpectedDepthGrownMap)->Unit(benchmark::kMillisecond)->UseRealTime();

// The expected depth of each MABDI mode on the grown map (a known static world: most pixels are
// supporting): 0 reference (rays end at the band), 1 reference with hit ids, 2 adaptive (as its
// mapper casts on a static scene: no ids), 3 adaptive with miss_is_free_space, 4 adaptive with ids
// (while the removal memory is active). Compare as ratios to arg 0 of the same run, e.g.
// --benchmark_filter=ByMode --benchmark_enable_random_interleaving=true --benchmark_repetitions=5.
static void BM_ExpectedDepthByMode(benchmark::State& state) {
  const auto& seq = bunniesSequence();
  const RayScene& map = grownMap().mapRays();
  const int variant = static_cast<int>(state.range(0));
  const ClassifyParams cp;
  const AdaptiveParams ap;
  RayHits E;
  std::size_t k = 0;
  for (auto _ : state) {
    const Frame& f = seq.frames[k % seq.frames.size()];
    if (variant < 2) {
      expectedDepth(map, f, E, variant == 1, &cp);
    } else {
      expectedDepthAdaptive(map, f, E, ap.classify_zbuf, variant == 3, variant == 4);
    }
    benchmark::DoNotOptimize(E.depth.depth_m.data());
    ++k;
  }
  setPixelRate(state, k);
}
BENCHMARK(BM_ExpectedDepthByMode)->DenseRange(0, 4)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_Classify(benchmark::State& state) {
  const auto& seq = bunniesSequence();
  const RayScene& map = grownMap().mapRays();
  std::vector<DepthImage> expected;
  for (const Frame& f : seq.frames) {
    RayHits E;
    expectedDepth(map, f, E);
    expected.push_back(E.depth);
  }
  ClassifyParams cp;
  cp.mode = state.range(0) ? "metric" : "reference";
  std::size_t k = 0;
  for (auto _ : state) {
    const std::size_t i = k % seq.frames.size();
    const ClassifyResult r = classify(seq.frames[i].depth, expected[i], seq.spec.K, cp);
    benchmark::DoNotOptimize(r.novel_pixels);
    ++k;
  }
  setPixelRate(state, k);
}
BENCHMARK(BM_Classify)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_TriangulateFullFrame(benchmark::State& state) {
  const auto& seq = bunniesSequence();
  std::vector<PixelMask> masks;
  for (const Frame& f : seq.frames) masks.push_back(validNonDiscontinuous(f.depth, 0.01, true));
  std::size_t k = 0, faces = 0;
  for (auto _ : state) {
    const std::size_t i = k % seq.frames.size();
    const TriangleMesh S = triangulateGrid(seq.frames[i].depth, masks[i], seq.spec.K, seq.frames[i].T_W_C);
    faces += S.numFaces();
    ++k;
  }
  setPixelRate(state, k);
  state.counters["faces_per_frame"] = static_cast<double>(faces) / std::max<std::size_t>(k, 1);
}
BENCHMARK(BM_TriangulateFullFrame)->Unit(benchmark::kMillisecond)->UseRealTime();

// One frame of a method per iteration (bench_common.hpp's walkSequence).
template <class M>
static void methodFrames(benchmark::State& state, const std::function<std::unique_ptr<M>()>& make) {
  const std::size_t k = walkSequence<M>(state, make, [](M&) {});
  setPixelRate(state, k);
}

static void BM_MabdiFrame(benchmark::State& state) {
  methodFrames<MabdiMapper>(state, [] { return std::make_unique<MabdiMapper>(); });
}
BENCHMARK(BM_MabdiFrame)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(50)->Repetitions(3)->ReportAggregatesOnly(true);

static void BM_AppendFrame(benchmark::State& state) {
  methodFrames<AppendMapper>(state, [] { return std::make_unique<AppendMapper>(); });
}
BENCHMARK(BM_AppendFrame)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(50)->Repetitions(3)->ReportAggregatesOnly(true);

static void BM_TsdfIntegrate(benchmark::State& state) {
  methodFrames<TsdfMapper>(state, [] {
    TsdfParams p;
    p.voxel_size_m = 0.01;
    p.truncation_vox = 4;
    p.extract_every = 0;  // integration only; extraction is timed by the harness
    return std::make_unique<TsdfMapper>(p);
  });
}
BENCHMARK(BM_TsdfIntegrate)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(50)->Repetitions(3)->ReportAggregatesOnly(true);

// ---- the sampled triangulation (the 2013 proposal) on real frames of the bunnies run ----------

namespace {
// What the sampled triangulation gets in the bunnies run: per frame, D, the expected depth of the
// sampled map grown over the frames before it, and the novel pixels (reference classification).
struct SampledInputs {
  std::vector<DepthImage> expected;
  std::vector<PixelMask> novel;
};
const SampledInputs& sampledInputs() {
  static SampledInputs in = [] {
    SampledInputs s;
    MabdiParams mp;
    mp.triangulate.method = "sampled";
    MabdiMapper mapper(mp);
    const ClassifyParams cp = mp.classifyParams();
    for (const Frame& f : bunniesSequence().frames) {
      RayHits E;
      expectedDepth(mapper.mapRays(), f, E, false, &cp);
      s.novel.push_back(classify(f.depth, E.depth, f.K, cp).novel);
      s.expected.push_back(E.depth);
      mapper.integrate(f);
    }
    return s;
  }();
  return in;
}
// Arg 0: the frames from 10 on (a known world: slivers of novel pixels); arg 1: frame 0 (all new).
std::size_t sampledFrame(const benchmark::State& state, std::size_t k) {
  return state.range(0) == 1 ? 0 : 10 + k % (bunniesSequence().frames.size() - 10);
}
}  // namespace

static void BM_SampledFeature(benchmark::State& state) {
  const auto& seq = bunniesSequence();
  const SampledInputs& in = sampledInputs();
  const SampledParams p = MabdiParams{}.sampledParams();
  std::size_t k = 0;
  for (auto _ : state) {
    const std::size_t i = sampledFrame(state, k);
    benchmark::DoNotOptimize(detail::featureImage(seq.frames[i].depth, seq.spec.K, in.novel[i], p).data());
    ++k;
  }
  setPixelRate(state, k);
}
BENCHMARK(BM_SampledFeature)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

// The whole sampled triangulation of one frame. range(0): 0 late frames, 1 frame 0; range(1): 0
// sampling and greedy refinement (the default), 1 sampling only, 2 greedy insertion only.
static void BM_SampledTriangulate(benchmark::State& state) {
  const auto& seq = bunniesSequence();
  const SampledInputs& in = sampledInputs();
  MabdiParams mp;
  mp.triangulate.method = "sampled";
  if (state.range(1) == 1) mp.triangulate.max_error_sigmas = 0;
  if (state.range(1) == 2) mp.triangulate.sample_floor = mp.triangulate.sample_gain = 0;
  const SampledParams p = mp.sampledParams();
  std::size_t k = 0, faces = 0, vertices = 0;
  for (auto _ : state) {
    const std::size_t i = sampledFrame(state, k);
    const Frame& f = seq.frames[i];
    const TriangleMesh S = triangulateSampled(f.depth, in.expected[i], in.novel[i], f.K, f.T_W_C, p, f.index);
    faces += S.numFaces();
    vertices += S.numVertices();
    ++k;
  }
  setPixelRate(state, k);
  state.counters["faces_per_frame"] = static_cast<double>(faces) / std::max<std::size_t>(k, 1);
  state.counters["vertices_per_frame"] = static_cast<double>(vertices) / std::max<std::size_t>(k, 1);
}
BENCHMARK(BM_SampledTriangulate)->ArgsProduct({{0, 1}, {0, 1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_MabdiSampledFrame(benchmark::State& state) {
  methodFrames<MabdiMapper>(state, [] {
    MabdiParams mp;
    mp.triangulate.method = "sampled";
    return std::make_unique<MabdiMapper>(mp);
  });
}
BENCHMARK(BM_MabdiSampledFrame)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(50)->Repetitions(3)->ReportAggregatesOnly(true);

BENCHMARK_MAIN();
