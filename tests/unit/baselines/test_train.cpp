// The audio-driven baselines end to end on a tiny synthetic corpus: chunk audio aligned with the
// frames, takes without audio skipped with a count, the WAV/motion length-mismatch error, a few
// training steps of each stage through `train_experiment` (loss falls), and loading the run back.
#include <gtest/gtest.h>
#include <torch/torch.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "datasets/cache.h"
#include "datasets/corpus_audio.h"
#include "datasets/synthetic/corpus_writer.h"
#include "phonemenet/config/baseline_config.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/audio_input.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/modules/weights.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/train/speech_family.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

namespace fs = std::filesystem;

/// A 2-subject, 4-sentence corpus (written once per test binary run).
const std::string& tiny_corpus() {
  static const std::string dir = [] {
    const std::string d =
        (fs::temp_directory_path() / ("pn_audio_corpus_" + std::to_string(::getpid()))).string();
    synth::SynthOptions o;
    o.out = d;
    o.subjects = 2;
    o.sentences = 4;
    o.held_out_fraction = 0.5;
    o.progress = false;
    synth::synthesize_corpus(o);
    return d;
  }();
  return dir;
}

ExperimentConfig tiny_config(const std::string& run_dir, const std::string& corpus,
                             const std::vector<std::string>& sets = {}) {
  const std::string yaml = R"(
data: {root: )" + corpus + R"(, format: arkit, rig: procedural, max_frames: 60}
model:
  mode: multi
  text_encoder: {d_model: 16, layers: 1, heads: 2, ffn: 32}
  vqvae: {hidden: 16, layers: 1, heads: 2, mlp: 32, face_quan_num: 2, n_embed: 16, dropout: 0.0}
  frontend: {channels: 16, conv_layers: 1, dropout: 0.0}
  faceformer: {d_model: 16, layers: 1, heads: 4, dropout: 0.0}
  codetalker: {d_model: 16, layers: 1, heads: 4, dropout: 0.0}
train:
  vqvae: {epochs: 10, lr: 3.0e-3, schedule: constant, val_every: 10}
  faceformer: {epochs: 4, lr: 3.0e-3, val_every: 4, log_every: 1}
  codetalker: {epochs: 8, lr: 1.0e-3, val_every: 8, log_every: 1}
run: {dir: )" + run_dir + R"(, seed: 0, threads: 1}
)";
  ConfigSource src = load_config_string(yaml, "tiny.yaml");
  for (const std::string& set : sets) apply_override(src, set);
  return experiment_from_source(src);
}

/// Mean training loss (or one of its terms) of every epoch (metrics.jsonl "epoch" lines).
std::vector<double> epoch_losses(const std::string& stage_dir, const std::string& term = "loss") {
  std::vector<double> out;
  std::ifstream in(stage_dir + "/metrics.jsonl");
  std::string line;
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line);
    if (j.value("kind", "") == "epoch") out.push_back(j.at("train").at(term).get<double>());
  }
  return out;
}

TEST(BaselineAudio, ChunksConcatenateToTheUtteranceAudio) {
  test::TempDir run("ba_chunks");
  const ExperimentConfig cfg = tiny_config(run.path().string(), tiny_corpus());
  const PreparedCorpus corpus = prepare_corpus(cfg.data, corpus_cache_path(cfg.data, cfg.run.dir)).corpus;
  const ChunkAudio a = load_chunk_audio(corpus, cfg.data, {Split::kTrain, Split::kVal, Split::kTest}, 3);
  EXPECT_TRUE(a.missing.empty());
  ASSERT_GT(a.utterances, 0);
  // Each chunk holds T · 16000 / 30 samples (± 1), and the chunks of the first utterance concatenate to
  // its whole (normalised, resampled) file.
  const std::string first = corpus.samples[0].utterance;
  std::vector<torch::Tensor> parts;
  for (size_t i = 0; i < corpus.samples.size(); ++i) {
    ASSERT_TRUE(a.samples[i].defined());
    EXPECT_NEAR(static_cast<double>(a.samples[i].size(0)), corpus.samples[i].num_frames() * 16000.0 / 30,
                1.0);
    if (corpus.samples[i].utterance == first) parts.push_back(a.samples[i]);
  }
  const std::string wav = tiny_corpus() + "/subjects/" + first.substr(0, first.find('/')) + "/" +
                          first.substr(first.find('/') + 1) + ".wav";
  const SpeechAudio whole = load_speech(wav);
  const torch::Tensor cat = torch::cat(parts);
  const int64_t n = std::min(cat.size(0), whole.samples.size(0));
  EXPECT_LT((cat.slice(0, 0, n) - whole.samples.slice(0, 0, n)).abs().max().item<double>(), 1e-6);
}

