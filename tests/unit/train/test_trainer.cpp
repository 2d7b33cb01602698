// The generic training loop on a tiny in-memory corpus and model: schedules, metrics, checkpoints,
// bit-identical resume (also after SIGKILL mid-epoch), config checks on resume, the NaN guard.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/trainer.h"
#include "tests/support.h"
#include "train_fixtures.h"

namespace phonemenet {
namespace {

using test::TempDir;

std::vector<nlohmann::json> read_metrics(const std::string& dir) {
  std::vector<nlohmann::json> out;
  for (const auto& line : split_lines(read_file_bytes(dir + "/metrics.jsonl")))
    if (!trim(line).empty()) out.push_back(nlohmann::json::parse(line));
  return out;
}

/// Trains a fresh TinyStage (seeded) in `dir`; returns its parameters.
std::vector<torch::Tensor> train_tiny(const std::string& /*dir: o.dir*/, TrainerOptions o,
                                      std::function<void(int64_t)> on_step = nullptr,
                                      TrainResult* result = nullptr) {
  torch::manual_seed(3);
  test::TinyStage stage;
  auto corpus = test::tiny_delta_corpus();
  Trainer t(stage, test::tiny_dataset(corpus, Split::kTrain), test::tiny_dataset(corpus, Split::kVal), o);
  t.on_step = std::move(on_step);
  TrainResult r = t.run();
  if (result) *result = r;
  std::vector<torch::Tensor> p;
  for (auto& x : stage.net->parameters()) p.push_back(x.detach().clone());
  return p;
}

void expect_identical(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(torch::equal(a[i], b[i])) << "parameter " << i;
}

TEST(Schedule, WarmupCosineStepConstant) {
  StageTrainConfig c;
  c.lr = 1.0;
  c.schedule = "cosine";
  c.warmup_steps = 4;
  c.min_lr = 0.1;
  EXPECT_DOUBLE_EQ(scheduled_lr(c, 0, 10, 104), 0.25);
  EXPECT_DOUBLE_EQ(scheduled_lr(c, 3, 10, 104), 1.0);
  EXPECT_DOUBLE_EQ(scheduled_lr(c, 4, 10, 104), 1.0);      // cosine starts at the peak
  EXPECT_NEAR(scheduled_lr(c, 54, 10, 104), 0.55, 1e-12);  // half way
  EXPECT_NEAR(scheduled_lr(c, 104, 10, 104), 0.1, 1e-12);
  c.schedule = "step";
  c.warmup_steps = 0;
  c.step_size = 2;
  c.step_gamma = 0.5;
  EXPECT_DOUBLE_EQ(scheduled_lr(c, 19, 10, 100), 1.0);   // epoch 1
  EXPECT_DOUBLE_EQ(scheduled_lr(c, 20, 10, 100), 0.5);   // epoch 2
  EXPECT_DOUBLE_EQ(scheduled_lr(c, 45, 10, 100), 0.25);  // epoch 4
  c.schedule = "constant";
  EXPECT_DOUBLE_EQ(scheduled_lr(c, 77, 10, 100), 1.0);
}

TEST(Schedule, EpochBatchesCoverEverySampleOnce) {
  auto b = epoch_batches(7, 3, 5, 2, true);
  ASSERT_EQ(b.size(), 3u);
  EXPECT_EQ(b[2].size(), 1u);
  std::vector<size_t> all;
  for (auto& x : b) all.insert(all.end(), x.begin(), x.end());
  std::sort(all.begin(), all.end());
  EXPECT_EQ(all, (std::vector<size_t>{0, 1, 2, 3, 4, 5, 6}));
  EXPECT_NE(epoch_batches(7, 3, 5, 2, true), epoch_batches(7, 3, 5, 3, true));
}

TEST(Trainer, TrainsWritesMetricsAndCheckpoints) {
  TempDir dir("tr");
  TrainResult r;
  auto o = test::tiny_options(dir.path().string(), 6, 2);
  o.train.checkpoint_every = 3;
  train_tiny(dir.path().string(), o, nullptr, &r);
  EXPECT_EQ(r.steps, 24);  // 8 samples / batch 2 * 6 epochs
  EXPECT_EQ(r.epochs, 6);
  EXPECT_LT(r.last_val, r.first_val);
  EXPECT_LT(r.best_val, r.first_val);
  for (const char* f : {"config.yaml", "run.json", "metrics.jsonl", "checkpoints/last.pt",
                        "checkpoints/best.pt", "checkpoints/epoch_0003.pt", "checkpoints/epoch_0006.pt"})
    EXPECT_TRUE(std::filesystem::exists(dir.path() / f)) << f;
  const auto m = read_metrics(dir.path().string());
  int steps = 0, epochs = 0;
  for (const auto& j : m) {
    if (j["kind"] == "step") {
      ++steps;
      for (const char* k : {"lr", "grad_norm", "loss", "rec", "reg", "samples_per_s", "epoch"})
        EXPECT_TRUE(j.contains(k)) << k;
    } else if (j["kind"] == "epoch") {
      ++epochs;
      EXPECT_TRUE(j["train"].contains("rec"));
      EXPECT_TRUE(j["val"].contains("loss"));
      EXPECT_EQ(j["stats"]["batches_seen"], 4);
    }
  }
  EXPECT_EQ(steps, 24);
  EXPECT_EQ(epochs, 6);
  EXPECT_EQ(m.back()["kind"], "end");
  // A second run into the same directory without --resume refuses and leaves it alone.
  const std::string before = read_file_bytes(dir.file("checkpoints/last.pt"));
  EXPECT_THROW(train_tiny(dir.path().string(), o), DataError);
  EXPECT_EQ(read_file_bytes(dir.file("checkpoints/last.pt")), before);
}

TEST(Trainer, GradientHookRunsBeforeTheOptimizerStep) {
  TempDir dir("hook");
  torch::manual_seed(3);
  test::TinyStage stage;
  std::vector<torch::Tensor> before;
  for (auto& p : stage.net->parameters()) before.push_back(p.detach().clone());
  auto corpus = test::tiny_delta_corpus();
  auto o = test::tiny_options(dir.path().string(), 1, 2);
  Trainer t(stage, test::tiny_dataset(corpus, Split::kTrain), std::nullopt, o);
  int calls = 0;
  t.gradient_hook = [&calls](const std::vector<torch::Tensor>& params) {
    ++calls;
    for (const auto& p : params) p.grad().zero_();  // zero gradients: Adam leaves the weights alone
  };
  t.run();
  EXPECT_EQ(calls, 4);
  auto after = stage.net->parameters();
  for (size_t i = 0; i < before.size(); ++i) EXPECT_TRUE(torch::equal(before[i], after[i]));
}

TEST(Trainer, ResumeAfterStopIsBitIdentical) {
  TempDir a("straight"), b("stopped");
  auto oa = test::tiny_options(a.path().string(), 3, 3);  // 3 steps per epoch, 9 steps
  const auto straight = train_tiny(a.path().string(), oa);
  auto ob = test::tiny_options(b.path().string(), 3, 3);
  TrainResult r;
  train_tiny(
      b.path().string(), ob,
      [](int64_t step) {
        if (step == 4) Trainer::request_stop();  // mid-epoch 2
      },
      &r);
  EXPECT_TRUE(r.interrupted);
  EXPECT_EQ(r.steps, 4);
  ob.resume = true;
  const auto resumed = train_tiny(b.path().string(), ob, nullptr, &r);
  EXPECT_EQ(r.steps, 9);
  expect_identical(straight, resumed);
  // Metrics of the resumed run equal the straight run's, line for line, apart from timings.
  auto ma = read_metrics(a.path().string()), mb = read_metrics(b.path().string());
  std::vector<nlohmann::json> fa, fb;
  for (auto& j : ma)
    if (j["kind"] == "epoch") fa.push_back(j["val"]);
  for (auto& j : mb)
    if (j["kind"] == "epoch") fb.push_back(j["val"]);
  EXPECT_EQ(fa, fb);
}

TEST(Trainer, ResumeAfterSigkillMidEpochIsBitIdentical) {
  torch::set_num_threads(1);
  TempDir a("straight"), b("killed");
  auto oa = test::tiny_options(a.path().string(), 4, 2);  // 4 steps per epoch, 16 steps
  const auto straight = train_tiny(a.path().string(), oa);
  auto ob = test::tiny_options(b.path().string(), 4, 2);
  ob.train.checkpoint_steps = 3;
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    train_tiny(b.path().string(), ob, [](int64_t step) {
      if (step == 7) ::kill(::getpid(), SIGKILL);  // after the step-6 checkpoint, mid-epoch 2
    });
    std::_Exit(3);  // not reached
  }
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status));
  EXPECT_EQ(WTERMSIG(status), SIGKILL);
  const CheckpointMeta meta = read_checkpoint_meta(b.file("checkpoints/last.pt"));
  EXPECT_EQ(meta.state["step"], 6);
  EXPECT_EQ(meta.state["batch_in_epoch"], 2);
  ob.resume = true;
  TrainResult r;
  const auto resumed = train_tiny(b.path().string(), ob, nullptr, &r);
  EXPECT_EQ(r.steps, 16);
  expect_identical(straight, resumed);
  for (const auto& j : read_metrics(b.path().string()))
    if (j["kind"] == "step") {
      EXPECT_LE(j["step"].get<int>(), 16);
    }
}

