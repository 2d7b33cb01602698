// wav2vec 2.0 benchmarks (Google Benchmark). Build and run:
//   cmake --build build/B --target bench_wav2vec2 && build/B/bin/bench_wav2vec2
// BM_Wav2Vec2Base/T: the base model (random weights, 94.4 M parameters), eval + InferenceMode, on 5 s of
// 16 kHz audio re-timed to 150 frames (30 fps), T intra-op threads.
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>
#include <c10/core/InferenceMode.h>

#include "phonemenet/modules/wav2vec2.h"

namespace phonemenet {
namespace bench_wav2vec2_detail {

void BM_Wav2Vec2Base(benchmark::State& state) {
  at::set_num_threads(static_cast<int>(state.range(0)));
  torch::manual_seed(0);
  Wav2Vec2 model;
  model->eval();
  c10::InferenceMode guard;
  const torch::Tensor wave = torch::randn({1, 5 * 16000});
  for (auto _ : state) benchmark::DoNotOptimize(model->forward(wave, 150).data_ptr<float>());
  state.counters["audio_s/s"] =
      benchmark::Counter(5.0 * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Wav2Vec2Base)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);

}  // namespace bench_wav2vec2_detail
}  // namespace phonemenet

// main(): tests/bench/bench_main.cpp
