#pragma once
/// The training loop shared by both stages. A stage (train/stages.h) says what the model is and
/// how one batch becomes a loss; the Trainer owns everything else: epochs, shuffling (a pure
/// function of the seed and the epoch), the optimizer (Adam/AdamW), learning-rate schedules,
/// gradient clipping, validation, metrics.jsonl, checkpoints (`last`, `best`, every N epochs),
/// bit-identical resume, SIGINT/SIGTERM handling and the NaN guard.
///
/// One step is, in this order:
///   forward (stage.loss) → finite check → backward → gradient_hook → clip → lr → optimizer step
/// so a data-parallel runner can average gradients in `gradient_hook` without touching the loop.
///
/// Data parallel (TrainerOptions::collectives, train/distributed.h): every rank runs this loop on
/// its shard of each global batch (shard_batches); parameters come from rank 0 at the start (the
/// whole checkpoint after --resume: rank 0 alone reads it); losses, codebook statistics,
/// validation (sharded) and the stop flag are summed over ranks, so every rank takes the same
/// decisions and rank 0 logs global values; only rank 0 writes files.
///
/// Run directory (`dir`):
///   config.yaml     resolved config          run.json        stage, git revision, inference facts
///   metrics.jsonl   one JSON object a line   train.log       the log (written by the CLI)
///   checkpoints/last.pt  best.pt  epoch_0010.pt ...
#include <nlohmann/json.hpp>
#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>
#include <torch/types.h>

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "datasets/torch_dataset.h"
#include "phonemenet/config/train_config.h"

