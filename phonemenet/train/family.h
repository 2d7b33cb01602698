#pragma once
/// Model families: the one seam behind which PhonemeNet and the audio-driven baselines sit.
///
/// A family says which `phonemenet train --stage` values it owns, how each stage trains, what drives
/// its model at inference (text or speech) and, for a speech-driven family, how a trained run loads.
/// Everything that asks "which kind of run is this?" (train, evaluate, synthesize, experiment) asks
/// this registry, so a new family is its file plus its line in the list of family.cpp:
///
///   family_phonemenet.cpp   stages vqvae, phonemenet   text   (load_text; run_loader.h load_run)
///   family_faceformer.cpp   stage faceformer           speech
///   family_codetalker.cpp   stage codetalker           speech (uses the shared stage-1 VQ-VAE)
///
/// Its config sections live in config/ beside the others: model.<name> (model_config.h or
/// baseline_config.h) and one train.<stage> section per stage in the stage-section table
/// (config/train_config.cpp: its defaults and the keys it accepts, from which TrainConfig::stage,
/// safe_resume_keys and the messages are made).
///
/// Run folders: <run.dir>/<stage>/ with config.yaml, run.json (`stage` = the stage name), metrics.jsonl,
/// train.log and checkpoints/. A family's final stage names its runs: a folder whose run.json says
/// `stage: faceformer` is a FaceFormer run.
#include <nlohmann/json.hpp>
#include <torch/types.h>

#include <memory>
#include <string>
#include <vector>

#include "datasets/corpus.h"
#include "datasets/rig.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/config/model_config.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/train/train_run.h"