TEST(Trainer, ResumeChecksTheConfig) {
  TempDir dir("cfg");
  auto o = test::tiny_options(dir.path().string(), 2, 4);
  train_tiny(dir.path().string(), o);
  auto changed = o;
  changed.resume = true;
  changed.config_yaml = "train:\n  vqvae:\n    epochs: 2\n    lr: 0.02\n";
  try {
    train_tiny(dir.path().string(), changed);
    FAIL() << "expected ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("train.vqvae.lr"), std::string::npos) << e.what();
  }
  // epochs is a documented safe key: more epochs continue the run.
  auto longer = o;
  longer.resume = true;
  longer.train.epochs = 3;
  longer.config_yaml = "train:\n  vqvae:\n    epochs: 3\n    lr: 0.01\n";
  TrainResult r;
  train_tiny(dir.path().string(), longer, nullptr, &r);
  EXPECT_EQ(r.steps, 6);
}

TEST(Trainer, SafeAndUnsafeKeyDifferences) {
  const auto d =
      config_differences("train:\n  vqvae:\n    epochs: 2\n    lr: 1\nrun:\n  threads: 1\n",
                         "train:\n  vqvae:\n    epochs: 5\n    lr: 1\n    clip: 2\nrun:\n  threads: 2\n");
  EXPECT_EQ(d, (std::vector<std::string>{"run.threads", "train.vqvae.clip", "train.vqvae.epochs"}));
}

