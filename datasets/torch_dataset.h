#pragma once
/// torch::data integration: a BatchDataset over one split of a PreparedCorpus that collates padded
/// batches (ARKit weights expanded to vertex deltas by the rig, one GEMM per batch), and a sampler
/// with its own seeded generator whose order is a pure function of (seed, epoch).
///
///   auto corpus = std::make_shared<const PreparedCorpus>(prepare_corpus(cfg.data, path).corpus);
///   CorpusDataset train(corpus, Split::kTrain, rig, tokenizer);
///   CorpusLoaderOptions lo;  lo.seed = cfg.run.seed;  lo.workers = 2;
///   auto loader = make_corpus_loader(train, lo);
///   for (int epoch = 0; epoch < n; ++epoch)
///     for (CorpusBatch& b : *loader) { ... }   // each pass over the loader is the next epoch
#include <torch/data/dataloader/stateless.h>
#include <torch/data/datasets/base.h>
#include <torch/data/samplers/base.h>
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "datasets/corpus.h"
#include "datasets/rig.h"
#include "phonemenet/text/tokenizer.h"

namespace phonemenet {

/// A padded batch of B samples (S = most phones, T = most frames in the batch).
struct CorpusBatch {
  std::vector<int64_t> indices;  ///< corpus sample indices (PreparedCorpus::samples)
  torch::Tensor subject;         ///< [B] int64 subject table indices
  torch::Tensor phone_ids;       ///< [B, S] int64 tokenizer ids, pad_id past each sample's phones
  torch::Tensor durations;       ///< [B, S] int64 frames per phone, 0 past the end; row sum = frames
  torch::Tensor phone_mask;      ///< [B, S] bool, true on real phones
  torch::Tensor motion;          ///< [B, T, D] float32, 0 past the end: vertex deltas [.., Vm*3] (or
                                 ///< ARKit weights [.., 52] when the dataset has no rig)
  torch::Tensor frame_mask;      ///< [B, T] bool, true on real frames
  torch::Tensor frame_lengths;   ///< [B] int64 frames per sample
};

/// One split of a prepared corpus as a torch BatchDataset. Copies are cheap (shared pointers) and
/// get_batch is const-safe, so `workers` > 0 is fine.
class CorpusDataset
    : public torch::data::datasets::BatchDataset<CorpusDataset, CorpusBatch, std::vector<size_t>> {
 public:
  /// Phones -> ids (one per phone, same order); throws for unknown phones.
  using PhoneEncoder = std::function<std::vector<int64_t>(const std::vector<std::string>&)>;

  /// `rig` expands ARKit weights to deltas (required for a weights corpus unless keep_weights);
  /// ignored for delta corpora. `encode` maps phones to ids (every phone of the split is encoded
  /// here, so unknown phones throw DataError now, not in a worker); `pad_id` fills padded slots.
  CorpusDataset(std::shared_ptr<const PreparedCorpus> corpus, Split split,
                std::shared_ptr<const BlendshapeRig> rig, PhoneEncoder encode, int64_t pad_id,
                bool keep_weights = false);
  /// Same with a Tokenizer (ids = tokenizer->encode, pad = tokenizer->pad_id()).
  CorpusDataset(std::shared_ptr<const PreparedCorpus> corpus, Split split,
                std::shared_ptr<const BlendshapeRig> rig, const std::shared_ptr<const Tokenizer>& tokenizer,
                bool keep_weights = false)
      : CorpusDataset(
            std::move(corpus), split, std::move(rig),
            [tokenizer](const std::vector<std::string>& p) { return tokenizer->encode(p); },
            tokenizer->pad_id(), keep_weights) {}

  /// Batch of the split-local indices (0..size()-1).
  CorpusBatch get_batch(std::vector<size_t> indices) override;
  torch::optional<size_t> size() const override { return members_.size(); }

  /// The sample behind split-local index i.
  const Sample& sample(size_t i) const;
  /// Motion dimension D of batches.
  int64_t motion_dim() const;

 private:
  std::shared_ptr<const PreparedCorpus> corpus_;
  std::shared_ptr<const BlendshapeRig> rig_;
  std::vector<int64_t> members_;                 // corpus indices of this split
  std::vector<std::vector<int64_t>> phone_ids_;  // per member
  int64_t pad_id_ = 0;
  bool expand_ = false;
};

/// Order of `n` items in `epoch`: a permutation from a generator seeded by (seed, epoch) alone
/// (SplitMix64 + Fisher–Yates; identical on every platform); identity when !shuffle.
std::vector<size_t> epoch_order(size_t n, uint64_t seed, int64_t epoch, bool shuffle = true);

/// Sampler with its own generator. Each reset() (the data loader calls it at every begin()) starts
/// the next epoch: the first reset gives `first_epoch` (set it when resuming).
class EpochSampler : public torch::data::samplers::Sampler<std::vector<size_t>> {
 public:
  EpochSampler(size_t size, uint64_t seed, bool shuffle = true, int64_t first_epoch = 0);
  void reset(torch::optional<size_t> new_size = torch::nullopt) override;
  torch::optional<std::vector<size_t>> next(size_t batch_size) override;
  void save(torch::serialize::OutputArchive& archive) const override;
  void load(torch::serialize::InputArchive& archive) override;
  /// Epoch of the current order (-1 before the first reset).
  int64_t epoch() const { return epoch_; }

 private:
  size_t size_;
  uint64_t seed_;
  bool shuffle_;
  int64_t next_epoch_;
  int64_t epoch_ = -1;
  std::vector<size_t> order_;
  size_t pos_ = 0;
};

struct CorpusLoaderOptions {
  size_t batch_size = 1;
  size_t workers = 0;  ///< background threads (0 = load in the calling thread)
  bool shuffle = true;
  bool drop_last = false;
  uint64_t seed = 0;
  int64_t first_epoch = 0;
};

using CorpusLoader = torch::data::StatelessDataLoader<CorpusDataset, EpochSampler>;

/// A data loader over `dataset` with an EpochSampler (batches keep the sampler's order).
std::unique_ptr<CorpusLoader> make_corpus_loader(CorpusDataset dataset, const CorpusLoaderOptions& options);

}  // namespace phonemenet