TEST(BaselineAudio, LengthMismatchNamesTheUtteranceAndBothLengths) {
  test::TempDir copy("ba_mismatch");
  fs::copy(tiny_corpus(), copy.path(), fs::copy_options::recursive);
  const std::string wav = (copy.path() / "subjects" / "S01" / "sent_0001.wav").string();
  Audio a = read_wav(wav);
  a.samples = a.samples.narrow(1, 0, a.samples.size(1) / 2);  // half the speech
  write_wav(wav, a);
  const ExperimentConfig cfg = tiny_config((copy.path() / "run").string(), copy.path().string());
  const PreparedCorpus corpus = prepare_corpus(cfg.data, corpus_cache_path(cfg.data, cfg.run.dir)).corpus;
  try {
    load_chunk_audio(corpus, cfg.data, {Split::kTrain, Split::kVal, Split::kTest}, 3);
    ADD_FAILURE() << "expected a DataError";
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("S01/sent_0001"), std::string::npos) << m;
    EXPECT_NE(m.find("the audio lasts"), std::string::npos) << m;
    EXPECT_NE(m.find("but the motion has"), std::string::npos) << m;
    EXPECT_EQ(m.find("S02/"), std::string::npos) << m;  // only the bad one is listed
  }
}

TEST(BaselineAudio, TakeWithoutAudioIsListedAndSkipped) {
  test::TempDir copy("ba_missing");
  fs::copy(tiny_corpus(), copy.path(), fs::copy_options::recursive);
  fs::remove(copy.path() / "subjects" / "S02" / "sent_0001.wav");
  const ExperimentConfig cfg = tiny_config((copy.path() / "run").string(), copy.path().string());
  const PreparedCorpus corpus = prepare_corpus(cfg.data, corpus_cache_path(cfg.data, cfg.run.dir)).corpus;
  const ChunkAudio a = load_chunk_audio(corpus, cfg.data, {Split::kTrain, Split::kVal, Split::kTest}, 3);
  ASSERT_EQ(a.missing.size(), 1u);
  EXPECT_NE(a.missing[0].reason.find("S02/sent_0001"), std::string::npos) << a.missing[0].reason;
  int64_t without = 0;
  for (size_t i = 0; i < corpus.samples.size(); ++i) {
    const bool bad = corpus.samples[i].utterance == "S02/sent_0001";
    EXPECT_EQ(a.samples[i].defined(), !bad);
    without += bad;
  }
  EXPECT_GT(without, 0);
}

