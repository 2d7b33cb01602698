#pragma once
// A tiny in-memory delta corpus and a tiny stage (an MLP autoencoder with dropout) that exercise
// the Trainer without the real models.
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/linear.h>
#include <torch/types.h>

#include <memory>
#include <string>
#include <vector>

#include "datasets/torch_dataset.h"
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

/// Trainer options for a tiny run in `dir`.
TrainerOptions tiny_options(const std::string& dir, int epochs = 3, int batch_size = 2);

}  // namespace phonemenet::test
