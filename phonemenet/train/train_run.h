#pragma once
/// `phonemenet train`: one stage of an experiment, end to end, by the family that owns the stage
/// (train/family.h). Prepares the corpus (cache), loads the rig, builds the datasets and the stage's
/// model from the config, and runs the Trainer in the stage folder of the run directory:
///
///   <run.dir>/vqvae/        stage 1 (VQ-VAE)
///   <run.dir>/phonemenet/   stage 2; it loads the stage-1 run named by `model.vqvae_run`
///                           (default <run.dir>/vqvae) and checks its vertex count, rig and code layout
///   <run.dir>/faceformer/, <run.dir>/codetalker/   the speech-driven baselines (train/speech_family.h;
///                           CodeTalker uses the same stage-1 run)
///
/// Each stage folder holds what inference needs: config.yaml (resolved), run.json (stage, git
/// revision, vertex count, motion dimension, rig spec and name, subjects with ids, symbol table,
/// fps, code layout), metrics.jsonl, train.log and checkpoints/{last,best,epoch_NNNN}.pt.
#include <nlohmann/json.hpp>

#include <string>

#include "phonemenet/config/experiment.h"
#include "phonemenet/train/trainer.h"

namespace phonemenet {

struct TrainRunOptions {
  std::string stage = "vqvae";  ///< a family's stage: vqvae | phonemenet | faceformer | codetalker
  bool resume = false;          ///< continue <stage dir>/checkpoints/last.pt
  std::string git_revision;     ///< recorded in run.json
  bool progress = true;         ///< per-epoch progress bar
  bool handle_signals = true;   ///< SIGINT/SIGTERM write a checkpoint and stop cleanly
};

/// <run.dir>/<stage>.
std::string stage_run_dir(const ExperimentConfig& cfg, const std::string& stage);

/// The stage-1 run a stage-2 config uses: model.vqvae_run, else <run.dir>/vqvae.
std::string vqvae_run_dir(const ExperimentConfig& cfg);

/// Data parallel: when WORLD_SIZE is set (train/distributed.h) every rank calls this; they meet
/// in a c10d process group (run.dist_backend, run.dist_timeout_s), rank 0 prepares the corpus
/// cache first, only rank 0 logs at info level, writes train.log, checkpoints and metrics; the
/// gradients are averaged in the Trainer's gradient_hook. A "cuda" device becomes cuda:LOCAL_RANK.
/// Trains one stage (see the file comment). Adds a log file sink <stage dir>/train.log when
/// `log_file` is true. Throws ConfigError / DataError for bad input (missing or mismatching
/// stage-1 run, zero training samples, --resume with a changed config, a NaN loss, ...).
TrainResult train_experiment(const ExperimentConfig& cfg, const TrainRunOptions& options,
                             bool log_file = true);

}  // namespace phonemenet
