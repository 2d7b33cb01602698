// ARKit weights -> vertex deltas throughput (one GEMM per batch), in frames/s.
//   cmake --build --preset ci --target bench_rig && build/ci/bin/bench_rig
// Uses ../shared/ict-facekit (face area, 9,409 vertices) when present, else the procedural head.
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>
#include <torch/types.h>

#include <cstdlib>
#include <filesystem>
#include <memory>

#include "datasets/rig.h"
#include "tests/bench/bench_util.h"

namespace phonemenet::bench_rig_detail {

const BlendshapeRig& rig() {
  static const std::unique_ptr<BlendshapeRig> r = [] {
    const char* env = std::getenv("PHONEMENET_SHARED_DIR");
    const std::string dir = std::string(env ? env : "../shared") + "/ict-facekit";
    if (std::filesystem::exists(dir + "/generic_neutral_mesh.obj")) {
      return std::make_unique<BlendshapeRig>(BlendshapeRig::from_ict_folder(dir));
    }
    return std::make_unique<BlendshapeRig>(BlendshapeRig::procedural());
  }();
  return *r;
}

void BM_WeightsToDeltas(benchmark::State& state) {
  at::set_num_threads(static_cast<int>(state.range(1)));
  const int64_t frames = state.range(0);
  const torch::Tensor w = torch::rand({frames, 52});
  const BlendshapeRig& r = rig();  // loaded once, outside the timed loop
  benchmark::DoNotOptimize(r.deltas(w));
  for (auto _ : state) benchmark::DoNotOptimize(r.deltas(w));
  state.SetItemsProcessed(state.iterations() * frames);
  state.counters["GFLOP/s"] =
      bench::gflops(state, 2.0 * frames * 52 * 3 * static_cast<double>(r.num_masked_vertices()));
  state.SetLabel(rig().name() + " " + std::to_string(rig().num_masked_vertices()) + " masked vertices");
}
BENCHMARK(BM_WeightsToDeltas)->Args({150, 1})->Args({150, 2})->Args({1500, 2})->Unit(benchmark::kMillisecond);

}  // namespace phonemenet::bench_rig_detail

// main(): tests/bench/bench_main.cpp