TEST(BaselineTrain, FaceFormerAndCodeTalkerTrainAndLoadBack) {
  test::TempDir run("ba_train");
  const ExperimentConfig cfg = tiny_config(run.path().string(), tiny_corpus());
  TrainRunOptions o;
  o.progress = false;
  o.handle_signals = false;
  o.stage = "faceformer";
  const TrainResult ff = train_experiment(cfg, o, false);
  EXPECT_GT(ff.steps, 0);
  const auto ff_losses = epoch_losses(run.file("faceformer"));
  ASSERT_EQ(ff_losses.size(), 4u);
  EXPECT_LT(ff_losses.back(), 0.7 * ff_losses.front()) << ff_losses.front() << " -> " << ff_losses.back();

  ASSERT_NE(family_of_run(run.path().string()), nullptr);
  EXPECT_EQ(family_of_run(run.path().string())->name, "faceformer");
  EXPECT_EQ(family_of_run(run.file("faceformer"))->input, FamilyInput::kSpeech);
  const LoadedSpeechRun loaded = load_speech_run(run.path().string());
  EXPECT_EQ(loaded.family, "faceformer");
  EXPECT_EQ(loaded.subjects.size(), 2u);
  const torch::Tensor d = loaded.predict(torch::randn({16000}), 30, 1);
  EXPECT_EQ(d.sizes(), (std::vector<int64_t>{30, 3 * loaded.vertices}));
  PN_EXPECT_THROW_WITH(loaded.subject_row("S99"), DataError, "S01, S02");

  // CodeTalker needs its stage-1 run first.
  o.stage = "codetalker";
  PN_EXPECT_THROW_WITH(train_experiment(cfg, o, false), DataError, "stage-1 run directory not found");
  o.stage = "vqvae";
  train_experiment(cfg, o, false);
  o.stage = "codetalker";
  const TrainResult ct = train_experiment(cfg, o, false);
  EXPECT_GT(ct.steps, 0);
  const auto ct_losses = epoch_losses(run.file("codetalker"));
  ASSERT_EQ(ct_losses.size(), 8u);
  EXPECT_LT(ct_losses.back(), 0.9 * ct_losses.front()) << ct_losses.front() << " -> " << ct_losses.back();
  const LoadedSpeechRun ct_run = load_speech_run(run.file("codetalker"));
  EXPECT_EQ(ct_run.family, "codetalker");
  EXPECT_EQ(ct_run.predict(torch::randn({8000}), 15, 0).size(0), 15);
  // A text-driven run is not a speech run; the registry knows every stage.
  PN_EXPECT_THROW_WITH(load_speech_run(run.file("vqvae")), DataError, "no speech-driven run here");
  EXPECT_EQ(training_stages(), (std::vector<std::string>{"vqvae", "phonemenet", "faceformer", "codetalker"}));
  EXPECT_EQ(family_of_stage("vqvae").name, "phonemenet");
  o.stage = "causal";
  PN_EXPECT_THROW_WITH(train_experiment(cfg, o, false), ConfigError,
                       "--stage: expected vqvae, phonemenet, faceformer, codetalker, got 'causal'");
}

// model.vqvae.weights: a stage-1 file (what scripts/convert_codetalker.py writes; here a trained
// VQ-VAE's tensors) is the frozen stage 1 of PhonemeNet and CodeTalker, with no stage-1 run.
TEST(BaselineTrain, Stage1FromAFileServesPhonemeNetAndCodeTalker) {
  test::TempDir dir("ba_stage1_file");
  const std::string corpus = tiny_corpus();
  TrainRunOptions o;
  o.progress = false;
  o.handle_signals = false;
  o.stage = "vqvae";
  {
    ExperimentConfig c = tiny_config(dir.file("source"), corpus);
    c.train.stage("vqvae").max_steps = 4;
    train_experiment(c, o, false);
  }
  const VqVae source = load_vqvae_run(dir.file("source"));
  write_safetensors(dir.file("stage1.safetensors"), named_tensors(*source));
  const std::vector<std::string> sets = {"model.vqvae.weights=" + dir.file("stage1.safetensors")};
  ExperimentConfig cfg = tiny_config(dir.file("run"), corpus, sets);
  cfg.train.stage("phonemenet").max_steps = 2;
  cfg.train.stage("codetalker").max_steps = 2;
  // Nothing to train in stage 1.
  PN_EXPECT_THROW_WITH(train_experiment(cfg, o, false), ConfigError, "there is none to train");
  o.stage = "phonemenet";
  train_experiment(cfg, o, false);
  const LoadedRun pn = load_run(dir.file("run"));
  EXPECT_EQ(pn.info["vqvae_weights"], dir.file("stage1.safetensors"));
  EXPECT_FALSE(pn.info.contains("vqvae_run"));
  {  // the file's stage 1, unchanged by stage 2 (frozen)
    const auto mine = named_tensors(*pn.model->vqvae);
    const auto theirs = named_tensors(*source);
    ASSERT_EQ(mine.size(), theirs.size());
    for (size_t i = 0; i < mine.size(); ++i)
      EXPECT_TRUE(torch::equal(mine[i].second, theirs[i].second)) << mine[i].first;
  }
  o.stage = "codetalker";
  train_experiment(cfg, o, false);
  const LoadedSpeechRun ct = load_speech_run(dir.file("run"));
  EXPECT_EQ(ct.family, "codetalker");
  EXPECT_EQ(ct.info["vqvae_weights"], dir.file("stage1.safetensors"));
  EXPECT_EQ(ct.predict(torch::randn({8000}), 15, 0).size(0), 15);

  // Bad input: both stage-1 keys, a missing file, a file for another vertex count.
  PN_EXPECT_THROW_WITH(
      train_experiment(
          tiny_config(dir.file("r2"), corpus, {sets[0], "model.vqvae_run=" + dir.file("source")}), o, false),
      ConfigError, "are both set");
  PN_EXPECT_THROW_WITH(
      train_experiment(tiny_config(dir.file("r3"), corpus, {"model.vqvae.weights=" + dir.file("nope.st")}), o,
                       false),
      ConfigError, "model.vqvae.weights: file not found");
  VqVaeOptions other = source->options;
  other.vertices(source->options.vertices() + 1);
  write_safetensors(dir.file("other.safetensors"), named_tensors(*VqVae(other)));
  PN_EXPECT_THROW_WITH(train_experiment(tiny_config(dir.file("r4"), corpus,
                                                    {"model.vqvae.weights=" + dir.file("other.safetensors")}),
                                        o, false),
                       DataError, "the stage 1 models " + std::to_string(other.vertices()) + " vertices");
  PN_EXPECT_THROW_WITH(
      train_experiment(tiny_config(dir.file("r5"), corpus, {sets[0], "model.vqvae.causal=true"}), o, false),
      ConfigError, "CodeTalker's decoder is not causal");
}

