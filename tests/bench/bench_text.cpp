// Text front end benchmarks: flite G2P + durations on a ~5 s sentence, word lookup,
// forced-timing speech synthesis.
//   cmake --build B --target bench_text && B/bin/bench_text   (or B/tests/bench/bench_text)
#include <benchmark/benchmark.h>

#include "phonemenet/text/g2p.h"
#include "phonemenet/text/speech.h"

namespace phonemenet {

namespace bench_text_detail {
// About 5 s of speech with flite's kal voice at rate 1.
const char* const kSentence =
    "On the seventh of May, 42 researchers gathered in Zurich to compare how faces move "
    "when people speak.";
}  // namespace bench_text_detail

void BM_TextToPhones(benchmark::State& state) {
  double seconds = 0;
  size_t phones = 0;
  for (auto _ : state) {
    const G2pResult r = text_to_phones(bench_text_detail::kSentence);
    seconds = r.total_seconds;
    phones = r.phones.size();
    benchmark::DoNotOptimize(r.frames.data());
  }
  state.counters["speech_s"] = seconds;
  state.counters["phones"] = static_cast<double>(phones);
}
BENCHMARK(BM_TextToPhones)->Unit(benchmark::kMillisecond);

void BM_WordToPhones(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(word_to_phones("gathered"));
}
BENCHMARK(BM_WordToPhones)->Unit(benchmark::kMicrosecond);

void BM_SynthesizeSpeech(benchmark::State& state) {
  const G2pResult r = text_to_phones(bench_text_detail::kSentence);
  for (auto _ : state) benchmark::DoNotOptimize(synthesize_speech(r).samples.data_ptr());
  state.counters["speech_s"] = r.total_seconds;
}
BENCHMARK(BM_SynthesizeSpeech)->Unit(benchmark::kMillisecond);

}  // namespace phonemenet

// main(): tests/bench/bench_main.cpp