namespace phonemenet {

class Collectives;
class RunDirLock;

/// The loss of one batch: `total` drives backward; `terms` are the named parts (scalars) logged
/// next to it ("rec", "vq", "motion", "feature", "kl_global", ...).
struct LossTerms {
  torch::Tensor total;
  std::vector<std::pair<std::string, torch::Tensor>> terms;
};

/// What a generation pass over a batch gives for the validation LVE (TrainStage::generated_lip_error):
/// the per-frame lip error summed over the batch's measured frames, and their count.
struct GeneratedLipError {
  double sum = 0;
  int64_t frames = 0;
};

/// What a training stage plugs into the Trainer.
class TrainStage {
 public:
  virtual ~TrainStage() = default;
  /// "vqvae" | "phonemenet" (names the run sub-folder and metrics lines).
  virtual std::string name() const = 0;
  /// The whole model saved in checkpoints (frozen parts included, so a run is self-contained).
  virtual torch::nn::Module& module() = 0;
  /// The parameters the optimizer updates (frozen ones excluded).
  virtual std::vector<torch::Tensor> trainable_parameters() = 0;
  /// train(true) for a training pass, train(false) for validation; frozen parts stay in eval mode.
  virtual void set_training(bool training) = 0;
  /// Forward of one batch (already on the device) to its loss.
  virtual LossTerms loss(const CorpusBatch& batch) = 0;
  /// Per-epoch statistics (codebook usage, ...), accumulated by loss() in training mode.
  virtual void begin_epoch() {}
  virtual nlohmann::json epoch_statistics() { return nlohmann::json::object(); }
  /// The accumulators behind epoch_statistics, for mid-epoch checkpoints.
  virtual nlohmann::json save_epoch_state() { return nlohmann::json::object(); }
  virtual void load_epoch_state(const nlohmann::json&) {}
  /// The same accumulators as numbers, for data-parallel runs: the Trainer sums them over the
  /// ranks before epoch_statistics() and before a checkpoint stores save_epoch_state().
  virtual std::vector<double> epoch_accumulators() { return {}; }
  virtual void set_epoch_accumulators(const std::vector<double>&) {}
  /// Whether the stage can run generated_lip_error (train.<stage>.select: generated_lve needs it).
  virtual bool can_generate() const { return false; }
  /// A real generation pass over one validation batch (eval mode; `seed` makes its random draws
  /// repeatable) → the lip error of its frames (stages.h PhonemeNetStage). The default throws.
  virtual GeneratedLipError generated_lip_error(const CorpusBatch& batch, uint64_t seed);
};

/// Learning rate at optimizer step `step` (0-based) of `total_steps` with `steps_per_epoch`:
/// linear warm-up from 0 over warmup_steps (lr·(step+1)/warmup), then constant, step decay by
/// epoch (lr·gamma^⌊epoch/step_size⌋) or cosine from lr to min_lr over the remaining steps.
double scheduled_lr(const StageTrainConfig& cfg, int64_t step, int64_t steps_per_epoch, int64_t total_steps);

/// Batches (lists of split-local indices) of one epoch: epoch_order(n, seed, epoch, shuffle) cut
/// into batch_size pieces (the last one may be smaller).
std::vector<std::vector<size_t>> epoch_batches(size_t n, size_t batch_size, uint64_t seed, int64_t epoch,
                                               bool shuffle);

/// One optimizer step of a data-parallel epoch: this rank's samples and the step's global count.
struct ShardBatch {
  std::vector<size_t> local;  ///< split-local indices this rank trains on (may be empty)
  size_t global = 0;          ///< samples of the whole step over all ranks
};

/// The distributed sampler, a pure function of (seed, epoch, rank, world):
/// the epoch order epoch_order(n, seed, epoch, shuffle), from position `offset` on (samples already
/// trained this epoch; 0 at an epoch start), is cut into global batches of batch_size·world (the
/// last one may be smaller); in a global batch of m samples rank r takes positions
/// [r·batch_size, min((r+1)·batch_size, m)). So world ranks × batch_size see exactly the
/// batches of one process with batch_size·world, and world = 1 is epoch_batches.
std::vector<ShardBatch> shard_batches(size_t n, size_t batch_size, int world, int rank, uint64_t seed,
                                      int64_t epoch, bool shuffle, size_t offset = 0);

/// Moves every tensor of a batch to `device`.
CorpusBatch batch_to(const CorpusBatch& batch, const torch::Device& device);

class RunDirLock;

/// Takes the one-writer lock of a run directory (checkpoint.h RunDirLock; `what` names the writer,
/// "train --stage vqvae"), warning when the filesystem cannot lock. DataError naming the holder when
/// another writer has it.
std::unique_ptr<RunDirLock> lock_run_dir(const std::string& dir, const std::string& what);

struct TrainerOptions {
  StageTrainConfig train;   ///< the stage's section of `train:`
  std::string dir;          ///< stage run directory (created)
  std::string config_yaml;  ///< resolved config (written to config.yaml, stored in checkpoints)
  nlohmann::json run_info;  ///< extra facts for run.json (vertex count, rig, subjects, git, ...)
  torch::Device device = torch::kCPU;
  uint64_t seed = 0;           ///< shuffling seed (the torch generators are seeded by setup_runtime)
  bool resume = false;         ///< continue from dir/checkpoints/last.pt
  bool progress = true;        ///< progress bar per epoch
  bool handle_signals = true;  ///< SIGINT/SIGTERM → checkpoint + clean stop
  /// The caller already holds the RunDirLock of `dir` (train_experiment takes it before it touches
  /// the cache or the log); otherwise run() takes it.
  bool dir_locked = false;
  /// Data-parallel group (train/distributed.h); null = one process. The gradient averaging itself
  /// is the caller's gradient_hook (Collectives::average_gradients).
  std::shared_ptr<Collectives> collectives;
};

/// What a finished (or stopped) run reports.
struct TrainResult {
  int64_t steps = 0;            ///< optimizer steps done in total
  int64_t epochs = 0;           ///< complete epochs
  std::string select = "loss";  ///< what picked best.pt (train.<stage>.select)
  /// The best value of `select` (the validation loss, or the generated validation LVE under
  /// generated_lve): best.pt's (NaN when never validated).
  double best_val = 0;
  int64_t best_epoch = -1;        ///< epoch of best.pt (-1 when none)
  double last_train = 0;          ///< mean training loss of the last complete epoch
  double last_val = 0;            ///< last validation loss (NaN when never validated)
  double first_val = 0;           ///< first validation loss of this run directory (NaN when none)
  double last_generated_lve = 0;  ///< last val_generated_lve (NaN unless select is generated_lve)
  bool interrupted = false;       ///< stopped by a signal or request_stop()
  std::string dir;
  nlohmann::json json() const;
};

class Trainer {
 public:
  /// `val` may be empty (no validation; `best` is then never written). Throws DataError when the
  /// training split is empty, ConfigError when train.select is generated_lve and the stage cannot
  /// generate (TrainStage::can_generate) or select is neither loss nor generated_lve.
  ///
  /// Validation (every val_every epochs and the last): the mean loss and terms over the validation
  /// split ("val" in the epoch's metrics line); with select generated_lve also a generation pass over
  /// it, each sample seeded from (seed, its index) so every validation draws alike:
  /// "val_generated_lve" (Σ lip error / Σ measured frames, pooled) and "val_generated_s" (the seconds
  /// the pass took, also in the log line). best.pt is written when the selected value improves.
  Trainer(TrainStage& stage, CorpusDataset train, std::optional<CorpusDataset> val, TrainerOptions options);

