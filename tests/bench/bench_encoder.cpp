// Text encoder benchmarks (Google Benchmark). Build and run:
//   cmake --build build/B --target bench_encoder && build/B/bin/bench_encoder
// BM_EncoderForward/T: TextEncoder (SpeechBrain sizes, d = 384) + duration predictor on one 5 s sentence
// (60 phones), eval + InferenceMode, T intra-op threads. BM_Adapter: 60 phones → 150 frames.
// BM_TextToFrames: flite G2P + timing (text_to_phones) + encoder + interpolate adapter, one sentence.
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>
#include <c10/core/InferenceMode.h>

#include <algorithm>

#include "phonemenet/modules/duration_adapter.h"
#include "phonemenet/modules/text_encoder.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/text/phones.h"

namespace phonemenet {
namespace bench_encoder_detail {

void BM_EncoderForward(benchmark::State& state) {
  at::set_num_threads(static_cast<int>(state.range(0)));
  torch::manual_seed(0);
  TextEncoder encoder;
  encoder->eval();
  c10::InferenceMode guard;
  const torch::Tensor tokens = torch::randint(1, 40, {1, 60}, torch::kLong);
  const torch::Tensor phone_lengths = torch::tensor({int64_t{60}});
  for (auto _ : state) {
    TextEncoderOutput out = encoder(tokens, phone_lengths);
    benchmark::DoNotOptimize(out.log_durations.data_ptr<float>());
  }
  state.counters["phones/s"] =
      benchmark::Counter(60.0 * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_EncoderForward)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Adapter(benchmark::State& state) {
  at::set_num_threads(1);
  DurationAdapter adapter(DurationAdapterOptions().mode(static_cast<AdapterMode>(state.range(0))));
  const torch::Tensor phones = torch::randn({60, 384});
  torch::Tensor durations = torch::full({60}, 2, torch::kLong);
  durations.slice(0, 0, 30).fill_(3);  // 90 + 60 = 150 frames
  c10::InferenceMode guard;
  for (auto _ : state) benchmark::DoNotOptimize(adapter->forward_single(phones, durations).data_ptr<float>());
}
BENCHMARK(BM_Adapter)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kMicrosecond);

// SpeechBrain ids (text_frontend.md §1.2): "@@" = 0, the 39 unstressed ARPAbet phones alphabetically
// = 1..39, "spn" = 40 for silence. (Tokenizer(SymbolTable::kSpeechBrain) does the same.)
int64_t speechbrain_id(const std::string& phone) {
  if (is_silence_phone(phone)) return 40;
  const auto& table = arpabet_phones();
  return 1 + (std::find(table.begin(), table.end(), strip_stress(phone)) - table.begin());
}

void BM_TextToFrames(benchmark::State& state) {
  at::set_num_threads(1);
  torch::manual_seed(0);
  TextEncoder encoder;
  encoder->eval();
  DurationAdapter adapter;
  const std::string text = "The quick brown fox jumps over the lazy dog, and then it runs far away.";
  int64_t phones = 0, frames = 0;
  c10::InferenceMode guard;
  for (auto _ : state) {
    G2pResult g = text_to_phones(text);
    std::vector<int64_t> ids;
    for (const auto& p : g.phones) ids.push_back(speechbrain_id(p.phone));
    const auto n = static_cast<int64_t>(ids.size());
    TextEncoderOutput out = encoder(torch::tensor(ids, torch::kLong).view({1, n}), torch::tensor({n}));
    torch::Tensor f = adapter->forward_single(out.hidden[0], torch::tensor(g.frames, torch::kLong));
    benchmark::DoNotOptimize(f.data_ptr<float>());
    phones = n;
    frames = f.size(0);
  }
  state.counters["phones"] = static_cast<double>(phones);
  state.counters["frames"] = static_cast<double>(frames);
}
BENCHMARK(BM_TextToFrames)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace bench_encoder_detail
}  // namespace phonemenet

// main(): tests/bench/bench_main.cpp