std::string experiments_dir() {
  return test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments";
}

TEST(BaselineConfig, ShippedConfigsBuildTheirModelsAndPresetsApply) {
  const ExperimentConfig ff = load_experiment(experiments_dir() + "/baselines/faceformer.yaml", {});
  const ExperimentConfig ct = load_experiment(experiments_dir() + "/baselines/codetalker.yaml", {});
  FaceFormer f(faceformer_options(ff.model, 24, 4));
  EXPECT_EQ(f->options.d_model(), 64);  // preset vocaset
  EXPECT_EQ(f->options.period(), 30);
  EXPECT_EQ(f->options.frontend.kind(), "logmel");
  EXPECT_EQ(f->options.frontend.channels(), 64);
  EXPECT_EQ(ff.train.stage("faceformer").batch_size, 1);
  EXPECT_EQ(ff.train.stage("faceformer").epochs, 15);
  CodeTalker c(codetalker_options(ct.model, vqvae_options(ct.model, 8), 4));
  EXPECT_EQ(c->options.reg_weight(), 1.0);
  EXPECT_EQ(c->options.d_model(), 96);
  EXPECT_EQ(ct.train.vqvae_run, "runs/quickstart/vqvae");
  const ExperimentConfig biwi =
      load_experiment(experiments_dir() + "/baselines/faceformer.yaml", {"model.faceformer.preset=biwi"});
  EXPECT_EQ(biwi.model.faceformer.d_model(), 128);
  EXPECT_EQ(biwi.model.faceformer.period(), 25);
  // The resolved YAML of a run reads back to the same options.
  ExperimentConfig again = experiment_from_source(load_config_string(ff.resolved_yaml, "resolved.yaml"));
  EXPECT_EQ(again.model.faceformer.d_model(), 64);
  PN_EXPECT_THROW_WITH(
      load_experiment(experiments_dir() + "/baselines/faceformer.yaml", {"model.frontend.kind=mfcc"}),
      ConfigError, "logmel");
  PN_EXPECT_THROW_WITH(
      load_experiment(experiments_dir() + "/baselines/faceformer.yaml", {"model.faceformer.d_modle=8"}),
      ConfigError, "d_modle");
  PN_EXPECT_THROW_WITH(
      load_experiment(experiments_dir() + "/baselines/faceformer.yaml", {"train.faceformer.lr=-1"}),
      ConfigError, "lr");
}

}  // namespace
}  // namespace phonemenet
