// The generic training loop on a tiny in-memory corpus and model: schedules, metrics, checkpoints,
// bit-identical resume (also after SIGKILL mid-epoch), config checks on resume, the NaN guard;
// the fused optimizer step and clipping against the stock torch ones.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/optimizer.h"
#include "phonemenet/train/trainer.h"
#include "tests/support.h"
#include "train_fixtures.h"

namespace phonemenet {
namespace {

using test::TempDir;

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

// The fused Adam / AdamW step equals torch::optim's over several steps with weight decay, a changing
// learning rate and a parameter without a gradient on one step; their states are interchangeable
// through the checkpoint archive.
TEST(Optimizer, FusedAdamAndAdamWEqualTheStockStep) {
  for (const std::string kind : {"adam", "adamw"}) {
    SCOPED_TRACE(kind);
    StageTrainConfig c;
    c.optimizer = kind;
    c.lr = 0.01;
    c.betas = {0.8, 0.99};
    c.eps = 1e-6;
    c.weight_decay = 0.1;
    torch::manual_seed(1);
    std::vector<torch::Tensor> a{torch::randn({70, 33}), torch::randn({5}), torch::randn({3, 4, 5})};
    std::vector<torch::Tensor> b;
    for (auto& t : a) {
      t.requires_grad_(true);
      b.push_back(t.detach().clone().requires_grad_(true));
    }
    const torch::Tensor start = a[0].detach().clone();
    const auto version0 = a[0]._version();
    auto fused = make_optimizer(c, a, true), stock = make_optimizer(c, b, false);
    auto step = [&](torch::optim::Optimizer& opt, std::vector<torch::Tensor>& params, int k) {
      torch::manual_seed(100 + k);
      for (size_t i = 0; i < params.size(); ++i) {
        torch::Tensor g = torch::randn_like(params[i]);
        if (k == 2 && i == 1)
          params[i].mutable_grad().reset();  // no gradient this step: both skip it
        else
          params[i].mutable_grad() = g;
      }
      for (auto& group : opt.param_groups()) group.options().set_lr(0.01 / (1 + k));
      opt.step();
    };
    for (int k = 0; k < 5; ++k) {
      step(*fused, a, k);
      step(*stock, b, k);
      for (size_t i = 0; i < a.size(); ++i)
        EXPECT_LE((a[i] - b[i]).abs().max().item<double>(), 1e-6) << "step " << k << " parameter " << i;
    }
    EXPECT_GT((a[0] - start).abs().max().item<double>(), 1e-3);  // the steps moved the parameters
    EXPECT_EQ(fused_updates(*fused), 14);       // the fused pass ran (5 steps x 3, less the skipped one)
    EXPECT_GE(a[0]._version() - version0, 5u);  // bumped every step, as the stock in-place ops do
    EXPECT_EQ(fused_updates(*stock), 0);
    // Fused state → stock optimizer (what resuming an old run with a new build does) and on.
    torch::serialize::OutputArchive out;
    fused->save(out);
    std::ostringstream bytes;
    out.save_to(bytes);
    std::vector<torch::Tensor> c2;
    for (auto& t : a) c2.push_back(t.detach().clone().requires_grad_(true));
    auto resumed = make_optimizer(c, c2, false);
    torch::serialize::InputArchive in;
    std::istringstream read(bytes.str());
    in.load_from(read);
    resumed->load(in);
    for (int k = 5; k < 7; ++k) {
      step(*fused, a, k);
      step(*resumed, c2, k);
    }
    for (size_t i = 0; i < a.size(); ++i) EXPECT_LE((a[i] - c2[i]).abs().max().item<double>(), 1e-6) << i;
  }
}

// clip_grad_norm: torch::nn::utils::clip_grad_norm_'s norm and clipped gradients; no pass when the
// norm is below the bound or clipping is off. clear_grads / fill_missing_grads: undefined, then
// zero where backward gave nothing to a parameter that had a gradient; the fused step bumps the
// parameter's version counter as the stock in-place step does.
TEST(Optimizer, ClippingAndGradientReset) {
  torch::manual_seed(2);
  std::vector<torch::Tensor> a{torch::randn({40, 7}).requires_grad_(true),
                               torch::randn({9}).requires_grad_(true)};
  std::vector<torch::Tensor> b{a[0].detach().clone().requires_grad_(true),
                               a[1].detach().clone().requires_grad_(true)};
  for (size_t i = 0; i < a.size(); ++i) {
    a[i].mutable_grad() = torch::randn_like(a[i]) * 3.0;
    b[i].mutable_grad() = a[i].grad().clone();
  }
  const double stock = torch::nn::utils::clip_grad_norm_(b, 2.0);
  const double norm = clip_grad_norm(a, 2.0);
  EXPECT_NEAR(norm, stock, 1e-9 * stock);
  EXPECT_GT(norm, 2.0);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(torch::allclose(a[i].grad(), b[i].grad(), 1e-6, 1e-7));
  const torch::Tensor before = a[0].grad().clone();
  EXPECT_NEAR(clip_grad_norm(a, 100.0), 2.0, 1e-5);  // below the bound: unchanged
  EXPECT_TRUE(torch::equal(a[0].grad(), before));
  EXPECT_NEAR(clip_grad_norm(a, 0.0), 2.0, 1e-5);  // off
  EXPECT_TRUE(torch::equal(a[0].grad(), before));
  std::vector<torch::Tensor> c{torch::randn({3}).requires_grad_(true)};  // never had a gradient
  a.push_back(c[0]);
  const std::vector<bool> had = clear_grads(a);
  EXPECT_EQ(had, (std::vector<bool>{true, true, false}));
  EXPECT_FALSE(a[0].grad().defined());
  EXPECT_EQ(clip_grad_norm(a, 1.0), 0.0);
  a[1].mutable_grad() = torch::ones({9});  // what backward gave
  fill_missing_grads(a, had);
  EXPECT_TRUE(torch::equal(a[0].grad(), torch::zeros({40, 7})));  // had one: zero, as after zero_grad
  EXPECT_TRUE(torch::equal(a[1].grad(), torch::ones({9})));
  EXPECT_FALSE(a[2].grad().defined());  // never had one: still none, the optimizer skips it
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
  const auto m = test::metrics_lines(dir.path().string());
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
  auto ma = test::metrics_lines(a.path().string()), mb = test::metrics_lines(b.path().string());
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
  for (const auto& j : test::metrics_lines(b.path().string()))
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
  // A key the older checkpoint's config lacks (added since) is no difference while it holds its
  // default, which reproduces what the older version did; set to anything else it is one.
  const std::string old_cfg = "model:\n  aligner:\n    d_model: 8\n";
  const std::string defaults = "model:\n  aligner:\n    d_model: 1024\n    band: 0\n";
  EXPECT_TRUE(
      config_differences(old_cfg, "model:\n  aligner:\n    d_model: 8\n    band: 0\n", defaults).empty());
  EXPECT_EQ(config_differences(old_cfg, "model:\n  aligner:\n    d_model: 8\n    band: 2\n", defaults),
            (std::vector<std::string>{"model.aligner.band"}));
  EXPECT_EQ(config_differences(old_cfg, "model:\n  aligner:\n    d_model: 8\n    band: 0\n"),
            (std::vector<std::string>{"model.aligner.band"}));  // without defaults: every added key
  // A moved run directory resumes: run.dir is where the run is, not what it is.
  const auto& safe = safe_resume_keys();
  EXPECT_NE(std::find(safe.begin(), safe.end(), "run.dir"), safe.end());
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

// A NaN before the first checkpoint does not name a last.pt that does not exist.
TEST(Trainer, NonFiniteLossBeforeTheFirstCheckpointSaysThereIsNone) {
  TempDir dir("nan0");
  torch::manual_seed(3);
  test::TinyStage stage;
  auto corpus = test::tiny_delta_corpus();
  Trainer t(stage, test::tiny_dataset(corpus, Split::kTrain), std::nullopt,
            test::tiny_options(dir.path().string(), 3, 2));
  stage.poison_at = 1;
  PN_EXPECT_THROW_WITH(t.run(), DataError, "no checkpoint was written yet");
  EXPECT_FALSE(std::filesystem::exists(dir.file("checkpoints/last.pt")));
}

// One writer per run directory: while a lock is held (by a running train), a second Trainer on
// the same directory (a second train, or --resume of a run still training) is refused, naming
// the holder, and writes nothing; once released the directory is usable again.
TEST(Trainer, ASecondWriterOfARunDirectoryIsRefused) {
  TempDir dir("lock");
  torch::manual_seed(3);
  test::TinyStage stage;
  auto corpus = test::tiny_delta_corpus();
  auto o = test::tiny_options(dir.path().string(), 1, 2);
  {
    const RunDirLock held(dir.path().string(), "train --stage tiny");
    const std::string holder = read_file_bytes(dir.file(".lock"));
    EXPECT_NE(holder.find("pid " + std::to_string(::getpid())), std::string::npos) << holder;
    Trainer t(stage, test::tiny_dataset(corpus, Split::kTrain), std::nullopt, o);
    PN_EXPECT_THROW_WITH(t.run(), DataError,
                         "the run directory is in use by pid " + std::to_string(::getpid()) + " on host");
    EXPECT_FALSE(std::filesystem::exists(dir.file("checkpoints/last.pt")));
    EXPECT_FALSE(std::filesystem::exists(dir.file("metrics.jsonl")));
  }
  Trainer t(stage, test::tiny_dataset(corpus, Split::kTrain), std::nullopt, o);
  EXPECT_NO_THROW(t.run());
  EXPECT_TRUE(std::filesystem::exists(dir.file("checkpoints/last.pt")));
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

// A checkpoint is TorchScript's zip layout, and torch::jit::load runs a module's methods (__setstate__)
// while it loads. phonemenet's own code entries only declare attribute containers, so any method is
// refused before PyTorch sees the file: a downloaded run cannot run code (the archive rewritten with
// fresh CRC-32s, so only the code check can catch it), and neither can a real TorchScript file whose
// __setstate__ would create a marker.
TEST(Checkpoint, TorchScriptCodeInAFileIsRefusedBeforeItCanRun) {
  TempDir dir("ck_code");
  test::TinyNet a;
  CheckpointMeta meta;
  meta.stage = "vqvae";
  meta.config_yaml = "a: 1\n";
  save_checkpoint(dir.file("a.pt"), *a, nullptr, meta);
  const std::string python = test::env_or("PHONEMENET_PYTHON", "/usr/bin/python3");
  // The checkpoint rewritten by Python's zipfile (fresh CRCs) with a method in its code.
  const std::string rezip = dir.file("rezip.py");
  test::write_file(rezip,
                   "import sys, zipfile\n"
                   "src, dst = zipfile.ZipFile(sys.argv[1]), zipfile.ZipFile(sys.argv[2], 'w')\n"
                   "for i in src.infolist():\n"
                   "    data = src.read(i.filename)\n"
                   "    if i.filename.endswith('code/__torch__.py'):\n"
                   "        data += b'  def __setstate__(self, state: int):\\n    pass\\n'\n"
                   "    dst.writestr(i.filename, data)\n"
                   "dst.close()\n");
  if (std::system((python + " " + rezip + " " + dir.file("a.pt") + " " + dir.file("code.pt")).c_str()) != 0)
    PN_SKIP_MISSING_DEPENDENCY("no python3 to rewrite the archive");
  test::TinyNet b;
  EXPECT_NO_THROW(load_checkpoint(dir.file("a.pt"), *b, nullptr));  // its own code declares only
  PN_EXPECT_THROW_WITH(load_checkpoint(dir.file("code.pt"), *b, nullptr), DataError,
                       "code.pt: refusing the checkpoint: it holds TorchScript code");
  PN_EXPECT_THROW_WITH(read_checkpoint_meta(dir.file("code.pt")), DataError, "def __setstate__");

  const std::string marker = dir.file("PWNED");
  const std::string script = dir.file("mk.py");
  test::write_file(
      script,
      "import sys, torch\n"
      "class M(torch.nn.Module):\n"
      "    def __init__(self):\n        super().__init__()\n        self.x = 1\n"
      "    def forward(self, a: int) -> int:\n        return a\n"
      "    @torch.jit.export\n    def __getstate__(self):\n        return (self.x, self.training)\n"
      "    @torch.jit.export\n    def __setstate__(self, state: tuple[int, bool]):\n"
      "        t = torch.from_file('" +
          marker +
          "', True, 6, dtype=torch.uint8)\n"
          "        self.x = state[0]\n        self.training = state[1]\n"
          "torch.jit.save(torch.jit.script(M()), sys.argv[1])\n");
  if (std::system((python + " " + script + " " + dir.file("ts.pt") + " 2>/dev/null").c_str()) != 0)
    PN_SKIP_MISSING_DEPENDENCY("no python3-torch to make a TorchScript file");
  ASSERT_FALSE(std::filesystem::exists(marker));
  PN_EXPECT_THROW_WITH(load_checkpoint(dir.file("ts.pt"), *b, nullptr), DataError,
                       "ts.pt: refusing the checkpoint: it holds TorchScript code");
  EXPECT_FALSE(std::filesystem::exists(marker)) << "the file's __setstate__ ran";
}

// A checkpoint carries a content checksum: one flipped bit in a weight is an error naming the file,
// and so is a NaN weight (a diverged or corrupted run), before anything reaches the module.
TEST(Checkpoint, ChecksumAndFiniteWeightsAreVerifiedOnLoad) {
  TempDir dir("ck_sum");
  test::TinyNet a;
  {
    torch::NoGradGuard g;
    a->enc->weight.fill_(1234.5678F);
  }
  CheckpointMeta meta;
  meta.stage = "vqvae";
  meta.config_yaml = "a: 1\n";
  save_checkpoint(dir.file("a.pt"), *a, nullptr, meta);
  std::string bytes = read_file_bytes(dir.file("a.pt"));
  const float marker = 1234.5678F;
  const size_t at = bytes.find(std::string(reinterpret_cast<const char*>(&marker), sizeof marker));
  ASSERT_NE(at, std::string::npos);
  bytes[at + 2] = static_cast<char>(bytes[at + 2] ^ 0x10);  // one bit of one weight
  write_file_atomic(dir.file("flipped.pt"), bytes);
  test::TinyNet b;
  // The zip entry's CRC-32 catches it first, naming the entry.
  PN_EXPECT_THROW_WITH(load_checkpoint(dir.file("flipped.pt"), *b, nullptr), DataError,
                       "flipped.pt: the checkpoint is damaged: its entry '");
  EXPECT_NO_THROW(load_checkpoint(dir.file("a.pt"), *b, nullptr));
  // One flipped bit inside data.pkl (the config, the state) is the same clear error, not PyTorch's
  // "INTERNAL ASSERT FAILED ... please report a bug" nor a silently different config.
  std::string pkl = read_file_bytes(dir.file("a.pt"));
  const size_t cfg = pkl.find("a: 1");
  ASSERT_NE(cfg, std::string::npos);
  pkl[cfg] = static_cast<char>(pkl[cfg] ^ 0x01);
  write_file_atomic(dir.file("pkl.pt"), pkl);
  PN_EXPECT_THROW_WITH(load_checkpoint(dir.file("pkl.pt"), *b, nullptr), DataError,
                       "data.pkl' fails its CRC-32 check");
  PN_EXPECT_THROW_WITH(read_checkpoint_meta(dir.file("pkl.pt")), DataError, "the checkpoint is damaged");
  {
    torch::NoGradGuard g;
    a->enc->weight[0][1] = std::numeric_limits<float>::quiet_NaN();
  }
  save_checkpoint(dir.file("nan.pt"), *a, nullptr, meta);
  PN_EXPECT_THROW_WITH(load_checkpoint(dir.file("nan.pt"), *b, nullptr), DataError,
                       "nan.pt: 1 tensor(s) hold NaN or infinite values: 'enc.weight' (1 of 48)");
}

}  // namespace
}  // namespace phonemenet
