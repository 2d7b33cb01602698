#pragma once
/// What the speech-driven families (family_faceformer.cpp, family_codetalker.cpp; modules/faceformer.h,
/// modules/codetalker.h) share: the start of their training stage, the speech of each chunk, and the
/// wav2vec 2.0 front end's initialisation.
///
/// Run folders: <run.dir>/faceformer/ and <run.dir>/codetalker/ (train/family.h). The corpus' chunks
/// get their speech from datasets/corpus_audio.h; training and validation chunks without audio are
/// skipped with a count (logged and recorded in run.json: audio_skipped_chunks, audio_missing); the
/// test chunks are kept (the evaluator reads their speech itself).
#include <nlohmann/json.hpp>
#include <torch/types.h>

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "datasets/torch_dataset.h"
#include "phonemenet/modules/audio_frontend.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/stages.h"

namespace phonemenet {

/// The speech of every corpus sample (index = PreparedCorpus::samples index; undefined = none).
using ChunkAudioTable = std::shared_ptr<const std::vector<torch::Tensor>>;

/// model.frontend kind wav2vec2 (modules/wav2vec2.h): loads the converted weights named by
/// model.frontend.wav2vec2_weights (`weights`) into `frontend` (ConfigError when the file is missing,
/// DataError listing the keys when it has another layout), or warns when `wav2vec2_init` is "random".
/// Returns the weights path, "random", or "" for other kinds. Training a speech family calls it on the
/// fresh model.
std::string init_wav2vec2_frontend(AudioFrontendImpl& frontend, const std::string& weights,
                                   const std::string& stage);

/// The speech of a batch: [B, A] float32 (rows zero-padded), from the per-sample table.
torch::Tensor batch_audio(const ChunkAudioTable& audio, const CorpusBatch& batch, const torch::Device& device,
                          const std::string& stage);

/// What a speech family's stage trains from.
struct SpeechStageStart {
  StageStart start;                              ///< rig and lock (its corpus is released: see `corpus`)
  std::shared_ptr<const PreparedCorpus> corpus;  ///< without the training/validation chunks lacking audio
  ChunkAudioTable audio;                         ///< follows corpus' sample indices
  std::optional<CorpusDataset> train, val;
  nlohmann::json info;  ///< run.json facts (stage_run_info + family, front end, audio counts)
  std::string dir;      ///< the stage folder (created; train.log attached when asked)
  torch::Device device = torch::kCPU;
  int64_t motion_dim = 0, subjects = 0;
};

/// The training stage of a speech family: its model (a module holder), the chunks' speech, and how a
/// batch becomes a loss: `loss(model, wave [B, A], batch)` (its terms name the parts).
template <class Holder>
class SpeechTrainStage : public TrainStage {
 public:
  using LossFn = std::function<LossTerms(Holder&, const torch::Tensor& wave, const CorpusBatch& batch)>;
  SpeechTrainStage(std::string name, Holder model, ChunkAudioTable audio, LossFn loss)
      : name_(std::move(name)), model_(std::move(model)), audio_(std::move(audio)), loss_(std::move(loss)) {}
  std::string name() const override { return name_; }
  torch::nn::Module& module() override { return *model_; }
  std::vector<torch::Tensor> trainable_parameters() override { return requiring_grad(*model_); }
  void set_training(bool training) override { model_->train(training); }
  LossTerms loss(const CorpusBatch& b) override {
    return loss_(model_, batch_audio(audio_, b, b.motion.device(), name_), b);
  }

 private:
  std::string name_;
  Holder model_;
  ChunkAudioTable audio_;
  LossFn loss_;
};

/// A SpeechModel over a module holder whose module has generate(wave, frames, subject).
template <class Holder>
class SpeechModelOf : public SpeechModel {
 public:
  explicit SpeechModelOf(Holder model) : model_(std::move(model)) {}
  torch::Tensor generate(const torch::Tensor& wave, int64_t frames, const torch::Tensor& subject) override {
    return model_->generate(wave, frames, subject);
  }

 private:
  Holder model_;
};

/// A speech family's `load`: `model` (built from the run's header) with the header's checkpoint loaded,
/// on `device`, in eval mode.
template <class Holder>
std::shared_ptr<SpeechModel> loaded_speech_model(Holder model, const RunHeader& header,
                                                 const torch::Device& device) {
  load_checkpoint(header.checkpoint, *model, nullptr);
  model->to(device);
  model->eval();
  return std::make_shared<SpeechModelOf<Holder>>(model);
}

/// A speech family of one stage, `name`, trained by `train` and loaded by `load`.
ModelFamily speech_family(const std::string& name, decltype(ModelFamily::train) train,
                          decltype(ModelFamily::load_speech) load);

/// start_stage, then the chunks' speech (DataError when no training chunk has any, naming the corpus),
/// the run facts, the stage folder and its log file (`log_file`).
SpeechStageStart start_speech_stage(const ExperimentConfig& cfg, const TrainRunOptions& options,
                                    bool log_file);

}  // namespace phonemenet