namespace phonemenet {

class Collectives;
class RunDirLock;

/// What drives a family's model at inference.
enum class FamilyInput {
  kText,   ///< phones and durations (PhonemeNet)
  kSpeech  ///< a waveform (FaceFormer, CodeTalker)
};

/// A trained speech-driven model.
class SpeechModel {
 public:
  virtual ~SpeechModel() = default;
  /// Autoregressive prediction (no grad): wave [1, S] float32 16 kHz normalised on the model's
  /// device, `frames` motion frames, subject [1] int64 → deltas [1, frames, V·3].
  virtual torch::Tensor generate(const torch::Tensor& wave, int64_t frames, const torch::Tensor& subject) = 0;
};

/// A trained speech-driven run (RunHeader: train/run_loader.h), ready for inference.
struct LoadedSpeechRun : RunHeader {
  std::shared_ptr<SpeechModel> model;
  torch::Device device = torch::kCPU;
  /// wave [S] float32 16 kHz, `frames`, subject row → deltas [frames, V·3] float32 on the CPU.
  torch::Tensor predict(const torch::Tensor& wave, int64_t frames, int64_t subject) const;
};

/// One model family (see the file comment).
struct ModelFamily {
  std::string name;  ///< names its runs: run.json `stage` of its final stage folder
  FamilyInput input = FamilyInput::kText;
  std::vector<std::string> stages;  ///< the --stage values it trains, in order; the last one is `name`
  /// Trains one of `stages` (train_experiment's contract).
  TrainResult (*train)(const ExperimentConfig& cfg, const TrainRunOptions& options, bool log_file) = nullptr;
  /// Speech families: builds the model of a run from its header and loads header.checkpoint into it
  /// (eval mode, on `device`).
  std::shared_ptr<SpeechModel> (*load_speech)(const RunHeader& header, const torch::Device& device) = nullptr;
  /// Text families: builds the model of a run whose header `run` holds (run_loader.h LoadedRun: a
  /// PhonemeNet and its symbol table) and loads run.checkpoint into it (eval mode, on `device`).
  /// load_run finds a run's text family through this slot, as load_speech_run does through load_speech.
  void (*load_text)(LoadedRun& run, const torch::Device& device) = nullptr;
};

/// Every family, in the order `--stage` lists them (the built-ins, then those add_model_family added).
const std::vector<ModelFamily>& model_families();
/// Adds a family (a plug-in, or a test's toy). ConfigError when its last stage is not its name, a
/// stage has no train.<stage> section (config/train_config.h add_stage_section) or is another's.
void add_model_family(const ModelFamily& family);
/// Removes a family add_model_family added (the built-ins stay: ConfigError).
void remove_model_family(const std::string& name);

/// Every stage of every family, in order ("vqvae", "phonemenet", "faceformer", "codetalker").
std::vector<std::string> training_stages();

/// The family that trains `stage`. ConfigError listing the stages for an unknown one.
const ModelFamily& family_of_stage(const std::string& stage);

/// The family of the run in `dir` (the stage folder itself, or a run dir holding one family's final
/// stage folder, tried in registry order), or nullptr when there is none.
const ModelFamily* family_of_run(const std::string& dir);

/// The text family (one with load_text) whose run is in `dir`, found as family_of_run finds any; when
/// none matches, the first text family (whose absent folder read_run_header then reports); nullptr when
/// no family can load text-driven runs.
const ModelFamily* text_family_of_run(const std::string& dir);

/// Loads a speech-driven run (`dir` = its stage folder, or the run dir holding it). DataError when
/// `dir` holds no run of a speech family.
LoadedSpeechRun load_speech_run(const std::string& dir, const std::string& device = "cpu",
                                const std::string& which = "best");

/// The start every stage shares, in this order: the rig (data.rig), the vertex layout of mesh
/// corpora, the stage folder's writer lock (main rank only), the prepared corpus (cache checked or
/// rebuilt; with `dp`, rank 0 first and the others after a barrier).
struct StageStart {
  std::shared_ptr<const BlendshapeRig> rig;
  std::unique_ptr<RunDirLock> lock;
  PreparedCorpus corpus;
  StageStart();
  StageStart(StageStart&&) noexcept;
  StageStart& operator=(StageStart&&) noexcept;
  ~StageStart();
};
StageStart start_stage(const ExperimentConfig& cfg, const std::string& stage, bool main_rank = true,
                       Collectives* dp = nullptr);

/// The stage-1 run a stage uses (model.vqvae_run, else <run.dir>/vqvae), resolved to its stage folder.
/// DataError before anything is written when it is not there; `who` names the user in the message.
std::string require_stage1_run(const ExperimentConfig& cfg, const std::string& who);

/// The frozen stage 1 of a stage that decodes through the VQ-VAE (PhonemeNet, CodeTalker): the file
/// model.vqvae.weights (a converted CodeTalker stage-1 checkpoint, scripts/convert_codetalker.py; its
/// sizes from model.vqvae and the data's vertex count) or the stage-1 run (model.vqvae_run, else
/// <run.dir>/vqvae).
struct Stage1 {
  VqVae model{nullptr};     ///< eval mode
  std::string source;       ///< the file, or the run's stage folder
  bool from_file = false;   ///< model.vqvae.weights
  std::string config_yaml;  ///< the resolved config whose model.vqvae built it (run.json vqvae_config)
  nlohmann::json info;      ///< the stage-1 run's run.json (null for a file)
};

/// Where the stage 1 comes from, checked before anything is written: ConfigError for a missing file or
/// both keys set, DataError for a missing run (require_stage1_run). `who` names the user in messages.
std::string locate_stage1(const ExperimentConfig& cfg, const std::string& who);

/// Loads the stage 1 `located` for `vertices` modelled vertices. DataError when the file models another
/// vertex count or does not fit model.vqvae (every mis-shaped, missing or unexpected key listed);
/// ConfigError for a converted CodeTalker file without model.vqvae.codetalker_compat: true.
Stage1 load_stage1(const ExperimentConfig& cfg, const std::string& located, int64_t vertices);

/// model.text_encoder.weights into `encoder` (a converted SpeechBrain checkpoint or a
/// `pretrain encoder` file; "" = nothing to load), then model.text_encoder.frozen: true freezes it
/// (false leaves the parameters as they are: PhonemeNet's duration predictor stays frozen). ConfigError when
/// the file is missing or was made for another symbol table; DataError when its tensors do not fit the
/// encoder's sizes (every missing, unexpected or mis-shaped key listed, with the sizes the file's
/// metadata records). Returns the file's facts for run.json ({file, checksum, metadata}; null for "").
nlohmann::json load_text_encoder_weights(TextEncoderImpl& encoder, const TextEncoderSection& section);

/// The run.json facts every stage records: git, vertices, motion_dim, rig (spec, name, vertex count),
/// fps, data_root, format and the subjects with their ids.
nlohmann::json stage_run_info(const ExperimentConfig& cfg, const TrainRunOptions& options,
                              const BlendshapeRig& rig, const std::vector<std::string>& subjects,
                              int64_t motion_dim);

/// A stage-1 run must have been trained on the same vertices and rig (the rig's vertex count too, when
/// the stage-1 run records it; and, when given, the same code layout) as the stage that uses it. DataError
/// listing every difference (stage-1 run vs this config).
void check_stage1_fits(const std::string& vq_dir, const nlohmann::json& vq_info, const nlohmann::json& info,
                       const nlohmann::json& vq_layout = {}, const nlohmann::json& wanted_layout = {});

/// TrainerOptions from the config and the options (dir, device, seed, resume, progress, signals).
TrainerOptions stage_trainer_options(const ExperimentConfig& cfg, const TrainRunOptions& options,
                                     const StageTrainConfig& train, const std::string& dir,
                                     const torch::Device& device);

}  // namespace phonemenet