TEST(Trainer, NonFiniteLossStopsWithTheStepAndSampleAndKeepsTheCheckpoint) {
  TempDir dir("nan");
  torch::manual_seed(3);
  test::TinyStage stage;
  auto corpus = test::tiny_delta_corpus();
  auto o = test::tiny_options(dir.path().string(), 3, 2);
  Trainer t(stage, test::tiny_dataset(corpus, Split::kTrain), std::nullopt, o);
  stage.poison_at = 6;  // second batch of epoch 2
  std::string before;
  t.on_step = [&](int64_t step) {
    if (step == 4) before = read_file_bytes(dir.file("metrics.jsonl"));
  };
  try {
    t.run();
    FAIL() << "expected DataError";
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("step 6"), std::string::npos) << m;
    EXPECT_NE(m.find("rec"), std::string::npos) << m;
    EXPECT_NE(m.find("/u"), std::string::npos) << m;  // a sample id
  }
  const CheckpointMeta meta = read_checkpoint_meta(dir.file("checkpoints/last.pt"));
  EXPECT_EQ(meta.state["step"], 4);  // the end of epoch 1
}

TEST(Trainer, EmptyTrainingSplitIsAnError) {
  TempDir dir("empty");
  test::TinyStage stage;
  auto corpus = test::tiny_delta_corpus(0, 2);
  EXPECT_THROW(Trainer(stage, test::tiny_dataset(corpus, Split::kTrain), std::nullopt,
                       test::tiny_options(dir.path().string())),
               DataError);
}

TEST(Checkpoint, LoadChecksNamesAndShapes) {
  TempDir dir("ck");
  test::TinyNet a;
  CheckpointMeta meta;
  meta.stage = "vqvae";
  meta.config_yaml = "a: 1\n";
  meta.state = {{"x", 1}};
  save_checkpoint(dir.file("a.pt"), *a, nullptr, meta);
  test::TinyNet b;
  const CheckpointMeta back = load_checkpoint(dir.file("a.pt"), *b, nullptr);
  EXPECT_EQ(back.config_yaml, "a: 1\n");
  EXPECT_TRUE(torch::equal(a->enc->weight, b->enc->weight));
  // Another shape: one error naming the tensor and both shapes.
  torch::nn::Sequential other(torch::nn::Linear(6, 9));
  try {
    load_checkpoint(dir.file("a.pt"), *other, nullptr);
    FAIL();
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("missing (0.weight"), std::string::npos) << m;
    EXPECT_NE(m.find("enc.weight"), std::string::npos) << m;
  }
  struct Wide : torch::nn::Module {
    Wide() {
      register_module("enc", torch::nn::Linear(6, 9));
      register_module("dec", torch::nn::Linear(9, 6));
    }
  } wide;
  PN_EXPECT_THROW_WITH(load_checkpoint(dir.file("a.pt"), wide, nullptr), DataError,
                       "enc.weight: file [8, 6] vs module [9, 6]");
  PN_EXPECT_THROW_WITH(load_checkpoint(dir.file("missing.pt"), *b, nullptr), DataError, "not found");
  write_file_atomic(dir.file("junk.pt"), "not a zip");
  PN_EXPECT_THROW_WITH(load_checkpoint(dir.file("junk.pt"), *b, nullptr), DataError, "unreadable");
}

}  // namespace
}  // namespace phonemenet
