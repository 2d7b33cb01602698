#pragma once
// A tiny in-memory delta corpus and a tiny stage (an MLP autoencoder with dropout) that exercise
// the Trainer without the real models.
#include <nlohmann/json.hpp>
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/linear.h>
#include <torch/types.h>

#include <memory>
#include <string>
#include <vector>

#include "datasets/torch_dataset.h"
#include "phonemenet/modules/phonemenet.h"
#include "phonemenet/train/trainer.h"

namespace phonemenet::test {

/// `n_train` + `n_val` samples of T in [3, 8] frames of D = 6 deltas (smooth sinusoids), 2 subjects.
std::shared_ptr<const PreparedCorpus> tiny_delta_corpus(int n_train = 8, int n_val = 2, uint64_t seed = 1);

/// Train / val datasets of a corpus (phones encoded as 1 + index, pad 0).
CorpusDataset tiny_dataset(const std::shared_ptr<const PreparedCorpus>& corpus, Split split);

class TinyNetImpl : public torch::nn::Module {
 public:
  TinyNetImpl();
  torch::nn::Linear enc{nullptr}, dec{nullptr};
  torch::nn::Dropout drop{nullptr};
};
TORCH_MODULE(TinyNet);

/// MSE reconstruction over real frames + a small L2 term; `poison_at` > 0 makes the loss NaN on that call.
class TinyStage : public TrainStage {
 public:
  TinyStage();
  std::string name() const override { return "vqvae"; }
  torch::nn::Module& module() override { return *net; }
  std::vector<torch::Tensor> trainable_parameters() override { return net->parameters(); }
  void set_training(bool training) override { net->train(training); }
  LossTerms loss(const CorpusBatch& batch) override;
  nlohmann::json epoch_statistics() override { return {{"batches_seen", seen}}; }
  void begin_epoch() override { seen = 0; }
  nlohmann::json save_epoch_state() override { return {{"seen", seen}}; }
  void load_epoch_state(const nlohmann::json& j) override { seen = j.value("seen", int64_t{0}); }
  TinyNet net;
  int64_t calls = 0, poison_at = 0, seen = 0;
};

/// Tiny stage-1 sizes (hidden 16, one layer, 2 codes of 8 a frame, no dropout) over `vertices`.
VqVaeOptions tiny_vq_options(int64_t vertices);
/// Tiny PhonemeNet sizes (width 16, one layer everywhere, no dropout) with tiny_vq_options(vertices),
/// a vocabulary of `vocab` and `subjects` rows in the subject table.
PhonemeNetOptions tiny_phonemenet_options(SubjectMode mode, int64_t vertices, int64_t vocab,
                                          int64_t subjects);

/// The lines of DIR/metrics.jsonl, parsed; `kind` non-empty keeps only the lines of that kind
/// ("epoch", "step", "end").
std::vector<nlohmann::json> metrics_lines(const std::string& dir, const std::string& kind = "");

/// Trainer options for a tiny run in `dir`.
TrainerOptions tiny_options(const std::string& dir, int epochs = 3, int batch_size = 2);

}  // namespace phonemenet::test