  /// Called after backward with the trainable parameters (their .grad() set), before clipping.
  std::function<void(const std::vector<torch::Tensor>& params)> gradient_hook;
  /// Called after every optimizer step with the global step count (1-based); tests use it.
  std::function<void(int64_t step)> on_step;

  /// Runs (or resumes) to the configured end. Throws DataError on a non-finite loss (naming the
  /// step, the terms and the sample ids; checkpoints on disk stay as they were).
  TrainResult run();

  /// Asks the loop to checkpoint and stop after the current step (thread- and signal-safe).
  static void request_stop();

 private:
  void save(const std::string& path);
  void resume_from_last();
  nlohmann::json state_json(const nlohmann::json& stage_epoch_state) const;
  void apply_state(const nlohmann::json& state);
  // Data parallel (no-ops for one process).
  void sync_start();
  nlohmann::json global_stage_epoch_state();
  nlohmann::json global_epoch_statistics();
  void learn_term_names();
  /// One validation's results (the ranks' sums reduced).
  struct Validation {
    nlohmann::json terms = nlohmann::json::object();  ///< "loss" and the stage's terms, means
    double generated_lve = 0;                         ///< NaN unless select is generated_lve
    double generated_s = 0;                           ///< seconds of the generation pass
  };
  Validation validate();
  void append_metrics(const nlohmann::json& line);
  // The parts of run(), in order.
  /// The writer lock (unless the caller holds it), a fresh run folder or the resumed position, the
  /// ranks in step, run.json and the opening log lines. The lock is held while the result lives.
  std::unique_ptr<RunDirLock> start_run();
  /// config.yaml and run.json (stage facts, sample counts, parameter counts).
  void write_run_info();
  /// How a pass over (the rest of) an epoch ended.
  enum class EpochEnd {
    kComplete,  ///< every batch of the epoch (end_epoch has run)
    kMaxSteps,  ///< max_steps reached mid-epoch
    kStopped    ///< a signal or request_stop(): last.pt written, "interrupted" logged
  };
  /// This rank's share of the rest of the current epoch, step by step (metrics lines, progress bar,
  /// step checkpoints, the stop flag), then end_epoch when the epoch is complete.
  EpochEnd run_epoch();
  /// What one optimizer step did (losses averaged over the ranks; stop_all: some rank was asked to stop).
  struct StepResult {
    double total = 0, grad_norm = 0, lr = 0;
    std::vector<std::pair<std::string, double>> terms;
    bool stop_all = false;
  };
  /// One optimizer step on this rank's share `local` of a global batch of `global` samples: forward,
  /// the ranks' mean loss, the finite check (DataError naming the step and samples), backward,
  /// clipping, the scheduled learning rate and the update; advances the position counters.
  StepResult train_step(const std::vector<size_t>& local, size_t global);
  /// The end of a complete epoch: the epoch's metrics line, validation, best / epoch / last checkpoints.
  void end_epoch(double seconds, int64_t samples);
  /// What run() returns, from the position.
  TrainResult result(bool interrupted) const;

  TrainStage& stage_;
  CorpusDataset train_;
  std::optional<CorpusDataset> val_;
  TrainerOptions opt_;
  std::vector<torch::Tensor> params_;
  std::unique_ptr<torch::optim::Optimizer> optimizer_;
  // Position.
  int64_t step_ = 0, epoch_ = 0, batch_in_epoch_ = 0;
  int64_t steps_per_epoch_ = 0, total_steps_ = 0;
  std::map<std::string, double> epoch_sums_;
  int64_t epoch_batches_ = 0, epoch_samples_ = 0;
  double best_val_, first_val_, last_val_, last_train_, last_generated_lve_;  // best_val_: of select
  int64_t best_epoch_ = -1;
  int rank_ = 0, world_ = 1;
  std::vector<std::string> term_names_;  ///< "loss" + the stage's terms (data parallel: fixed order)
};

}  // namespace phonemenet
