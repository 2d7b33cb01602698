#pragma once
// Shared by the benchmark programs (tests/bench/): a GFLOP/s counter.
#include <benchmark/benchmark.h>

namespace phonemenet::bench {

/// GFLOP/s of `flop_per_iteration` (multiply-add = 2) over the timed iterations, as a rate counter
/// (divided by the measured time); compare with BM_GemmCeiling of the same run.
inline benchmark::Counter gflops(const benchmark::State& state, double flop_per_iteration) {
  return benchmark::Counter(flop_per_iteration * static_cast<double>(state.iterations()) * 1e-9,
                            benchmark::Counter::kIsRate);
}

}  // namespace phonemenet::bench
