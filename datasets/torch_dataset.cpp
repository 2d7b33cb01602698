// torch::data integration: padded batches over a prepared corpus, epoch-seeded sampler.
#include "datasets/torch_dataset.h"

#include <torch/serialize/archive.h>

#include <algorithm>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/rng.h"

namespace phonemenet {

CorpusDataset::CorpusDataset(std::shared_ptr<const PreparedCorpus> corpus, Split split,
                             std::shared_ptr<const BlendshapeRig> rig, PhoneEncoder encode, int64_t pad_id,
                             bool keep_weights)
    : corpus_(std::move(corpus)), rig_(std::move(rig)), pad_id_(pad_id) {
  TORCH_CHECK(corpus_, "CorpusDataset: corpus is null");
  TORCH_CHECK(encode, "CorpusDataset: phone encoder is empty");
  expand_ = corpus_->motion_kind == "weights" && !keep_weights;
  if (expand_ && !rig_)
    throw DataError(
        "CorpusDataset: the corpus holds ARKit weights; a rig is needed to expand them to deltas");
  for (int64_t i : corpus_->indices(split)) {
    members_.push_back(i);
    const Sample& s = corpus_->samples[static_cast<size_t>(i)];
    try {
      phone_ids_.push_back(encode(s.phones));
      if (phone_ids_.back().size() != s.phones.size())
        throw DataError("CorpusDataset: the phone encoder returned " +
                        std::to_string(phone_ids_.back().size()) + " ids for " +
                        std::to_string(s.phones.size()) + " phones");
    } catch (const Error& e) {
      throw DataError(s.utterance + " (chunk " + std::to_string(s.chunk) + "): " + describe_exception(e));
    }
  }
}

const Sample& CorpusDataset::sample(size_t i) const {
  TORCH_CHECK(i < members_.size(), "CorpusDataset: index ", i, " out of range (", members_.size(), ")");
  return corpus_->samples[static_cast<size_t>(members_[i])];
}

int64_t CorpusDataset::motion_dim() const {
  if (expand_) return rig_->basis().size(1);
  for (const auto& s : corpus_->samples)
    if (s.motion().defined()) return s.motion().size(1);
  return 0;
}

CorpusBatch CorpusDataset::get_batch(std::vector<size_t> indices) {
  TORCH_CHECK(!indices.empty(), "CorpusDataset: empty batch request");
  const int64_t B = static_cast<int64_t>(indices.size());
  int64_t S = 1, T = 1;
  for (size_t i : indices) {
    const Sample& s = sample(i);
    S = std::max<int64_t>(S, static_cast<int64_t>(s.phones.size()));
    T = std::max<int64_t>(T, s.num_frames());
  }
  CorpusBatch b;
  const auto i64 = torch::TensorOptions().dtype(torch::kLong);
  b.subject = torch::empty({B}, i64);
  b.frame_lengths = torch::empty({B}, i64);
  b.phone_ids = torch::full({B, S}, pad_id_, i64);
  b.durations = torch::zeros({B, S}, i64);
  b.phone_mask = torch::zeros({B, S}, torch::kBool);
  b.frame_mask = torch::zeros({B, T}, torch::kBool);
  std::vector<torch::Tensor> motions;
  for (int64_t k = 0; k < B; ++k) {
    const size_t i = indices[static_cast<size_t>(k)];
    const Sample& s = sample(i);
    b.indices.push_back(members_[i]);
    b.subject[k] = s.subject;
    b.frame_lengths[k] = s.num_frames();
    const auto& ids = phone_ids_[i];
    const int64_t n = static_cast<int64_t>(ids.size());
    if (n > 0) {
      b.phone_ids[k].narrow(0, 0, n).copy_(torch::tensor(ids, i64));
      b.durations[k].narrow(0, 0, n).copy_(torch::tensor(s.durations, i64));
      b.phone_mask[k].narrow(0, 0, n).fill_(true);
    }
    b.frame_mask[k].narrow(0, 0, s.num_frames()).fill_(true);
    motions.push_back(s.motion());
  }
  // Pad the compact motion first; for weights one GEMM then maps the padded batch to deltas (zero
  // weights give zero deltas, so padding stays zero without a second copy).
  const int64_t D = motions[0].size(1);
  torch::Tensor padded = torch::zeros({B, T, D}, torch::kFloat);
  for (int64_t k = 0; k < B; ++k) {
    const torch::Tensor& m = motions[static_cast<size_t>(k)];
    padded[k].narrow(0, 0, m.size(0)).copy_(m);
  }
  b.motion = expand_ ? rig_->deltas(padded.view({B * T, D})).view({B, T, -1}) : padded;
  return b;
}

std::vector<size_t> epoch_order(size_t n, uint64_t seed, int64_t epoch, bool shuffle) {
  std::vector<size_t> order(n);
  for (size_t i = 0; i < n; ++i) order[i] = i;
  if (!shuffle || n < 2) return order;
  SplitMix64 rng(SplitMix64(seed).next() ^ static_cast<uint64_t>(epoch) * 0xD1B54A32D192ED03ULL);
  for (size_t i = n - 1; i > 0; --i) {
    const size_t j = static_cast<size_t>(rng.below(static_cast<uint64_t>(i) + 1));
    std::swap(order[i], order[j]);
  }
  return order;
}

EpochSampler::EpochSampler(size_t size, uint64_t seed, bool shuffle, int64_t first_epoch)
    : size_(size), seed_(seed), shuffle_(shuffle), next_epoch_(first_epoch) {}

void EpochSampler::reset(torch::optional<size_t> new_size) {
  if (new_size) size_ = *new_size;
  epoch_ = next_epoch_++;
  order_ = epoch_order(size_, seed_, epoch_, shuffle_);
  pos_ = 0;
}

torch::optional<std::vector<size_t>> EpochSampler::next(size_t batch_size) {
  if (epoch_ < 0) reset();
  if (pos_ >= order_.size()) return torch::nullopt;
  const size_t end = std::min(order_.size(), pos_ + batch_size);
  std::vector<size_t> out(order_.begin() + static_cast<std::ptrdiff_t>(pos_),
                          order_.begin() + static_cast<std::ptrdiff_t>(end));
  pos_ = end;
  return out;
}

void EpochSampler::save(torch::serialize::OutputArchive& archive) const {
  archive.write("epoch_sampler_next_epoch", torch::tensor(next_epoch_, torch::kLong), /*is_buffer=*/true);
  archive.write("epoch_sampler_position", torch::tensor(static_cast<int64_t>(pos_), torch::kLong), true);
}

void EpochSampler::load(torch::serialize::InputArchive& archive) {
  torch::Tensor e = torch::empty({}, torch::kLong), p = torch::empty({}, torch::kLong);
  archive.read("epoch_sampler_next_epoch", e, /*is_buffer=*/true);
  archive.read("epoch_sampler_position", p, true);
  next_epoch_ = e.item<int64_t>() - 1;
  reset();
  pos_ = std::min(order_.size(), static_cast<size_t>(p.item<int64_t>()));
}

std::unique_ptr<CorpusLoader> make_corpus_loader(CorpusDataset dataset, const CorpusLoaderOptions& options) {
  const size_t n = *dataset.size();
  EpochSampler sampler(n, options.seed, options.shuffle, options.first_epoch);
  auto opts = torch::data::DataLoaderOptions()
                  .batch_size(options.batch_size)
                  .workers(options.workers)
                  .drop_last(options.drop_last);
  return std::make_unique<CorpusLoader>(std::move(dataset), std::move(sampler), opts);
}

}  // namespace phonemenet
