#pragma once
/// `train:` the trainers' settings, one section per stage (train/trainer.h runs them):
///
///   train:
///     workers: 0                  # reserved for background batch loading (0 = calling thread)
///     vqvae:                      # stage 1 (CodeTalker defaults: AdamW 1e-4, StepLR 20/0.5)
///       epochs: 200
///       optimizer: adamw          # adam | adamw
///       lr: 1.0e-4
///       weight_decay: 0.01        # AdamW's PyTorch default (CodeTalker passes none)
///       betas: [0.9, 0.999]
///       eps: 1.0e-8
///       schedule: step            # constant | step | cosine (linear warm-up + cosine decay)
///       warmup_steps: 0           # linear warm-up from 0 (any schedule)
///       step_size: 20             # step: epochs between decays
///       step_gamma: 0.5           # step: factor per decay
///       min_lr: 0                 # cosine: floor
///       clip: 0                   # max global gradient L2 norm; 0 = no clipping
///       batch_size: 1
///       shuffle: true
///       val_every: 10             # epochs between validations (the last epoch always validates)
///       checkpoint_every: 0       # epochs between kept `epoch_NNNN.pt` checkpoints; 0 = none
///       checkpoint_steps: 0       # also rewrite `last.pt` every N optimizer steps (mid-epoch resume)
///       log_every: 10             # steps between `step` lines in metrics.jsonl
///       max_steps: 0              # stop after N optimizer steps in total; 0 = run all epochs
///       select: loss              # what picks best.pt: loss | generated_lve (phonemenet only)
///       recon_loss: l1            # vqvae: l1 | mse on the deltas
///       quant_loss_weight: 1.0    # vqvae: weight of the VQ loss
///     phonemenet:                 # stage 2 (paper: Adam 0.9/0.999, eps 1e-8, no decay, warm-up+cosine)
///       ... same keys ...
///       select: generated_lve     # stage 2's default: best.pt by the LVE of a real generation pass
///   (stage 2 weights its loss terms with model.kl_weight (γ = 0.001) and model.feature_weight)
///
/// Keys that may change on `--resume` (everything else must equal the run's stored config):
/// `safe_resume_keys()`.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "phonemenet/core/config.h"

