// What the speech-driven families share: the start of a stage with the chunks' speech, wav2vec 2.0 init.
#include "phonemenet/train/speech_family.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <algorithm>
#include <filesystem>

#include "datasets/corpus_audio.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/formats/audio_input.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/wav2vec2.h"
#include "phonemenet/train/checkpoint.h"

namespace phonemenet {

std::string init_wav2vec2_frontend(AudioFrontendImpl& frontend, const std::string& weights,
                                   const std::string& stage) {
  const AudioFrontendOptions& o = frontend.options;
  if (o.kind() != "wav2vec2") return "";
  TORCH_CHECK(frontend.wav2vec2, stage, ": wav2vec2 front end not built");
  if (o.wav2vec2_init() == "random") {
    spdlog::warn(
        "{}: wav2vec 2.0 front end starts from RANDOM weights (model.frontend.wav2vec2_init: random); "
        "the references fine-tune pretrained wav2vec2-base-960h",
        stage);
    return "random";
  }
  if (!std::filesystem::is_regular_file(weights))
    throw ConfigError("model.frontend.wav2vec2_weights: file not found: '" + weights +
                      "' (convert a Hugging Face or torchaudio checkpoint with scripts/convert_wav2vec2.py)");
  const SafetensorsFile f = read_safetensors(weights);
  load_wav2vec2_weights(*frontend.wav2vec2, f.tensors, weights);
  spdlog::info("{}: wav2vec 2.0 weights loaded from {} ({} tensors; CNN frozen)", stage, weights,
               f.tensors.size());
  return weights;
}

torch::Tensor batch_audio(const ChunkAudioTable& audio, const CorpusBatch& b, const torch::Device& device,
                          const std::string& stage) {
  TORCH_CHECK(audio, stage, ": no audio table");
  int64_t n = 1;
  for (int64_t i : b.indices) {
    const torch::Tensor& a = audio->at(static_cast<size_t>(i));
    TORCH_CHECK(a.defined(), stage, ": corpus sample ", i, " has no audio");
    n = std::max<int64_t>(n, a.size(0));
  }
  torch::Tensor out = torch::zeros({static_cast<int64_t>(b.indices.size()), n}, torch::kFloat);
  for (size_t k = 0; k < b.indices.size(); ++k) {
    const torch::Tensor& a = (*audio)[static_cast<size_t>(b.indices[k])];
    out[static_cast<int64_t>(k)].narrow(0, 0, a.size(0)).copy_(a);
  }
  return out.to(device);
}

ModelFamily speech_family(const std::string& name, decltype(ModelFamily::train) train,
                          decltype(ModelFamily::load_speech) load) {
  ModelFamily f;
  f.name = name;
  f.input = FamilyInput::kSpeech;
  f.stages = {name};
  f.train = train;
  f.load_speech = load;
  return f;
}

SpeechStageStart start_speech_stage(const ExperimentConfig& cfg, const TrainRunOptions& o, bool log_file) {
  namespace fs = std::filesystem;
  SpeechStageStart s;
  s.start = start_stage(cfg, o.stage);
  s.dir = stage_run_dir(cfg, o.stage);
  s.device = torch::Device(cfg.run.device);
  const PreparedCorpus& full = s.start.corpus;
  ChunkAudio audio = load_chunk_audio(full, cfg.data, {Split::kTrain, Split::kVal}, cfg.data.frame_tolerance);
  for (const auto& c : audio.conversions) spdlog::info("{}: audio {}", o.stage, c);
  nlohmann::json missing = nlohmann::json::array();
  for (const auto& m : audio.missing) {
    spdlog::warn("{}: skipped (no audio): {}: {}", o.stage, m.file, m.reason);
    missing.push_back({{"file", m.file}, {"reason", m.reason}});
  }
  // The corpus without the training/validation chunks that have no audio (test chunks are kept:
  // the evaluator reads their speech itself); the audio table follows the new sample indices.
  auto kept = std::make_shared<PreparedCorpus>(full);
  kept->samples.clear();
  kept->splits.clear();
  auto table = std::make_shared<std::vector<torch::Tensor>>();
  int64_t skipped = 0, train_total = 0;
  for (size_t i = 0; i < full.samples.size(); ++i) {
    const bool used = full.splits[i] == Split::kTrain || full.splits[i] == Split::kVal;
    train_total += full.splits[i] == Split::kTrain;
    if (used && !audio.samples[i].defined()) {
      ++skipped;
      continue;
    }
    kept->samples.push_back(full.samples[i]);
    kept->splits.push_back(full.splits[i]);
    table->push_back(audio.samples[i]);
  }
  if (skipped > 0)
    spdlog::warn("{}: {} chunk(s) of {} utterance(s) without audio skipped", o.stage, skipped,
                 audio.missing.size());
  s.corpus = kept;
  s.audio = table;
  s.start.corpus = PreparedCorpus();  // the full corpus is not needed after this: free it
  auto tokenizer = std::make_shared<const Tokenizer>(cfg.model.text_encoder.symbols);
  s.train.emplace(s.corpus, Split::kTrain, s.start.rig, tokenizer);
  s.val.emplace(s.corpus, Split::kVal, s.start.rig, tokenizer);
  if (s.train->size().value() == 0)
    throw DataError(cfg.data.root + ": zero training chunks with audio (" + std::to_string(train_total) +
                    " training chunks, " + std::to_string(audio.missing.size()) +
                    " utterances without audio; the audio-driven baselines need <utt>.wav beside each take)");
  s.motion_dim = s.train->motion_dim();
  s.subjects = static_cast<int64_t>(s.corpus->subjects.size());
  s.info = stage_run_info(cfg, o, *s.start.rig, s.corpus->subjects, s.motion_dim);
  s.info["family"] = o.stage;
  s.info["frontend"] = cfg.model.frontend.kind();
  s.info["audio_rate"] = kSpeechSampleRate;
  s.info["audio_utterances"] = audio.utterances;
  s.info["audio_skipped_chunks"] = skipped;
  s.info["audio_missing"] = missing;
  fs::create_directories(s.dir);
  if (log_file) add_log_file(s.dir + "/train.log");
  spdlog::info("train {}: {} -> {} ({} training chunks with audio, {} vertices, {} subjects, front end {})",
               o.stage, cfg.data.root, s.dir, s.train->size().value(), s.motion_dim / 3, s.subjects,
               cfg.model.frontend.kind());
  return s;
}

}  // namespace phonemenet
