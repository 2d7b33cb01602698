// The real stages on tiny models: padded batching with masks gives the gradients of batch 1 for
// equal-length inputs; frozen parts get no gradient; stage-1 statistics.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "phonemenet/bench/bench.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/modules/weights.h"
#include "phonemenet/train/stages.h"
#include "tests/support.h"
#include "train_fixtures.h"

namespace phonemenet {
namespace {

constexpr int64_t kVertices = 4;  // deltas of 12 numbers per frame

VqVaeOptions tiny_vq() {
  return test::tiny_vq_options(kVertices);
}

PhonemeNetOptions tiny_pn(SubjectMode mode) {
  return test::tiny_phonemenet_options(mode, kVertices, 42, 3);
}

/// Two items with the same S and T (B = 2) and each alone (B = 1).
CorpusBatch make_batch(const std::vector<int64_t>& items, int64_t t = 6) {
  const int64_t b = static_cast<int64_t>(items.size()), s = 3;
  CorpusBatch batch;
  for (int64_t i : items) batch.indices.push_back(i);
  batch.subject = torch::tensor(items, torch::kLong) % 3;
  batch.phone_ids = torch::zeros({b, s}, torch::kLong);
  batch.durations = torch::zeros({b, s}, torch::kLong);
  batch.motion = torch::zeros({b, t, kVertices * 3});
  for (int64_t k = 0; k < b; ++k) {
    const int64_t item = items[static_cast<size_t>(k)];
    for (int64_t j = 0; j < s; ++j) batch.phone_ids[k][j] = 1 + (item * 7 + j * 3) % 39;
    batch.durations[k] = torch::tensor(std::vector<int64_t>{2, 1, t - 3}, torch::kLong);
    torch::manual_seed(100 + item);
    batch.motion[k] = torch::randn({t, kVertices * 3}) * 0.1;
  }
  batch.phone_mask = torch::ones({b, s}, torch::kBool);
  batch.frame_mask = torch::ones({b, t}, torch::kBool);
  batch.frame_lengths = torch::full({b}, t, torch::kLong);
  return batch;
}

std::vector<torch::Tensor> grads_of(TrainStage& stage, const CorpusBatch& batch) {
  auto params = stage.trainable_parameters();
  for (auto& p : params)
    if (p.grad().defined()) p.grad().zero_();
  stage.loss(batch).total.backward();
  std::vector<torch::Tensor> g;
  for (auto& p : params) g.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
  return g;
}

void expect_batch1_equivalence(TrainStage& stage) {
  const auto both = grads_of(stage, make_batch({0, 1}));
  const auto a = grads_of(stage, make_batch({0}));
  const auto b = grads_of(stage, make_batch({1}));
  ASSERT_EQ(both.size(), a.size());
  double biggest = 0;
  for (size_t i = 0; i < both.size(); ++i) {
    const auto mean = (a[i] + b[i]) / 2;
    // float32 sums in another order: compare against the tensor's own scale, not elementwise.
    const double diff = (both[i] - mean).abs().max().item<double>();
    const double scale = mean.abs().max().item<double>();
    EXPECT_LE(diff, 1e-4 * scale + 1e-7) << "parameter " << i << " max diff " << diff << " scale " << scale;
    biggest = std::max(biggest, mean.abs().max().item<double>());
  }
  EXPECT_GT(biggest, 0.0);  // the test would pass trivially on zero gradients
}

TEST(Stages, VqVaeBatchOfEqualLengthsGivesBatch1Gradients) {
  torch::manual_seed(1);
  StageTrainConfig tc;
  VqVaeStage stage(VqVae(tiny_vq()), tc);
  stage.set_training(true);
  expect_batch1_equivalence(stage);
}

TEST(Stages, PhonemeNetSingleBatchOfEqualLengthsGivesBatch1Gradients) {
  torch::manual_seed(2);
  StageTrainConfig tc;
  PhonemeNet net(tiny_pn(SubjectMode::kSingle));
  PhonemeNetStage stage(net, tc, /*freeze_text_encoder=*/false);
  stage.set_training(true);
  expect_batch1_equivalence(stage);
}

/// Makes the sampled latents deterministic: the log-variance half of the last layer of each
/// posterior head gets weight 0 and bias -60 (σ = e^-30), so z = μ up to ~1e-13.
void quiet_latents(PhonemeNet& net) {
  torch::NoGradGuard ng;
  for (const std::string head : {"modulation.global_encoder", "modulation.local_stats"}) {
    std::string last_weight, last_bias;
    for (const auto& kv : net->named_parameters())
      if (kv.key().rfind(head, 0) == 0) (kv.value().dim() == 2 ? last_weight : last_bias) = kv.key();
    ASSERT_FALSE(last_weight.empty()) << head;
    auto w = net->named_parameters()[last_weight];
    auto b = net->named_parameters()[last_bias];
    const int64_t z = w.size(0) / 2;
    w.slice(0, z).zero_();
    b.slice(0, z).fill_(-60.0);
  }
}

TEST(Stages, PhonemeNetMultiBatchOfEqualLengthsGivesBatch1Gradients) {
  torch::manual_seed(3);
  StageTrainConfig tc;
  PhonemeNet net(tiny_pn(SubjectMode::kMulti));
  quiet_latents(net);  // the noise drawn for a batch differs from the noise of two single draws
  PhonemeNetStage stage(net, tc, false);
  stage.set_training(true);
  expect_batch1_equivalence(stage);
}

TEST(Stages, FrozenPartsGetNoGradientAndStayInEvalMode) {
  torch::manual_seed(4);
  StageTrainConfig tc;
  PhonemeNet net(tiny_pn(SubjectMode::kMulti));
  net->load_vqvae(VqVae(tiny_vq()));
  PhonemeNetStage stage(net, tc, /*freeze_text_encoder=*/true);
  stage.set_training(true);
  EXPECT_FALSE(net->vqvae->is_training());
  EXPECT_FALSE(net->text_encoder->is_training());
  EXPECT_TRUE(net->aligner->is_training());
  const auto trainable = stage.trainable_parameters();
  for (const auto& p : net->vqvae->parameters()) EXPECT_FALSE(p.requires_grad());
  for (const auto& p : net->text_encoder->parameters()) EXPECT_FALSE(p.requires_grad());
  const LossTerms l = stage.loss(make_batch({0, 1}));
  l.total.backward();
  for (const auto& p : net->vqvae->parameters()) EXPECT_FALSE(p.grad().defined());
  int with_grad = 0;
  for (const auto& p : trainable) with_grad += p.grad().defined() ? 1 : 0;
  EXPECT_GT(with_grad, 0);
  std::vector<std::string> names;
  for (const auto& [k, v] : l.terms) names.push_back(k);
  EXPECT_EQ(names, (std::vector<std::string>{"motion", "feature", "kl_global", "kl_local", "kl"}));
}

TEST(Stages, VqVaeEpochStatisticsCountCodes) {
  torch::manual_seed(5);
  StageTrainConfig tc;
  VqVaeStage stage(VqVae(tiny_vq()), tc);
  stage.set_training(true);
  stage.begin_epoch();
  stage.loss(make_batch({0, 1}));
  const auto s = stage.epoch_statistics();
  EXPECT_GE(s["used_codes"].get<int64_t>(), 1);
  EXPECT_EQ(s["used_codes"].get<int64_t>() + s["dead_codes"].get<int64_t>(), 8);
  EXPECT_GE(s["perplexity"].get<double>(), 1.0);
  const auto saved = stage.save_epoch_state();
  stage.begin_epoch();
  EXPECT_EQ(stage.epoch_statistics()["used_codes"], 0);
  stage.load_epoch_state(saved);
  EXPECT_EQ(stage.epoch_statistics(), s);
}

// The stage-2 loss of batch b when the aligner is fed `feed` (undefined: the ground truth); no grad.
double loss_with_feed(PhonemeNet& net, const CorpusBatch& b, const torch::Tensor& feed) {
  torch::NoGradGuard ng;
  const torch::Tensor lengths = b.phone_mask.sum(1).to(torch::kLong);
  const PhonemeNetOutput o =
      net->forward(b.phone_ids, lengths, b.durations, b.frame_lengths, b.motion, b.subject, feed);
  return phonemenet_loss(o, b.motion, b.frame_lengths, net->options).total.item<double>();
}

// Scheduled sampling at probability 1: the trained pass sees the model's own teacher-forced
// prediction instead of the ground truth, and so does validation (in eval mode): the validation loss
// measures the input training uses, not the raw ground truth it never sees.
TEST(Stages, ScheduledSamplingFeedsTheModelsOwnPrediction) {
  torch::manual_seed(6);
  StageTrainConfig tc;
  tc.scheduled_sampling = 1.0;
  PhonemeNet net(tiny_pn(SubjectMode::kSingle));
  {
    torch::NoGradGuard ng;  // feat_map starts at zero: make the prediction depend on its input
    net->aligner->feat_map->weight.normal_(0.0, 0.3);
  }
  PhonemeNetStage stage(net, tc, false);
  stage.set_training(true);
  const CorpusBatch b = make_batch({0, 1});
  const torch::Tensor lengths = b.phone_mask.sum(1).to(torch::kLong);
  auto loss_fed = [&](const torch::Tensor& feed) { return loss_with_feed(net, b, feed); };
  torch::Tensor own;
  {
    torch::NoGradGuard ng;
    own = net->forward(b.phone_ids, lengths, b.durations, b.frame_lengths, b.motion, b.subject).deltas_pred;
  }
  const double teacher = loss_fed(torch::Tensor()), sampled = loss_fed(own);
  ASSERT_GT(std::abs(teacher - sampled), 1e-4 * std::abs(teacher));  // the two feeds differ
  EXPECT_NEAR(stage.loss(b).total.item<double>(), sampled, 1e-5 * std::abs(sampled));
  stage.set_training(false);
  torch::Tensor own_eval;
  {
    torch::NoGradGuard ng;
    own_eval =
        net->forward(b.phone_ids, lengths, b.durations, b.frame_lengths, b.motion, b.subject).deltas_pred;
  }
  const double validated = loss_fed(own_eval);
  EXPECT_NEAR(stage.loss(b).total.item<double>(), validated, 1e-5 * std::abs(validated));
  EXPECT_GT(std::abs(stage.loss(b).total.item<double>() - teacher), 1e-4 * std::abs(teacher));
  EXPECT_TRUE(torch::allclose(stage2_feed(net, b, "teacher", 1.0), own_eval));
  EXPECT_FALSE(stage2_feed(net, b, "teacher", 0.0).defined());  // teacher forcing: the ground truth
  // A feed of another shape is one clear error.
  PN_EXPECT_THROW_WITH(net->forward(b.phone_ids, lengths, b.durations, b.frame_lengths, b.motion, b.subject,
                                    own.narrow(1, 0, 2)),
                       c10::Error, "does not match the target");
}

// train.phonemenet.lip_weight w: the lip vertices' coordinates count w times in the motion term (its
// own per-frame denominator), logged as the `lips` term; the other vertices are unchanged.
TEST(Stages, LipWeightCountsTheLipCoordinatesWTimes) {
  torch::manual_seed(8);
  PhonemeNet net(tiny_pn(SubjectMode::kSingle));
  {
    torch::NoGradGuard ng;
    net->aligner->feat_map->weight.normal_(0.0, 0.3);
  }
  const CorpusBatch b = make_batch({0, 1});
  StageTrainConfig plain_config;
  PhonemeNetStage plain(net, plain_config, false);
  plain.set_training(false);
  const LossTerms base = plain.loss(b);
  for (const auto& [name, v] : base.terms) EXPECT_NE(name, "lips");
  StageTrainConfig weighted_config;
  weighted_config.lip_weight = 3.0;
  PhonemeNetStage weighted(net, weighted_config, false);
  weighted.set_training(false);
  PN_EXPECT_THROW_WITH(weighted.loss(b), c10::Error, "lip_weight");  // no lip vertices given
  weighted.set_lip_vertices({1, 3});
  const LossTerms l = weighted.loss(b);
  // By hand: vertices 1 and 3 are coordinates 3..5 and 9..11; 2 items x 6 frames.
  torch::Tensor pred;
  {
    torch::NoGradGuard ng;
    const torch::Tensor lengths = b.phone_mask.sum(1).to(torch::kLong);
    pred = net->forward(b.phone_ids, lengths, b.durations, b.frame_lengths, b.motion, b.subject).deltas_pred;
  }
  const torch::Tensor coords = torch::tensor({3, 4, 5, 9, 10, 11}, torch::kLong);
  const double lips =
      (pred.index_select(2, coords) - b.motion.index_select(2, coords)).pow(2).sum().item<double>() / 12.0;
  ASSERT_GT(lips, 0.0);
  double logged = -1;
  for (const auto& [name, v] : l.terms)
    if (name == "lips") logged = v.item<double>();
  EXPECT_NEAR(logged, lips, 1e-5 * lips);
  EXPECT_NEAR(l.total.item<double>(), base.total.item<double>() + 2.0 * lips, 1e-5 * l.total.item<double>());
  // The config refuses a weight below 1 or not finite, naming the key.
  for (const char* bad : {"0.5", "nan", "inf"})
    PN_EXPECT_THROW_WITH(
        load_experiment(test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments/quickstart.yaml",
                        {std::string("train.phonemenet.lip_weight=") + bad}),
        ConfigError, "train.phonemenet.lip_weight");
}

// train.vqvae.lip_weight w: the lip coordinates count w times in stage 1's reconstruction term, with
// the reconstruction's own distance (|d| for l1, d² for mse) and element-mean denominator.
TEST(Stages, VqVaeLipWeightCountsTheLipCoordinatesWTimes) {
  torch::manual_seed(9);
  VqVae vq(tiny_vq());
  const CorpusBatch b = make_batch({0, 1});
  for (const char* recon_loss : {"l1", "mse"}) {
    SCOPED_TRACE(recon_loss);
    StageTrainConfig plain_config;
    plain_config.recon_loss = recon_loss;
    VqVaeStage plain(vq, plain_config);
    plain.set_training(false);
    const LossTerms base = plain.loss(b);
    for (const auto& [name, v] : base.terms) EXPECT_NE(name, "lips");
    StageTrainConfig weighted_config = plain_config;
    weighted_config.lip_weight = 4.0;
    VqVaeStage weighted(vq, weighted_config);
    weighted.set_training(false);
    PN_EXPECT_THROW_WITH(weighted.loss(b), c10::Error, "train.vqvae.lip_weight");  // no lips given
    weighted.set_lip_vertices({0, 2});
    const LossTerms l = weighted.loss(b);
    torch::Tensor recon;
    {
      torch::NoGradGuard ng;
      recon = vq->forward(b.motion, b.frame_lengths).recon;
    }
    // By hand: vertices 0 and 2 are coordinates 0..2 and 6..8; the denominator is every coordinate
    // of the 2 x 6 frames.
    const torch::Tensor coords = torch::tensor({0, 1, 2, 6, 7, 8}, torch::kLong);
    const torch::Tensor d = recon.index_select(2, coords) - b.motion.index_select(2, coords);
    const double lips = (std::string(recon_loss) == "mse" ? d.pow(2) : d.abs()).sum().item<double>() /
                        (12.0 * static_cast<double>(b.motion.size(2)));
    ASSERT_GT(lips, 0.0);
    double logged = -1;
    for (const auto& [name, v] : l.terms)
      if (name == "lips") logged = v.item<double>();
    EXPECT_NEAR(logged, lips, 1e-5 * lips);
    EXPECT_NEAR(l.total.item<double>(), base.total.item<double>() + 3.0 * lips,
                1e-5 * l.total.item<double>());
    weighted.set_lip_vertices({kVertices});  // one past the last vertex
    PN_EXPECT_THROW_WITH(weighted.loss(b), c10::Error, "beyond the");
  }
  // The config reads the key in the vqvae section and refuses a weight below 1, naming it.
  const std::string quickstart = test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments/quickstart.yaml";
  EXPECT_EQ(load_experiment(quickstart, {"train.vqvae.lip_weight=2.5"}).train.stage("vqvae").lip_weight, 2.5);
  PN_EXPECT_THROW_WITH(load_experiment(quickstart, {"train.vqvae.lip_weight=0"}), ConfigError,
                       "train.vqvae.lip_weight");
}

// feedback: prefix feeds what inference feeds back: the prefix decodes (PhonemeNet::prefix_feedback)
// of the ground truth's codes, or with scheduled sampling 1 of the model's own teacher-forced codes.
TEST(Stages, PrefixFeedbackFeedsPrefixDecodesOfTheCodes) {
  torch::manual_seed(7);
  PhonemeNet net(tiny_pn(SubjectMode::kSingle));
  net->load_vqvae(VqVae(tiny_vq()));
  {
    torch::NoGradGuard ng;
    net->aligner->feat_map->weight.normal_(0.0, 0.3);
  }
  const CorpusBatch b = make_batch({0, 1});
  const torch::Tensor lengths = b.phone_mask.sum(1).to(torch::kLong);
  auto loss_fed = [&](const torch::Tensor& feed) { return loss_with_feed(net, b, feed); };
  torch::Tensor truth_fed, own_fed;
  {
    torch::NoGradGuard ng;
    VqVae& vq = net->vqvae;
    truth_fed = net->prefix_feedback(vq->quantize(vq->encode(b.motion, b.frame_lengths), b.frame_lengths).z_q,
                                     b.frame_lengths);
    const PhonemeNetOutput own =
        net->forward(b.phone_ids, lengths, b.durations, b.frame_lengths, b.motion, b.subject);
    own_fed = net->prefix_feedback(vq->quantize(own.feat_pred, b.frame_lengths).z_q, b.frame_lengths);
  }
  const double teacher = loss_fed(torch::Tensor()), truth = loss_fed(truth_fed), own = loss_fed(own_fed);
  ASSERT_GT(std::abs(teacher - truth), 1e-4 * std::abs(teacher));
  ASSERT_GT(std::abs(truth - own), 1e-4 * std::abs(truth));
  for (double p : {0.0, 1.0}) {
    StageTrainConfig tc;
    tc.feedback = "prefix";
    tc.scheduled_sampling = p;
    PhonemeNetStage stage(net, tc, false);
    stage.set_training(true);
    const double expected = p == 0.0 ? truth : own;
    EXPECT_NEAR(stage.loss(b).total.item<double>(), expected, 1e-5 * std::abs(expected)) << "p = " << p;
    // Validation (eval mode) feeds the same prefix decodes as training (tiny_pn has no dropout, so the
    // model's own codes are the same in both modes), not the raw ground truth.
    stage.set_training(false);
    EXPECT_NEAR(stage.loss(b).total.item<double>(), expected, 1e-5 * std::abs(expected)) << "p = " << p;
    EXPECT_GT(std::abs(stage.loss(b).total.item<double>() - teacher), 1e-4 * std::abs(teacher));
  }
}

}  // namespace
}  // namespace phonemenet

