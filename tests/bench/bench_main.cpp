// main() of every benchmark program: the malloc policy the CLI applies (core/runtime.h tune_malloc;
// without it large outputs come back as fresh page-faulted memory every iteration), and
// BM_GemmCeiling, the sgemm rate of this machine measured in the same run, for the GFLOP/s
// counters of the other benchmarks to be read against.
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>
#include <c10/core/InferenceMode.h>
#include <torch/types.h>

#include <cstdio>
#include <exception>

#include "phonemenet/core/runtime.h"
#include "tests/bench/bench_util.h"

namespace phonemenet::bench_main_detail {

void BM_GemmCeiling(benchmark::State& state) {
  at::set_num_threads(static_cast<int>(state.range(0)));
  c10::InferenceMode guard;
  const int64_t n = 1536;
  const torch::Tensor a = torch::randn({n, n}), b = torch::randn({n, n});
  torch::Tensor c = torch::empty({n, n});
  torch::mm_out(c, a, b);
  for (auto _ : state) torch::mm_out(c, a, b);
  state.counters["GFLOP/s"] = bench::gflops(state, 2.0 * n * n * n);
  state.SetLabel("sgemm 1536^3 (the ceiling for GFLOP/s counters)");
}
BENCHMARK(BM_GemmCeiling)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace phonemenet::bench_main_detail

int main(int argc, char** argv) {
  try {
    phonemenet::tune_malloc();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 2;
  }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
