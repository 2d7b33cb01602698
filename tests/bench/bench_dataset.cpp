// Dataset throughput: cache load time for a synthetic 10k-utterance corpus, and samples/s from the
// cache to padded delta batches (rig GEMM) on the ICT face area (procedural rig when ICT is absent).
//
//   cmake --build B --target bench_dataset && OMP_NUM_THREADS=1 B/bin/bench_dataset
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "datasets/cache.h"
#include "datasets/rig.h"
#include "datasets/torch_dataset.h"
#include "tests/bench/bench_util.h"

namespace phonemenet::bench_dataset_detail {

namespace fs = std::filesystem;

/// A synthetic prepared corpus: `n` utterances of 60..150 frames, ~3 phones per 10 frames, 8 subjects.
PreparedCorpus synthetic_corpus(int64_t n) {
  PreparedCorpus c;
  c.format = "arkit";
  c.motion_kind = "weights";
  for (int i = 0; i < 8; ++i) c.subjects.push_back("S" + std::to_string(i));
  static const std::vector<std::string> phones = {"sil", "B", "AH0", "D", "K", "AE1", "T", "IY1", "S", "M"};
  torch::manual_seed(0);
  for (int64_t i = 0; i < n; ++i) {
    Sample s;
    s.subject = i % 8;
    s.utterance = c.subjects[static_cast<size_t>(s.subject)] + "/u" + std::to_string(i);
    s.text = "sentence number " + std::to_string(i / 8);
    const int64_t T = 60 + (i * 37) % 91;
    s.weights = torch::rand({T, 52});
    int64_t left = T;
    for (int k = 0; left > 0; ++k) {
      const int64_t d = std::min<int64_t>(left, 2 + k % 4);
      s.phones.push_back(phones[static_cast<size_t>(k) % phones.size()]);
      s.durations.push_back(d);
      left -= d;
    }
    for (int64_t w = 0; w + 10 <= T; w += 10) s.words.push_back({"word" + std::to_string(w), w, w + 10});
    c.source_frames += T;
    c.samples.push_back(std::move(s));
    c.splits.push_back(i % 10 == 0 ? Split::kVal : Split::kTrain);
  }
  c.utterances = n;
  return c;
}

/// Temporary cache files, removed at exit.
struct TempCaches {
  std::map<int64_t, std::string> files;
  ~TempCaches() {
    std::error_code ec;
    for (const auto& [n, f] : files) fs::remove(f, ec);
  }
};

const std::string& cache_file(int64_t n) {
  static TempCaches temp;
  auto& files = temp.files;
  auto it = files.find(n);
  if (it != files.end()) return it->second;
  const fs::path p = fs::temp_directory_path() / ("pn_bench_dataset_" + std::to_string(n) + ".pncache");
  write_corpus_cache(p.string(), synthetic_corpus(n), "bench");
  return files[n] = p.string();
}

std::shared_ptr<const BlendshapeRig> bench_rig() {
  static std::shared_ptr<const BlendshapeRig> rig = [] {
    const char* env = std::getenv("PHONEMENET_ICT_DIR");
    const fs::path ict =
        env ? fs::path(env) : fs::path(__FILE__).parent_path() / "../../../shared/ict-facekit";
    if (fs::is_directory(ict))
      return std::make_shared<const BlendshapeRig>(BlendshapeRig::from_ict_folder(ict.string()));
    return std::make_shared<const BlendshapeRig>(BlendshapeRig::procedural());
  }();
  return rig;
}

void BM_CacheLoad(benchmark::State& state) {
  const std::string& path = cache_file(state.range(0));
  int64_t frames = 0;
  for (auto _ : state) {
    PreparedCorpus c = read_corpus_cache(path);
    frames = c.source_frames;
    benchmark::DoNotOptimize(c.samples.data());
  }
  state.counters["utterances"] = static_cast<double>(state.range(0));
  state.counters["frames"] = static_cast<double>(frames);
  state.counters["MB"] = static_cast<double>(fs::file_size(path)) / 1e6;
}
BENCHMARK(BM_CacheLoad)->Arg(10000)->Unit(benchmark::kMillisecond)->Iterations(3);

void BM_SamplesToDeltas(benchmark::State& state) {
  auto corpus = std::make_shared<const PreparedCorpus>(read_corpus_cache(cache_file(1000)));
  auto rig = bench_rig();
  // Ids by a tiny table (Tokenizer::encode is a lookup of the same cost class).
  auto encode = [](const std::vector<std::string>& phones) {
    std::vector<int64_t> ids;
    for (const auto& p : phones)
      ids.push_back(static_cast<int64_t>(p.size() + static_cast<unsigned char>(p[0])));
    return ids;
  };
  CorpusDataset ds(corpus, Split::kTrain, rig, encode, 0);
  const size_t batch = static_cast<size_t>(state.range(0));
  size_t next = 0;
  int64_t rows = 0, frames = 0;
  for (auto _ : state) {
    std::vector<size_t> idx;
    for (size_t k = 0; k < batch; ++k) idx.push_back((next++) % *ds.size());
    CorpusBatch b = ds.get_batch(idx);
    benchmark::DoNotOptimize(b.motion.data_ptr<float>());
    rows += b.motion.size(0) * b.motion.size(1);  // padded frames (the rig GEMM's rows)
    frames += b.frame_lengths.sum().item<int64_t>();
  }
  const double per_iteration = static_cast<double>(rows) / static_cast<double>(state.iterations());
  state.counters["GFLOP/s"] =
      bench::gflops(state, 2.0 * per_iteration * 52 * 3 * static_cast<double>(rig->num_masked_vertices()));
  state.counters["frames/s"] = benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
  state.counters["padding_%"] = 100.0 * (1.0 - static_cast<double>(frames) / static_cast<double>(rows));
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(batch));
  state.SetLabel(rig->name() + " " + std::to_string(rig->num_masked_vertices()) + " masked vertices");
}
BENCHMARK(BM_SamplesToDeltas)->Arg(1)->Arg(8)->Unit(benchmark::kMillisecond);

}  // namespace phonemenet::bench_dataset_detail

// main(): tests/bench/bench_main.cpp
