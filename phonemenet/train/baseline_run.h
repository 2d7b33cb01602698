#pragma once
/// The audio-driven baselines of Table 2 (FaceFormer, CodeTalker stage 2; modules/faceformer.h,
/// modules/codetalker.h): their TrainStage plug-ins, `phonemenet train --stage faceformer|codetalker`,
/// and loading a trained baseline run for evaluation and synthesis.
///
/// Run folders: <run.dir>/faceformer/ and <run.dir>/codetalker/ (same files as the PhonemeNet stages:
/// config.yaml, run.json with `stage` = the family, metrics.jsonl, train.log, checkpoints/). The
/// CodeTalker stage loads the frozen stage-1 VQ-VAE named by model.vqvae_run (the one PhonemeNet
/// uses; default <run.dir>/vqvae) and keeps it inside its checkpoints, so the folder is self-contained.
/// The corpus' chunks get their speech from datasets/corpus_audio.h; chunks without audio are
/// skipped with a count (logged and recorded in run.json: audio_skipped_chunks, audio_missing).
#include <nlohmann/json.hpp>

#include <memory>
#include <string>
#include <vector>

#include "datasets/rig.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/modules/codetalker.h"
#include "phonemenet/modules/faceformer.h"
#include "phonemenet/train/train_run.h"
#include "phonemenet/train/trainer.h"

namespace phonemenet {

/// The speech of every corpus sample (index = PreparedCorpus::samples index; undefined = none).
using ChunkAudioTable = std::shared_ptr<const std::vector<torch::Tensor>>;

/// model.frontend kind wav2vec2 (modules/wav2vec2.h): loads the converted weights named by
/// `wav2vec2_weights` into `frontend` (ConfigError when the file is missing, DataError listing the
/// keys when it has another layout), or warns when `wav2vec2_init` is "random". Returns the weights
/// path, "random", or "" for other kinds. Training a baseline calls it on the fresh model.
std::string init_wav2vec2_frontend(AudioFrontendImpl& frontend, const std::string& stage);

/// "faceformer" | "codetalker".
bool is_baseline_stage(const std::string& stage);

/// FaceFormer: MSE of the deltas (teacher forcing, or the autoregressive rollout). Term: motion.
class FaceFormerStage : public TrainStage {
 public:
  /// `audio`: the speech of the corpus' samples (batches carry corpus indices).
  FaceFormerStage(FaceFormer model, ChunkAudioTable audio)
      : model_(std::move(model)), audio_(std::move(audio)) {}
  std::string name() const override { return "faceformer"; }
  torch::nn::Module& module() override { return *model_; }
  std::vector<torch::Tensor> trainable_parameters() override;
  void set_training(bool training) override { model_->train(training); }
  LossTerms loss(const CorpusBatch& batch) override;

 private:
  FaceFormer model_;
  ChunkAudioTable audio_;
};

/// CodeTalker stage 2: motion MSE + reg_weight · feature regularisation. Terms: motion, reg.
class CodeTalkerStage : public TrainStage {
 public:
  CodeTalkerStage(CodeTalker model, ChunkAudioTable audio)
      : model_(std::move(model)), audio_(std::move(audio)) {}
  std::string name() const override { return "codetalker"; }
  torch::nn::Module& module() override { return *model_; }
  std::vector<torch::Tensor> trainable_parameters() override;
  void set_training(bool training) override { model_->train(training); }
  LossTerms loss(const CorpusBatch& batch) override;

 private:
  CodeTalker model_;
  ChunkAudioTable audio_;
};

/// `phonemenet train --stage faceformer|codetalker` (see the file comment). Throws ConfigError /
/// DataError for bad input (no training chunk with audio, audio/motion length mismatch, missing or
/// mismatching stage-1 run, ...).
TrainResult train_baseline_experiment(const ExperimentConfig& cfg, const TrainRunOptions& options,
                                      bool log_file = true);

/// A trained baseline run, ready for inference.
struct LoadedBaselineRun {
  std::string dir, checkpoint, family;  ///< stage folder, checkpoint file, "faceformer" | "codetalker"
  ExperimentConfig config;
  nlohmann::json info;                       ///< run.json
  FaceFormer faceformer{nullptr};            ///< set for family faceformer (eval mode)
  CodeTalker codetalker{nullptr};            ///< set for family codetalker (eval mode)
  std::shared_ptr<const BlendshapeRig> rig;  ///< data.rig of the run
  std::vector<std::string> subjects;         ///< style table: id = index
  int64_t vertices = 0;
  int fps = 30;
  torch::Device device = torch::kCPU;

  /// Autoregressive prediction (no grad): wave [S] float32 16 kHz normalised, `frames` motion frames,
  /// subject row → deltas [frames, V·3] float32 on the CPU.
  torch::Tensor predict(const torch::Tensor& wave, int64_t frames, int64_t subject) const;
  /// Row of a subject name; "" = 0. DataError listing the run's subjects for an unknown name.
  int64_t subject_row(const std::string& name) const;
};

/// The family of a run directory (the stage folder itself, or a run dir holding one stage folder):
/// "phonemenet", "faceformer", "codetalker" or "" when none is found. Looks at run.json's `stage`.
std::string run_family(const std::string& dir);

/// Loads a baseline run (`dir` = the stage folder or the run dir holding faceformer/ or codetalker/).
LoadedBaselineRun load_baseline_run(const std::string& dir, const std::string& device = "cpu",
                                    const std::string& which = "best");

}  // namespace phonemenet
