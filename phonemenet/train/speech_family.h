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

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "datasets/torch_dataset.h"
#include "phonemenet/modules/audio_frontend.h"
#include "phonemenet/train/family.h"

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

/// The parameters of `m` that require a gradient.
std::vector<torch::Tensor> requiring_grad(const torch::nn::Module& m);

/// What a speech family's stage trains from.
struct SpeechStageStart {
  StageStart start;                ///< rig, lock (the corpus moved into `corpus`)
  std::shared_ptr<const PreparedCorpus> corpus;  ///< without the training/validation chunks lacking audio
  ChunkAudioTable audio;           ///< follows corpus' sample indices
  std::optional<CorpusDataset> train, val;
  nlohmann::json info;             ///< run.json facts (stage_run_info + family, front end, audio counts)
  std::string dir;                 ///< the stage folder (created; train.log attached when asked)
  torch::Device device = torch::kCPU;
  int64_t motion_dim = 0, subjects = 0;
};

/// start_stage, then the chunks' speech (DataError when no training chunk has any, naming the corpus),
/// the run facts, the stage folder and its log file (`log_file`).
SpeechStageStart start_speech_stage(const ExperimentConfig& cfg, const TrainRunOptions& options, bool log_file);

}  // namespace phonemenet
