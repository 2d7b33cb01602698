// The audio-driven baselines: training stages, `train --stage faceformer|codetalker`, loading runs.
#include "phonemenet/train/baseline_run.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <algorithm>
#include <filesystem>

#include "datasets/cache.h"
#include "datasets/corpus.h"
#include "datasets/corpus_audio.h"
#include "phonemenet/config/baseline_config.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/formats/audio_input.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/wav2vec2.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/run_loader.h"

namespace phonemenet {

namespace baseline_run_detail {

std::vector<torch::Tensor> requiring_grad(const torch::nn::Module& m) {
  std::vector<torch::Tensor> out;
  for (const auto& p : m.parameters(true))
    if (p.requires_grad()) out.push_back(p);
  return out;
}

/// The speech of a batch: [B, A] float32 (rows zero-padded), from the per-sample table.
torch::Tensor batch_audio(const ChunkAudioTable& audio, const CorpusBatch& b, const torch::Device& device,
                          const char* stage) {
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

nlohmann::json read_json(const std::string& path) {
  try {
    return nlohmann::json::parse(read_file_bytes(path));
  } catch (const nlohmann::json::exception& e) {
    throw DataError(path + ": not valid JSON: " + e.what());
  }
}

}  // namespace baseline_run_detail

std::string init_wav2vec2_frontend(AudioFrontendImpl& frontend, const std::string& stage) {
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
  const std::string& path = o.wav2vec2_weights();
  if (!std::filesystem::is_regular_file(path))
    throw ConfigError("model.frontend.wav2vec2_weights: file not found: '" + path +
                      "' (convert a Hugging Face or torchaudio checkpoint with scripts/convert_wav2vec2.py)");
  const SafetensorsFile f = read_safetensors(path);
  load_wav2vec2_weights(*frontend.wav2vec2, f.tensors, path);
  spdlog::info("{}: wav2vec 2.0 weights loaded from {} ({} tensors; CNN frozen)", stage, path,
               f.tensors.size());
  return path;
}

bool is_baseline_stage(const std::string& stage) {
  return stage == "faceformer" || stage == "codetalker";
}

std::vector<torch::Tensor> FaceFormerStage::trainable_parameters() {
  return baseline_run_detail::requiring_grad(*model_);
}

LossTerms FaceFormerStage::loss(const CorpusBatch& b) {
  const torch::Tensor wave = baseline_run_detail::batch_audio(audio_, b, b.motion.device(), "faceformer");
  const torch::Tensor pred = model_->forward(wave, b.motion, b.subject, b.frame_lengths);
  LossTerms t;
  t.total = masked_mse(pred, b.motion, b.frame_lengths);
  t.terms = {{"motion", t.total.detach()}};
  return t;
}

std::vector<torch::Tensor> CodeTalkerStage::trainable_parameters() {
  return baseline_run_detail::requiring_grad(*model_);
}

LossTerms CodeTalkerStage::loss(const CorpusBatch& b) {
  const torch::Tensor wave = baseline_run_detail::batch_audio(audio_, b, b.motion.device(), "codetalker");
  const CodeTalkerOutput out = model_->forward(wave, b.motion, b.subject, b.frame_lengths);
  const CodeTalkerLosses l = codetalker_loss(out, b.motion, b.frame_lengths, model_->options);
  LossTerms t;
  t.total = l.total;
  t.terms = {{"motion", l.motion.detach()}, {"reg", l.reg.detach()}};
  return t;
}

TrainResult train_baseline_experiment(const ExperimentConfig& cfg, const TrainRunOptions& o, bool log_file) {
  namespace fs = std::filesystem;
  if (!is_baseline_stage(o.stage))
    throw ConfigError("--stage: expected faceformer or codetalker, got " + quote(o.stage));
  const bool ff = o.stage == "faceformer";
  const StageTrainConfig& tc = ff ? cfg.train.faceformer : cfg.train.codetalker;
  const std::string dir = stage_run_dir(cfg, o.stage);
  const torch::Device device(cfg.run.device);

  std::string vq_dir;
  if (!ff) {
    vq_dir = vqvae_run_dir(cfg);
    if (!fs::is_directory(vq_dir))
      throw DataError(vq_dir +
                      ": stage-1 run directory not found (CodeTalker uses the stage-1 VQ-VAE of "
                      "PhonemeNet: train it with --stage vqvae, or set model.vqvae_run)");
    vq_dir = resolve_stage_dir(vq_dir, "vqvae");
  }

  auto rig = std::make_shared<const BlendshapeRig>(BlendshapeRig::load(cfg.data.rig));
  VertexLayout layout;
  if (cfg.data.format == "meshes") {
    layout.num_vertices = rig->num_vertices();
    layout.mask = rig->mask();
  }
  // One writer per run directory, taken before the cache or the log is touched.
  const std::unique_ptr<RunDirLock> lock = lock_run_dir(dir, "train --stage " + o.stage);
  const std::string cache = corpus_cache_path(cfg.data, cfg.run.dir);
  PrepareResult prepared = prepare_corpus(cfg.data, cache, layout);
  if (!prepared.rebuilt_because.empty())
    spdlog::warn("the corpus cache failed its content check and was rebuilt: {}", prepared.rebuilt_because);
  const PreparedCorpus& full = prepared.corpus;
  ChunkAudio audio = load_chunk_audio(full, cfg.data, {Split::kTrain, Split::kVal}, cfg.data.frame_tolerance);
  for (const auto& c : audio.conversions) spdlog::info("{}: audio {}", o.stage, c);
  nlohmann::json missing = nlohmann::json::array();
  for (const auto& m : audio.missing) {
    spdlog::warn("{}: skipped (no audio): {}: {}", o.stage, m.file, m.reason);
    missing.push_back({{"file", m.file}, {"reason", m.reason}});
  }
  // The corpus without the training/validation chunks that have no audio (test chunks are kept:
  // the evaluator reads their speech itself); the audio table follows the new sample indices.
  auto kept = std::make_shared<PreparedCorpus>();
  *kept = full;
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
  std::shared_ptr<const PreparedCorpus> corpus = kept;
  auto tokenizer = std::make_shared<const Tokenizer>(cfg.model.text_encoder.symbols);
  CorpusDataset train(corpus, Split::kTrain, rig, tokenizer);
  CorpusDataset val(corpus, Split::kVal, rig, tokenizer);
  if (train.size().value() == 0)
    throw DataError(cfg.data.root + ": zero training chunks with audio (" + std::to_string(train_total) +
                    " training chunks, " + std::to_string(audio.missing.size()) +
                    " utterances without audio; the audio-driven baselines need <utt>.wav beside each take)");

  const int64_t motion_dim = train.motion_dim();
  const int64_t vertices = motion_dim / 3;
  nlohmann::json info = {{"git", o.git_revision},
                         {"family", o.stage},
                         {"vertices", vertices},
                         {"motion_dim", motion_dim},
                         {"rig", cfg.data.rig},
                         {"rig_name", rig->name()},
                         {"rig_vertices", rig->num_vertices()},
                         {"fps", cfg.data.fps},
                         {"data_root", cfg.data.root},
                         {"format", cfg.data.format},
                         {"frontend", cfg.model.frontend.kind()},
                         {"audio_rate", kSpeechSampleRate},
                         {"audio_utterances", audio.utterances},
                         {"audio_skipped_chunks", skipped},
                         {"audio_missing", missing}};
  nlohmann::json subjects = nlohmann::json::array();
  for (size_t i = 0; i < corpus->subjects.size(); ++i)
    subjects.push_back({{"id", i}, {"name", corpus->subjects[i]}});
  info["subjects"] = subjects;
  const auto n_subjects = static_cast<int64_t>(corpus->subjects.size());

  fs::create_directories(dir);
  if (log_file) add_log_file(dir + "/train.log");
  spdlog::info("train {}: {} -> {} ({} training chunks with audio, {} vertices, {} subjects, front end {})",
               o.stage, cfg.data.root, dir, train.size().value(), vertices, n_subjects,
               cfg.model.frontend.kind());

  TrainerOptions to;
  to.train = tc;
  to.dir = dir;
  to.config_yaml = cfg.resolved_yaml;
  to.device = device;
  to.seed = static_cast<uint64_t>(cfg.run.seed);
  to.resume = o.resume;
  to.progress = o.progress;
  to.handle_signals = o.handle_signals;
  to.dir_locked = true;

  if (ff) {
    to.run_info = info;
    FaceFormer model(faceformer_options(cfg.model, motion_dim, n_subjects));
    const std::string w2v = init_wav2vec2_frontend(*model->frontend, o.stage);
    if (!w2v.empty()) to.run_info["wav2vec2_weights"] = w2v;
    model->to(device);
    FaceFormerStage stage(model, table);
    Trainer trainer(stage, train, val, to);
    return trainer.run();
  }
  ExperimentConfig vq_cfg;
  nlohmann::json vq_info;
  VqVae vq = load_vqvae_run(vq_dir, &vq_cfg, &vq_info);
  std::string problems;
  if (vq_info.value("vertices", nlohmann::json()) != info["vertices"])
    problems +=
        " vertices " + vq_info.value("vertices", nlohmann::json()).dump() + " vs " + info["vertices"].dump();
  if (vq_info.value("rig", nlohmann::json()) != info["rig"])
    problems += " rig " + vq_info.value("rig", nlohmann::json()).dump() + " vs " + info["rig"].dump();
  if (!problems.empty())
    throw DataError(vq_dir + ": the stage-1 run does not fit this corpus (stage-1 run vs this config):" +
                    problems + " (model.vqvae_run)");
  info["vqvae_run"] = vq_dir;
  info["vqvae_config"] = vq_cfg.resolved_yaml;
  to.run_info = info;
  CodeTalker model(codetalker_options(cfg.model, vq->options, n_subjects));
  const std::string w2v = init_wav2vec2_frontend(*model->frontend, o.stage);
  if (!w2v.empty()) to.run_info["wav2vec2_weights"] = w2v;
  model->load_vqvae(vq);
  model->to(device);
  CodeTalkerStage stage(model, table);
  Trainer trainer(stage, train, val, to);
  return trainer.run();
}

std::string run_family(const std::string& dir) {
  namespace fs = std::filesystem;
  auto stage_of = [](const fs::path& d) -> std::string {
    if (!fs::is_regular_file(d / "run.json")) return "";
    try {
      return nlohmann::json::parse(read_file_bytes((d / "run.json").string())).value("stage", "");
    } catch (const std::exception&) {
      return "";
    }
  };
  const std::string own = stage_of(dir);
  if (own == "phonemenet" || is_baseline_stage(own)) return own;
  for (const char* s : {"phonemenet", "faceformer", "codetalker"})
    if (stage_of(fs::path(dir) / s) == s) return s;
  return "";
}

LoadedBaselineRun load_baseline_run(const std::string& dir, const std::string& device,
                                    const std::string& which) {
  LoadedBaselineRun run;
  run.family = run_family(dir);
  if (!is_baseline_stage(run.family))
    throw DataError(dir +
                    ": no faceformer or codetalker run here (run.json with stage 'faceformer' or "
                    "'codetalker', in the folder or in DIR/faceformer, DIR/codetalker)");
  run.dir = resolve_stage_dir(dir, run.family);
  run.info = baseline_run_detail::read_json(run.dir + "/run.json");
  {
    const std::string path = run.dir + "/config.yaml";
    run.config = experiment_from_source(load_config_string(read_file_bytes(path), path, run.dir));
  }
  run.vertices = run.info.at("vertices").get<int64_t>();
  run.fps = run.info.value("fps", 30);
  for (const auto& s : run.info.at("subjects")) run.subjects.push_back(s.at("name").get<std::string>());
  run.rig = std::make_shared<const BlendshapeRig>(BlendshapeRig::load(run.info.at("rig").get<std::string>()));
  run.device = torch::Device(device);
  run.checkpoint = resolve_checkpoint(run.dir, which);
  const auto n_subjects = static_cast<int64_t>(run.subjects.size());
  if (run.family == "faceformer") {
    run.faceformer = FaceFormer(faceformer_options(run.config.model, 3 * run.vertices, n_subjects));
    load_checkpoint(run.checkpoint, *run.faceformer, nullptr);
    run.faceformer->to(run.device);
    run.faceformer->eval();
  } else {
    if (!run.info.contains("vqvae_config"))
      throw DataError(run.dir + "/run.json: no vqvae_config (the stage-1 config this run was trained with)");
    const ConfigSource src =
        load_config_string(run.info["vqvae_config"].get<std::string>(), run.dir + "/run.json:vqvae_config");
    const VqVaeOptions vo = vqvae_options(experiment_from_source(src).model, run.vertices);
    run.codetalker = CodeTalker(codetalker_options(run.config.model, vo, n_subjects));
    load_checkpoint(run.checkpoint, *run.codetalker, nullptr);
    run.codetalker->to(run.device);
    run.codetalker->eval();
  }
  return run;
}

int64_t LoadedBaselineRun::subject_row(const std::string& name) const {
  if (name.empty()) return 0;
  for (size_t i = 0; i < subjects.size(); ++i)
    if (subjects[i] == name) return static_cast<int64_t>(i);
  std::string known;
  for (const auto& s : subjects) known += (known.empty() ? "" : ", ") + s;
  throw DataError(dir + ": subject " + quote(name) + " is not in the run's subject table (" + known + ")");
}

torch::Tensor LoadedBaselineRun::predict(const torch::Tensor& wave, int64_t frames, int64_t subject) const {
  TORCH_CHECK(wave.dim() == 1 && wave.size(0) >= 1, "predict: wave must be [S], got ", wave.sizes());
  torch::NoGradGuard ng;
  const torch::Tensor w = wave.to(device, torch::kFloat).unsqueeze(0);
  const torch::Tensor s = torch::tensor({subject}, torch::kInt64).to(device);
  FaceFormer ff = faceformer;  // non-const holders (generate is not const)
  CodeTalker ct = codetalker;
  const torch::Tensor d = ff ? ff->generate(w, frames, s) : ct->generate(w, frames, s);
  return d[0].to(torch::kCPU, torch::kFloat).contiguous();
}

}  // namespace phonemenet