namespace phonemenet {

/// Optimiser, schedule and loop settings of one stage.
struct StageTrainConfig {
  int epochs = 100;                          ///< passes over the training split
  std::string optimizer = "adam";            ///< adam | adamw
  double lr = 1e-4;                          ///< peak learning rate
  double weight_decay = 0.0;                 ///< L2 (adam) or decoupled (adamw) decay
  std::vector<double> betas = {0.9, 0.999};  ///< Adam betas
  double eps = 1e-8;                         ///< Adam epsilon
  std::string schedule = "constant";         ///< constant | step | cosine
  int64_t warmup_steps = 0;                  ///< linear warm-up steps from lr 0
  int step_size = 20;                        ///< step schedule: epochs between decays
  double step_gamma = 0.5;                   ///< step schedule: decay factor
  double min_lr = 0.0;                       ///< cosine floor
  double clip = 0.0;                         ///< max gradient norm (global L2); 0 = off
  int batch_size = 1;                        ///< samples per step (padded with masks when > 1)
  bool shuffle = true;                       ///< shuffle the training split every epoch
  int val_every = 1;                         ///< epochs between validations
  int checkpoint_every = 0;                  ///< epochs between kept checkpoints; 0 = none
  int checkpoint_steps = 0;                  ///< steps between `last` checkpoints; 0 = epoch ends only
  int log_every = 10;                        ///< steps between metrics lines
  int64_t max_steps = 0;                     ///< total optimizer steps limit; 0 = none
  /// What picks `best.pt` at each validation. `loss`: the validation loss. `generated_lve`
  /// (phonemenet only, its default: generation is what stage 2 is used for): every validation also
  /// runs a real generation pass over the validation split (eval mode, exact mode, 1 sample, the
  /// model's default latent, seeded per sample) and computes the LVE as evaluation does (max over
  /// the rig's `lips` vertices of the squared L2 error per frame, frames pooled; mm² when the rig
  /// declares its unit), logged as `val_generated_lve`. A stage without generation (vqvae, the
  /// baselines, the encoder pretraining) refuses it (ConfigError naming the key).
  std::string select = "loss";
  /// True when the config gave `select` (false: the stage's default). Stage 2's default
  /// generated_lve falls back to loss, logged and recorded in run.json, where the rig has no lips
  /// for the corpus' vertices (VOCASET's FLAME mesh without a rig); a select the config gave does not.
  bool select_given = false;
  // Stage-1 loss (stage 2 weights its terms with model.kl_weight and model.feature_weight).
  std::string recon_loss = "l1";   ///< vqvae: l1 | mse
  double quant_loss_weight = 1.0;  ///< vqvae: VQ loss weight
  /// phonemenet: what the aligner is fed in training. `truth`: the ground-truth previous frames
  /// (teacher forcing, the paper). `prefix`: what inference feeds back, i.e. each frame decoded from
  /// the prefix of codes that ends there (PhonemeNet::prefix_feedback) of the ground truth's codes;
  /// the VQ decoder is not causal, so these differ from the ground truth, most in the first frames.
  /// Without the VQ prior (use_vq_prior: false) no decoder sits between the aligner's output and its
  /// next input, so `prefix` is the same as `truth`; scheduled_sampling then feeds its own output.
  std::string feedback = "truth";
  /// phonemenet: probability that a fed frame comes from the model's own prediction instead of the
  /// ground truth (parallel scheduled sampling: a no-grad teacher-forced pass first; with `prefix`
  /// feedback the frame's codes are replaced before the prefix decoding); 0 = off.
  double scheduled_sampling = 0.0;
  /// phonemenet: weight of the rig's `lips` vertices in the motion term of Eq. 7 (1 = the paper: every
  /// coordinate alike). w > 1 adds (w − 1) × the same squared error over the lip coordinates only
  /// (logged as the `lips` term), so a 2 mm miss of a lip closure is not outweighed by the rest of
  /// the face. Needs a rig with a `lips` region (refused before anything is written otherwise).
  double lip_weight = 1.0;
};

/// What a stage section accepts beside the common keys (StageSection::keys, a bit set).
enum StageKeys : unsigned {
  kStageGenerates = 1u << 0,  ///< `select: generated_lve` (the stage generates motion in validation)
  kStageLipWeight = 1u << 1,  ///< `lip_weight`
  kStageVqLoss = 1u << 2,     ///< `recon_loss`, `quant_loss_weight` (stage 1)
  kStageFeedback = 1u << 3,   ///< `feedback`, `scheduled_sampling` (stage 2)
};

/// One `train.<name>` section: the stage's defaults and the keys it accepts. The table of every
/// stage section (stage_sections()) is the one place a stage's settings are named: TrainConfig's
/// sections, its reader, `TrainConfig::stage`, `safe_resume_keys` and the error messages are made
/// from it, and every family's stages (train/family.h) must have one.
struct StageSection {
  std::string name;  ///< train.<name>; the `--stage` value of the stage it configures
  std::string what;  ///< a few words for messages ("stage 1: the VQ-VAE")
  StageTrainConfig defaults;
  unsigned keys = 0;     ///< StageKeys beyond the common ones
  bool in_train = true;  ///< read from an experiment's `train:` (false: `pretrain encoder`'s own file)
};

/// Every stage section: vqvae, phonemenet, faceformer, codetalker, then encoder (the text encoder's
/// pretraining), then those add_stage_section added.
const std::vector<StageSection>& stage_sections();
/// The section `name`, or nullptr.
const StageSection* find_stage_section(const std::string& name);
/// Adds a section (a new family's stage). ConfigError when the name is taken or not a key name.
void add_stage_section(const StageSection& section);
/// Removes a section add_stage_section added (the built-in ones stay: ConfigError).
void remove_stage_section(const std::string& name);

/// `train:` every stage.
struct TrainConfig {
  /// Every in_train stage section with its defaults, by name.
  std::map<std::string, StageTrainConfig> stages;
  int workers = 0;        ///< reserved: background loading threads
  std::string vqvae_run;  ///< `model.vqvae_run`: stage-1 run dir for stage 2; "" = <run.dir>/vqvae

  TrainConfig();  ///< every section at its defaults
  /// The section of a stage by name; ConfigError listing the sections otherwise.
  const StageTrainConfig& stage(const std::string& name) const;
  StageTrainConfig& stage(const std::string& name);
};

/// Reads `train:` strictly (calls reader.finish()). `vqvae_run` is not read here (model section).
TrainConfig train_config_from(ConfigReader& reader);
/// One stage section with `defaults` for absent keys; `stage` names its StageSection (its keys).
StageTrainConfig stage_train_config_from(ConfigReader& reader, const StageTrainConfig& defaults,
                                         const std::string& stage);

/// Key paths that `--resume` accepts with a changed value: per stage section epochs, max_steps,
/// log_every, val_every, checkpoint_every, checkpoint_steps; train.workers, run.threads, run.device,
/// run.dist_backend, run.dist_timeout_s, data.cache_dir, and run.dir (where the run is, not what it
/// is, so a moved run resumes).
std::vector<std::string> safe_resume_keys();

}  // namespace phonemenet
