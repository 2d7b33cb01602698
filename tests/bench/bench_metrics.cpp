// Metric throughput: one test sequence of 150 frames, K = 10 samples, 9,409 vertices (the ICT-FaceKit
// face area, with its lips / upper_face regions), all metrics (MVE, LVE, FDD, MEE, CE, paired
// Diversity, and the all-pairs Diversity when the second argument is 1).
//   cmake --build --preset release --target bench_metrics && build/release/bin/bench_metrics
// The figure (713 sequences x 150 frames x K = 10) is 713 x the time per sequence shown here
// (the metrics are independent per sequence; the evaluator streams them one at a time).
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <string>
#include <vector>

#include "datasets/rig.h"
#include "evaluation/metrics.h"
#include "phonemenet/core/resources.h"

namespace phonemenet::bench_metrics_detail {

constexpr int64_t kVertices = 9409, kFrames = 150, kSamples = 10;

MetricRegions ict_regions() {
  const RegionMap all = parse_regions(std::string(resource("datasets/rigs/ict_facekit_regions.txt")),
                                      "ict_facekit_regions.txt", 26719);
  MetricRegions r;
  r.num_vertices = kVertices;
  for (int64_t v : all.at("lips"))
    if (v < kVertices) r.lips.push_back(v);
  for (int64_t v : all.at("upper_face"))
    if (v < kVertices) r.upper_face.push_back(v);
  return r;
}

void BM_SequenceMetrics(benchmark::State& state) {
  at::set_num_threads(static_cast<int>(state.range(0)));
  MetricOptions o;
  o.diversity_all_pairs = state.range(1) != 0;
  const MetricRegions r = ict_regions();
  torch::manual_seed(0);
  const torch::Tensor gt = torch::randn({kFrames, 3 * kVertices});
  const torch::Tensor preds = torch::randn({kSamples, kFrames, 3 * kVertices});
  for (auto _ : state) benchmark::DoNotOptimize(sequence_metrics("subject/utt", gt, preds, r, o));
  state.SetItemsProcessed(state.iterations());
  state.SetLabel(std::to_string(r.lips.size()) + " lip, " + std::to_string(r.upper_face.size()) +
                 " upper-face vertices; all-pairs " + (o.diversity_all_pairs ? "on" : "off"));
}
BENCHMARK(BM_SequenceMetrics)
    ->ArgNames({"threads", "all_pairs"})
    ->Args({1, 0})
    ->Args({2, 0})
    ->Args({2, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace phonemenet::bench_metrics_detail

// main(): tests/bench/bench_main.cpp