namespace phonemenet {
namespace {

// The bench module (bench/bench.h) times one step of each stage of a config's model and reports the
// analytic GFLOP next to the time; an unknown generate mode is refused before any work.
TEST(Bench, TrainStepOfEachStageAndModeCheck) {
  using namespace bench;  // NOLINT: test scope
  BenchOptions o;
  o.config = test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments/quickstart.yaml";
  o.vertices = 12;
  o.frames = 9;
  o.repeats = 1;
  o.threads = 1;
  const nlohmann::json j = bench_train(o);
  for (const char* stage : {"stage1", "stage2"}) {
    ASSERT_TRUE(j.contains(stage)) << j.dump();
    EXPECT_GT(j[stage]["gflop"].get<double>(), 0) << stage;
    EXPECT_GT(j[stage]["min_s"].get<double>(), 0) << stage;
    EXPECT_GT(j[stage]["fused_parameter_updates"].get<int64_t>(), 0) << stage;
    const auto& p = j[stage]["phases"];
    for (const char* phase : {"loss_s", "backward_s", "optimizer_s"})
      EXPECT_GT(p[phase].get<double>(), 0) << phase;
    // The phases are parts of one step: together at most the slowest step.
    EXPECT_LE(p["loss_s"].get<double>() + p["backward_s"].get<double>() + p["optimizer_s"].get<double>(),
              j[stage]["all_s"][0].get<double>() * 1.5 + 1e-3);
  }
  // quickstart trains stage 2 on the prefix feed: its cost is reported inside the loss phase.
  EXPECT_GT(j["stage2"]["phases"]["feed_s"].get<double>(), 0);
  EXPECT_EQ(j["vertices"].get<int64_t>(), 12);
  o.modes = "exact,turbo";
  PN_EXPECT_THROW_WITH(bench_inference(o), std::exception, "'turbo'");
}

}  // namespace
}  // namespace phonemenet
