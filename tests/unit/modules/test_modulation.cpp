// The multi-subject modulation's options (paper Eq. 5 and 9): the motion posterior q(z | V', H, f_ID)
// with the N(0, I) prior at generation, the local KL summed or averaged over chunks, their config keys.
#include <gtest/gtest.h>
#include <torch/nn/module.h>
#include <torch/types.h>

#include <cmath>
#include <string>
#include <vector>

#include "phonemenet/config/experiment.h"
#include "phonemenet/config/model_config.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/modules/modulation.h"
#include "phonemenet/modules/phonemenet.h"
#include "tests/support.h"
#include "tests/unit/modules/tensor_checks.h"

namespace phonemenet {
namespace modulation_test {

using test::longs;
using test::max_abs;

void randomize(torch::nn::Module& m, double scale = 0.1) {
  torch::NoGradGuard g;
  for (auto& p : m.parameters()) p.add_(torch::randn_like(p) * scale);
}

ModulationOptions tiny(LatentPosterior posterior) {
  return ModulationOptions(16, 3)
      .latent_dim(4)
      .mlp_hidden(8)
      .chunk(4)
      .local_layers(1)
      .local_heads(4)
      .local_ffn(32)
      .dropout(0.0)
      .posterior(posterior)
      .motion_dim(6);
}

bool has_parameter(const torch::nn::Module& m, const std::string& part) {
  for (const auto& p : m.named_parameters())
    if (p.key().find(part) != std::string::npos) return true;
  return false;
}

// ---------------------------------------------------------------- posterior
TEST(ModulationPosterior, MotionPosteriorSeesTheMotionTextPosteriorDoesNot) {
  torch::manual_seed(21);
  const torch::Tensor h = torch::randn({2, 11, 16}), lengths = longs({11, 6}), subject = longs({0, 2});
  torch::Tensor v = torch::randn({2, 11, 6});
  v[1].slice(0, 6).zero_();
  torch::Tensor v2 = v.clone();
  v2[0][3] += 2.0;  // frame 3 of item 0: its global mean and its chunk 0
  v2[1][1] -= 1.5;  // frame 1 of item 1
  for (LatentPosterior post : {LatentPosterior::kText, LatentPosterior::kMotion}) {
    SCOPED_TRACE(latent_posterior_name(post));
    Modulation mod(tiny(post));
    randomize(*mod, 0.3);
    mod->eval();
    torch::NoGradGuard g;
    const ModulationOutput a = mod(h, lengths, subject, LatentMode::kMean, 1.0, v);
    const ModulationOutput b = mod(h, lengths, subject, LatentMode::kMean, 1.0, v2);
    const double dz_g = max_abs(a.z_global, b.z_global), dz_l = max_abs(a.z_local, b.z_local);
    const double dkl = std::abs(a.kl_global.item<double>() - b.kl_global.item<double>()) +
                       std::abs(a.kl_local.item<double>() - b.kl_local.item<double>());
    if (post == LatentPosterior::kMotion) {
      EXPECT_GT(dz_g, 1e-4);
      EXPECT_GT(dz_l, 1e-4);
      EXPECT_GT(dkl, 1e-5);
      EXPECT_GT(max_abs(a.hidden, b.hidden), 1e-5);
      // Motion past an item's length is not seen.
      torch::Tensor v3 = v.clone();
      v3[1].slice(0, 6) += 5.0;
      const ModulationOutput c = mod(h, lengths, subject, LatentMode::kMean, 1.0, v3);
      EXPECT_LE(max_abs(a.z_global, c.z_global), 1e-6);
      EXPECT_LE(max_abs(a.z_local, c.z_local), 1e-6);
    } else {  // text: q(z | H, f_ID), the motion argument is ignored
      EXPECT_EQ(dz_g, 0.0);
      EXPECT_EQ(dz_l, 0.0);
      EXPECT_EQ(dkl, 0.0);
      const ModulationOutput none = mod(h, lengths, subject, LatentMode::kMean, 1.0);
      EXPECT_TRUE(torch::equal(none.hidden, a.hidden));
    }
  }
}

TEST(ModulationPosterior, WithoutMotionTheMotionPosteriorDrawsThePrior) {
  torch::manual_seed(22);
  Modulation mod(tiny(LatentPosterior::kMotion));
  randomize(*mod, 0.3);
  mod->eval();
  torch::NoGradGuard g;
  const torch::Tensor h = torch::randn({2, 11, 16}), lengths = longs({11, 6}), subject = longs({0, 1});
  // Posterior mode without motion = temperature · ε from N(0, I), global first, then the N = 3 chunks.
  torch::manual_seed(5);
  const ModulationOutput p = mod(h, lengths, subject, LatentMode::kPosterior, 0.5);
  torch::manual_seed(5);
  const torch::Tensor eps_g = torch::randn({2, 4}), eps_l = torch::randn({2, 3, 4});
  EXPECT_LE(max_abs(p.z_global, 0.5 * eps_g), 1e-7);
  EXPECT_LE(max_abs(p.z_local, 0.5 * eps_l), 1e-7);
  EXPECT_EQ(p.kl_global.item<double>(), 0.0);
  EXPECT_EQ(p.kl_local.item<double>(), 0.0);
  // Mean mode: the prior's mean; deterministic.
  const ModulationOutput m1 = mod(h, lengths, subject, LatentMode::kMean, 1.0);
  const ModulationOutput m2 = mod(h, lengths, subject, LatentMode::kMean, 1.0);
  EXPECT_EQ(m1.z_global.abs().max().item<double>(), 0.0);
  EXPECT_EQ(m1.z_local.abs().max().item<double>(), 0.0);
  EXPECT_TRUE(torch::equal(m1.hidden, m2.hidden));
  // The posterior with motion is another latent.
  const ModulationOutput w = mod(h, lengths, subject, LatentMode::kMean, 1.0, torch::randn({2, 11, 6}));
  EXPECT_GT(w.z_global.abs().max().item<double>(), 1e-4);
  EXPECT_GT(w.kl_global.item<double>(), 0.0);
}

TEST(ModulationPosterior, TrainingNeedsTheMotionAndItsShapeAndLearnsTheProjection) {
  torch::manual_seed(23);
  Modulation mod(tiny(LatentPosterior::kMotion));
  randomize(*mod, 0.3);
  mod->train();
  const torch::Tensor h = torch::randn({2, 11, 16}), lengths = longs({11, 6}), subject = longs({0, 1});
  PN_EXPECT_THROW_WITH(mod(h, lengths, subject, LatentMode::kPosterior, 1.0), c10::Error,
                       "posterior 'motion' needs the ground-truth motion [B, T, 6] in training");
  PN_EXPECT_THROW_WITH(mod(h, lengths, subject, LatentMode::kPosterior, 1.0, torch::randn({2, 10, 6})),
                       c10::Error, "motion must be [B, T, V·3] = [2, 11, 6], got [2, 10, 6]");
  ModulationOutput o = mod(h, lengths, subject, LatentMode::kPosterior, 1.0, torch::randn({2, 11, 6}));
  (o.kl_global + o.kl_local).backward();
  ASSERT_TRUE(mod->motion_proj->weight.grad().defined());
  EXPECT_GT(mod->motion_proj->weight.grad().abs().sum().item<double>(), 0.0);
  // The motion posterior needs its width; the text posterior has no projection (old checkpoints).
  PN_EXPECT_THROW_WITH(Modulation(tiny(LatentPosterior::kMotion).motion_dim(0)), c10::Error,
                       "the motion posterior needs motion_dim >= 1, got 0");
  EXPECT_TRUE(has_parameter(*mod, "motion_proj"));
  EXPECT_FALSE(has_parameter(*Modulation(tiny(LatentPosterior::kText)), "motion_proj"));
  EXPECT_EQ(parse_latent_posterior("motion"), LatentPosterior::kMotion);
  PN_EXPECT_THROW_WITH(parse_latent_posterior("audio"), c10::Error, "unknown latent posterior 'audio'");
}

// ---------------------------------------------------------------- PhonemeNet
PhonemeNetOptions tiny_net(LatentPosterior posterior) {
  PhonemeNetOptions o;
  o.text_encoder = TextEncoderOptions(42).d_model(16).layers(1).heads(2).ffn_dim(32);
  o.vqvae = VqVaeOptions(10).hidden(32).layers(1).heads(4).mlp(48).face_quan_num(4).n_embed(16).dropout(0.0);
  o.aligner = AlignerOptions(30, 16, 32).d_model(32).layers(1).heads(4).ffn(64).period(5).max_frames(200);
  o.modulation = tiny(posterior).subjects(2).local_heads(2);
  o.mode(SubjectMode::kMulti).use_vq_prior(false);
  return o;
}

TEST(ModulationPosterior, PhonemeNetTrainsOnTheTargetAndGeneratesFromThePrior) {
  const torch::Tensor ids = torch::tensor({{3, 5, 7, 9}, {4, 6, 8, 0}}, torch::kLong);
  const torch::Tensor phone_lengths = longs({4, 3}), frame_lengths = longs({9, 7}), subject = longs({0, 1});
  const torch::Tensor durations = torch::tensor({{2, 3, 1, 3}, {3, 2, 2, 0}}, torch::kLong);
  torch::manual_seed(24);
  torch::Tensor target = torch::randn({2, 9, 30}) * 0.5;
  target[1].slice(0, 7).zero_();
  torch::Tensor target2 = target.clone();
  target2[0].slice(0, 0, 4) += 1.0;
  for (LatentPosterior post : {LatentPosterior::kText, LatentPosterior::kMotion}) {
    SCOPED_TRACE(latent_posterior_name(post));
    torch::manual_seed(25);
    PhonemeNet net(tiny_net(post));
    EXPECT_EQ(net->modulation->options.motion_dim(), 30);  // set from the VQ-VAE's vertices
    randomize(*net, 0.2);
    net->train();
    auto kl = [&](const torch::Tensor& t, bool ask) {
      torch::manual_seed(26);  // the same dropout and ε for both targets
      const PhonemeNetOutput o =
          net(ids, phone_lengths, durations, frame_lengths, t, subject, torch::Tensor(), ask);
      return std::vector<double>{o.kl_global.item<double>(), o.kl_local.item<double>()};
    };
    const std::vector<double> a = kl(target, false), b = kl(target2, false);
    if (post == LatentPosterior::kMotion) {
      EXPECT_GT(std::abs(a[0] - b[0]), 1e-6);
      EXPECT_GT(std::abs(a[1] - b[1]), 1e-6);
    } else {
      EXPECT_EQ(a, b);
    }
    net->eval();
    torch::NoGradGuard g;
    const std::vector<double> e = kl(target, false), ea = kl(target, true), eb = kl(target2, true);
    if (post == LatentPosterior::kMotion) {
      EXPECT_EQ(e, (std::vector<double>{0.0, 0.0}));  // eval, not asked: the prior (no KL)
      EXPECT_GT(ea[0], 0.0);
      EXPECT_GT(std::abs(ea[0] - eb[0]), 1e-6);  // asked: the posterior of the target
    } else {
      EXPECT_EQ(e, ea);
      EXPECT_EQ(ea, eb);
    }
    // Generation has no motion: it runs; with the mean latent it is deterministic.
    const GenerateOptions mean = GenerateOptions().latent(LatentMode::kMean).samples(2);
    const GenerateOutput g1 = net->generate(ids, phone_lengths, durations, subject, mean);
    const GenerateOutput g2 = net->generate(ids, phone_lengths, durations, subject, mean);
    EXPECT_TRUE(torch::equal(g1.deltas, g2.deltas));
    EXPECT_TRUE(torch::allclose(g1.deltas[0], g1.deltas[1], 1e-5, 1e-6));
    const GenerateOutput gp =
        net->generate(ids, phone_lengths, durations, subject, GenerateOptions().samples(2));
    EXPECT_GT(max_abs(gp.deltas[0], gp.deltas[1]), 1e-7);  // posterior/prior samples differ
  }
}

// ---------------------------------------------------------------- local KL
TEST(ModulationLocalKl, SumAndMeanOnAHandBuiltCase) {
  // Global branch off; local_stats maps every chunk to the same (μ, log σ²), so each valid chunk's KL
  // is k = −½ Σ (1 + log σ² − μ² − σ²). Items of 11 and 6 frames in chunks of 4: 3 + 2 valid chunks
  // (item 1's third chunk is padding).
  const std::vector<double> mu = {1.0, -2.0, 0.5, 0.0}, lv = {0.0, 0.5, -1.0, 0.2};
  double k = 0;
  for (size_t i = 0; i < mu.size(); ++i) k += -0.5 * (1 + lv[i] - mu[i] * mu[i] - std::exp(lv[i]));
  torch::manual_seed(27);
  const torch::Tensor h = torch::randn({2, 11, 16}), lengths = longs({11, 6}), subject = longs({0, 1});
  for (LocalKl reduction : {LocalKl::kMean, LocalKl::kSum}) {
    SCOPED_TRACE(local_kl_name(reduction));
    Modulation mod(tiny(LatentPosterior::kText).global(false).local_kl(reduction));
    randomize(*mod, 0.3);
    {
      torch::NoGradGuard g;
      mod->local_stats->weight.zero_();
      std::vector<double> bias = mu;
      bias.insert(bias.end(), lv.begin(), lv.end());
      mod->local_stats->bias.copy_(torch::tensor(bias, torch::kFloat));
    }
    mod->eval();
    const double got = mod(h, lengths, subject, LatentMode::kMean, 1.0).kl_local.item<double>();
    const double want = reduction == LocalKl::kSum ? 5 * k / 2 : k;  // Σ over valid chunks / B, or mean
    EXPECT_NEAR(got, want, 1e-5 * want);
  }
  EXPECT_EQ(parse_local_kl("sum"), LocalKl::kSum);
  PN_EXPECT_THROW_WITH(parse_local_kl("max"), c10::Error, "unknown local KL reduction 'max'");
}

// ---------------------------------------------------------------- config
ExperimentConfig config_from(const std::string& model_yaml) {
  ConfigSource src = load_config_string("data:\n  root: corpus\nmodel:\n" + model_yaml, "exp.yaml");
  return experiment_from_source(src);
}

TEST(ModulationConfig, PosteriorAndLocalKlKeysRoundTrip) {
  const ExperimentConfig d = config_from("  {}\n");
  EXPECT_EQ(d.model.modulation.options.posterior(), LatentPosterior::kText);
  EXPECT_EQ(d.model.modulation.options.local_kl(), LocalKl::kMean);
  EXPECT_NE(d.resolved_yaml.find("posterior: text"), std::string::npos) << d.resolved_yaml;
  EXPECT_NE(d.resolved_yaml.find("local_kl: mean"), std::string::npos) << d.resolved_yaml;
  const ExperimentConfig c = config_from("  modulation: {posterior: motion, local_kl: sum}\n");
  EXPECT_EQ(c.model.modulation.options.posterior(), LatentPosterior::kMotion);
  EXPECT_EQ(c.model.modulation.options.local_kl(), LocalKl::kSum);
  // The resolved config (what a run's config.yaml stores) builds the same options again.
  ConfigSource again = load_config_string(c.resolved_yaml, "config.yaml");
  const ExperimentConfig r = experiment_from_source(again);
  EXPECT_EQ(r.model.modulation.options.posterior(), LatentPosterior::kMotion);
  EXPECT_EQ(r.model.modulation.options.local_kl(), LocalKl::kSum);
  const PhonemeNetOptions o = phonemenet_options(r.model, 10, 2);
  EXPECT_EQ(o.modulation.posterior(), LatentPosterior::kMotion);
  EXPECT_EQ(o.modulation.local_kl(), LocalKl::kSum);
  PN_EXPECT_THROW_WITH(config_from("  modulation: {posterior: audio}\n"), ConfigError,
                       "model.modulation.posterior");
  PN_EXPECT_THROW_WITH(config_from("  modulation: {local_kl: max}\n"), ConfigError,
                       "model.modulation.local_kl");
}

}  // namespace modulation_test
}  // namespace phonemenet
