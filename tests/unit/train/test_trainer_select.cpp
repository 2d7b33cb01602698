// train.<stage>.select: what picks best.pt. The key parses strictly (generated_lve only where a stage
// generates); the lip error equals evaluation's LVE; stage 2's generation pass is seeded; a tiny
// stage-2 run logs val_generated_lve and keeps best.pt at its minimum (or at the validation loss's
// minimum with select: loss), also across a resume; the training app threads the rig's lips in.
#include <gtest/gtest.h>
#include <torch/torch.h>
#include <unistd.h>

#include <cmath>
#include <functional>
#include <limits>

#include "datasets/synthetic/corpus_writer.h"
#include "evaluation/metrics.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/stages.h"
#include "phonemenet/train/train_run.h"
#include "phonemenet/train/trainer.h"
#include "tests/support.h"
#include "train_fixtures.h"

// A named namespace around the anonymous one: the unity build puts this file in one translation unit
// with the other train tests, whose helpers (kVertices, tiny_vq, ...) share these names.
namespace phonemenet::trainer_select_test {
namespace {

constexpr int64_t kVertices = 2;  // tiny_delta_corpus: 6 numbers per frame

std::string experiments_dir() {
  return test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments";
}

TEST(Select, ConfigKeyParsesWithStageDefaultsAndRefusesBadValues) {
  const std::string base = experiments_dir() + "/quickstart.yaml";
  const ExperimentConfig c = load_experiment(base, {});
  EXPECT_EQ(c.train.stage("phonemenet").select, "generated_lve");  // stage 2: generation is the use
  EXPECT_EQ(c.train.stage("vqvae").select, "loss");
  EXPECT_EQ(c.train.stage("faceformer").select, "loss");
  EXPECT_EQ(load_experiment(base, {"train.phonemenet.select=loss"}).train.stage("phonemenet").select, "loss");
  EXPECT_NE(c.resolved_yaml.find("select: generated_lve"), std::string::npos);  // stored in config.yaml
  PN_EXPECT_THROW_WITH(load_experiment(base, {"train.phonemenet.select=lve"}), ConfigError,
                       "train.phonemenet.select");
  PN_EXPECT_THROW_WITH(load_experiment(base, {"train.phonemenet.select=lve"}), ConfigError, "'lve'");
  PN_EXPECT_THROW_WITH(load_experiment(base, {"train.phonemenet.select=lve"}), ConfigError,
                       "loss|generated_lve");
  // A stage without generation refuses it, naming the key.
  PN_EXPECT_THROW_WITH(load_experiment(base, {"train.vqvae.select=generated_lve"}), ConfigError,
                       "train.vqvae.select");
  PN_EXPECT_THROW_WITH(load_experiment(base, {"train.vqvae.select=generated_lve"}), ConfigError,
                       "'generated_lve'");
  PN_EXPECT_THROW_WITH(load_experiment(base, {"train.codetalker.select=generated_lve"}), ConfigError,
                       "train.codetalker.select");
}

TEST(Select, LipErrorEqualsEvaluationsLve) {
  torch::manual_seed(5);
  const int64_t T = 7, V = 5;
  const torch::Tensor gt = torch::randn({T, V * 3}), pred = torch::randn({T, V * 3});
  const std::vector<int64_t> lips = {1, 3, 4};
  const torch::Tensor e = max_squared_lip_error(gt, pred, lips);
  ASSERT_EQ(e.sizes(), torch::IntArrayRef({T}));
  EXPECT_EQ(e.scalar_type(), torch::kDouble);
  MetricRegions regions;
  regions.num_vertices = V;
  regions.lips = lips;
  regions.upper_face = {0, 2};
  const SequenceMetrics sm = sequence_metrics("s", gt, pred, regions, MetricOptions{});
  EXPECT_NEAR(e.sum().item<double>(), sm.lve_sum, 1e-9 * sm.lve_sum);
  // By hand, frame 0: the largest squared distance over the lip vertices.
  double biggest = 0;
  for (int64_t v : lips)
    biggest = std::max(biggest, (gt[0].slice(0, 3 * v, 3 * v + 3).to(torch::kDouble) -
                                 pred[0].slice(0, 3 * v, 3 * v + 3).to(torch::kDouble))
                                    .pow(2)
                                    .sum()
                                    .item<double>());
  EXPECT_NEAR(e[0].item<double>(), biggest, 1e-12 * biggest);
  EXPECT_THROW(max_squared_lip_error(gt, pred, {V}), c10::Error);  // out of range
  EXPECT_THROW(max_squared_lip_error(gt, pred, {}), c10::Error);
}

VqVaeOptions tiny_vq() {
  return test::tiny_vq_options(kVertices);
}

PhonemeNet tiny_net(SubjectMode mode, uint64_t seed, bool vq_prior = true) {
  torch::manual_seed(seed);
  PhonemeNetOptions o = test::tiny_phonemenet_options(mode, kVertices, 8, 2);
  o.use_vq_prior(vq_prior);
  PhonemeNet net(o);
  if (vq_prior) net->load_vqvae(VqVae(tiny_vq()));
  return net;
}

TEST(Select, GenerationPassIsSeededAndNeedsLipVertices) {
  // Without the VQ prior the output is continuous in the latent (with it, a small change may keep
  // every code, and with it the frames).
  PhonemeNet net = tiny_net(SubjectMode::kMulti, 3, /*vq_prior=*/false);
  {
    // An untrained modulation is the identity and the aligner's output head is zero (both start at
    // zero), so the latent would not matter: perturb every weight so that the draw shows.
    torch::NoGradGuard ng;
    torch::manual_seed(4);
    for (auto& p : net->parameters()) p.add_(torch::randn_like(p) * 0.3);
  }
  StageTrainConfig tc;
  PhonemeNetStage stage(net, tc, false);
  EXPECT_FALSE(stage.can_generate());
  stage.set_lip_vertices({1});
  EXPECT_TRUE(stage.can_generate());
  stage.set_training(false);
  auto corpus = test::tiny_delta_corpus(2, 2);
  const CorpusBatch b = test::tiny_dataset(corpus, Split::kVal).get_batch({0, 1});
  const GeneratedLipError a = stage.generated_lip_error(b, 11);
  torch::manual_seed(999);  // the global stream moves on; the seed decides
  (void)torch::rand({3});
  const GeneratedLipError again = stage.generated_lip_error(b, 11);
  const GeneratedLipError other = stage.generated_lip_error(b, 12);
  EXPECT_EQ(a.frames, b.frame_lengths.sum().item<int64_t>());
  EXPECT_GT(a.sum, 0);
  EXPECT_EQ(a.sum, again.sum);
  EXPECT_NE(a.sum, other.sum);  // the latent is drawn: the seed is what makes it repeatable
}

/// A tiny stage-2 run (VQ prior, the model of tiny_net) on tiny_delta_corpus(8, 4), validating
/// every epoch.
struct Stage2Run {
  TrainResult result;
  std::vector<nlohmann::json> epochs;
  PhonemeNet net{nullptr};
};

Stage2Run train_stage2(const std::string& dir, const std::string& select, SubjectMode mode, int epochs = 6,
                       bool resume = false, std::function<void(int64_t)> on_step = nullptr) {
  Stage2Run run;
  run.net = tiny_net(mode, 21);
  StageTrainConfig tc;
  PhonemeNetStage stage(run.net, tc, false);
  stage.set_lip_vertices({1});
  auto corpus = test::tiny_delta_corpus(8, 4);
  TrainerOptions o = test::tiny_options(dir, epochs, 2);
  o.train.select = select;
  o.train.lr = 3e-3;
  o.resume = resume;
  torch::manual_seed(22);
  Trainer t(stage, test::tiny_dataset(corpus, Split::kTrain), test::tiny_dataset(corpus, Split::kVal), o);
  t.on_step = std::move(on_step);
  run.result = t.run();
  run.epochs = test::metrics_lines(dir, "epoch");
  return run;
}

/// The epoch (1-based) of the first minimum of `key` in the epoch lines (`val.loss` or a top-level key).
int64_t argmin_epoch(const std::vector<nlohmann::json>& epochs, const std::string& key) {
  double best = std::numeric_limits<double>::infinity();
  int64_t at = -1;
  for (const auto& j : epochs) {
    const double v = key == "loss" ? j["val"]["loss"].get<double>() : j[key].get<double>();
    if (v < best) {
      best = v;
      at = j["epoch"].get<int64_t>();
    }
  }
  return at;
}

TEST(Select, GeneratedLveRunLogsItAndKeepsBestPtAtItsMinimum) {
  test::TempDir dir("sel_lve");
  const Stage2Run run = train_stage2(dir.path().string(), "generated_lve", SubjectMode::kMulti);
  ASSERT_EQ(run.epochs.size(), 6u);
  std::vector<double> lve;
  for (const auto& j : run.epochs) {
    ASSERT_TRUE(j.contains("val_generated_lve")) << j.dump();
    ASSERT_TRUE(j["val_generated_lve"].is_number()) << j.dump();
    lve.push_back(j["val_generated_lve"].get<double>());
    EXPECT_GT(lve.back(), 0);
    EXPECT_GE(j["val_generated_s"].get<double>(), 0);
  }
  EXPECT_NE(lve.front(), lve.back());  // training moved it (a constant would make the argmin trivial)
  const int64_t best = argmin_epoch(run.epochs, "val_generated_lve");
  const CheckpointMeta meta = read_checkpoint_meta(dir.file("checkpoints/best.pt"));
  EXPECT_EQ(meta.state["epoch"].get<int64_t>(), best);
  EXPECT_EQ(meta.state["best_epoch"].get<int64_t>(), best);
  EXPECT_EQ(meta.state["select"], "generated_lve");
  EXPECT_EQ(run.result.best_epoch, best);
  EXPECT_EQ(run.result.select, "generated_lve");
  EXPECT_DOUBLE_EQ(run.result.best_val, lve[static_cast<size_t>(best - 1)]);
  EXPECT_DOUBLE_EQ(run.result.last_generated_lve, lve.back());
  const auto info = nlohmann::json::parse(read_file_bytes(dir.file("run.json")));
  EXPECT_EQ(info["select"], "generated_lve");
}

TEST(Select, LossRunKeepsBestPtAtTheLossMinimumAndGeneratesNothing) {
  test::TempDir dir("sel_loss");
  const Stage2Run run = train_stage2(dir.path().string(), "loss", SubjectMode::kMulti);
  ASSERT_EQ(run.epochs.size(), 6u);
  for (const auto& j : run.epochs) EXPECT_FALSE(j.contains("val_generated_lve")) << j.dump();
  const int64_t best = argmin_epoch(run.epochs, "loss");
  const CheckpointMeta meta = read_checkpoint_meta(dir.file("checkpoints/best.pt"));
  EXPECT_EQ(meta.state["epoch"].get<int64_t>(), best);
  EXPECT_EQ(run.result.best_epoch, best);
  EXPECT_EQ(meta.state["select"], "loss");
  EXPECT_TRUE(std::isnan(run.result.last_generated_lve));
}

TEST(Select, ValGeneratedLveIsEvaluationsLveOfTheModel) {
  // Single mode: no latent, so an independent generation pass gives the same frames. The last
  // epoch validates with the final weights, which the stage's model holds after the run.
  test::TempDir dir("sel_eval");
  Stage2Run run = train_stage2(dir.path().string(), "generated_lve", SubjectMode::kSingle, 3);
  ASSERT_FALSE(run.epochs.empty());
  const double logged = run.epochs.back()["val_generated_lve"].get<double>();
  auto corpus = test::tiny_delta_corpus(8, 4);
  CorpusDataset val = test::tiny_dataset(corpus, Split::kVal);
  MetricRegions regions;
  regions.num_vertices = kVertices;
  regions.lips = {1};
  regions.upper_face = {0};
  MetricAccumulator acc;
  run.net->eval();
  torch::NoGradGuard ng;
  for (size_t i = 0; i < val.size().value(); ++i) {
    const CorpusBatch b = val.get_batch({i});
    const GenerateOutput g = run.net->generate(b.phone_ids, b.phone_mask.sum(1).to(torch::kLong), b.durations,
                                               b.subject, GenerateOptions().mode(GenerateMode::kExact));
    const int64_t T = b.frame_lengths[0].item<int64_t>();
    acc.add(sequence_metrics(std::to_string(i), b.motion[0].narrow(0, 0, T), g.deltas[0][0].narrow(0, 0, T),
                             regions, MetricOptions{}));
  }
  const double lve = acc.result().LVE;
  EXPECT_GT(lve, 0);
  EXPECT_NEAR(logged, lve, 1e-9 * lve);
}

TEST(Select, ResumeKeepsTheBestValueAndRefusesAnotherCriterion) {
  test::TempDir a("sel_straight"), b("sel_resumed");
  const Stage2Run straight = train_stage2(a.path().string(), "generated_lve", SubjectMode::kMulti, 5);
  // Stopped in epoch 4 (4 steps per epoch), after best.pt may have been written, then resumed.
  const Stage2Run stopped =
      train_stage2(b.path().string(), "generated_lve", SubjectMode::kMulti, 5, false, [](int64_t step) {
        if (step == 14) Trainer::request_stop();
      });
  ASSERT_TRUE(stopped.result.interrupted);
  const CheckpointMeta last = read_checkpoint_meta(b.file("checkpoints/last.pt"));
  EXPECT_EQ(last.state["select"], "generated_lve");
  EXPECT_TRUE(last.state["best_val"].is_number());
  // Another criterion cannot continue the comparison (same config text here, so the state check speaks).
  PN_EXPECT_THROW_WITH(train_stage2(b.path().string(), "loss", SubjectMode::kMulti, 5, true), DataError,
                       "chose best.pt by 'generated_lve'");
  const Stage2Run resumed = train_stage2(b.path().string(), "generated_lve", SubjectMode::kMulti, 5, true);
  EXPECT_EQ(resumed.result.best_epoch, straight.result.best_epoch);
  EXPECT_EQ(resumed.result.best_val, straight.result.best_val);
  ASSERT_EQ(resumed.epochs.size(), straight.epochs.size());
  for (size_t i = 0; i < straight.epochs.size(); ++i)
    EXPECT_EQ(resumed.epochs[i]["val_generated_lve"], straight.epochs[i]["val_generated_lve"])
        << "epoch " << i + 1;
  EXPECT_EQ(read_checkpoint_meta(b.file("checkpoints/best.pt")).state["epoch"], straight.result.best_epoch);
}

TEST(Select, TrainerRefusesGeneratedLveForAStageThatCannotGenerate) {
  test::TempDir dir("sel_refuse");
  auto corpus = test::tiny_delta_corpus();
  TrainerOptions o = test::tiny_options(dir.path().string(), 1, 2);
  o.train.select = "generated_lve";
  test::TinyStage tiny;  // named "vqvae"
  PN_EXPECT_THROW_WITH(
      Trainer(tiny, test::tiny_dataset(corpus, Split::kTrain), test::tiny_dataset(corpus, Split::kVal), o),
      ConfigError, "train.vqvae.select");
  PhonemeNet net = tiny_net(SubjectMode::kSingle, 1);
  PhonemeNetStage no_lips(net, StageTrainConfig{}, false);  // lips never given
  PN_EXPECT_THROW_WITH(
      Trainer(no_lips, test::tiny_dataset(corpus, Split::kTrain), test::tiny_dataset(corpus, Split::kVal), o),
      ConfigError, "train.phonemenet.select");
  o.train.select = "best";
  PN_EXPECT_THROW_WITH(
      Trainer(tiny, test::tiny_dataset(corpus, Split::kTrain), test::tiny_dataset(corpus, Split::kVal), o),
      ConfigError, "'best'");
}

// The training app gives stage 2 the rig's lips (procedural head, cm → LVE in mm²) by default.
TEST(Select, TrainStageTwoThreadsTheRigsLipsIn) {
  test::TempDir dir("sel_app");
  synth::SynthOptions so;
  so.out = dir.file("corpus");
  so.subjects = 2;
  so.sentences = 4;
  so.held_out_fraction = 0.5;
  so.progress = false;
  synth::synthesize_corpus(so);
  auto config = [&](const std::string& run_dir, const std::vector<std::string>& sets) {
    const std::string yaml = R"(
data: {root: )" + so.out + R"(, format: arkit, rig: procedural, max_frames: 60}
model:
  mode: multi
  use_vq_prior: false
  text_encoder: {d_model: 16, layers: 1, heads: 2, ffn: 32, dropout: 0.0}
  aligner: {d_model: 16, layers: 1, heads: 2, ffn: 32, dropout: 0.0}
  modulation: {latent_dim: 4, mlp_hidden: 8, chunk: 10, local_layers: 1, local_heads: 2, local_ffn: 16}
train:
  phonemenet: {epochs: 2, lr: 1.0e-3, warmup_steps: 0, val_every: 1, log_every: 1}
run: {dir: )" + run_dir + R"(, seed: 0, threads: 1}
)";
    ConfigSource src = load_config_string(yaml, "tiny.yaml");
    for (const std::string& s : sets) apply_override(src, s);
    return experiment_from_source(src);
  };
  TrainRunOptions o;
  o.stage = "phonemenet";
  o.progress = false;
  o.handle_signals = false;
  const TrainResult r = train_experiment(config(dir.file("run"), {}), o, false);
  EXPECT_EQ(r.select, "generated_lve");
  const std::string stage_dir = dir.file("run/phonemenet");
  const auto info = nlohmann::json::parse(read_file_bytes(stage_dir + "/run.json"));
  EXPECT_EQ(info["select"], "generated_lve");
  EXPECT_EQ(info["val_generated_lve_unit"], "mm²");
  const auto epochs = test::metrics_lines(stage_dir, "epoch");
  ASSERT_EQ(epochs.size(), 2u);
  for (const auto& j : epochs) EXPECT_GT(j["val_generated_lve"].get<double>(), 0) << j.dump();
  EXPECT_EQ(r.best_epoch, argmin_epoch(epochs, "val_generated_lve"));
  const TrainResult loss =
      train_experiment(config(dir.file("run_loss"), {"train.phonemenet.select=loss"}), o, false);
  EXPECT_EQ(loss.select, "loss");
  for (const auto& j : test::metrics_lines(dir.file("run_loss/phonemenet"), "epoch"))
    EXPECT_FALSE(j.contains("val_generated_lve"));
}

}  // namespace
}  // namespace phonemenet::trainer_select_test
