// Audio front end, FaceFormer and CodeTalker stage 2 (modules/audio_frontend.h, faceformer.h,
// codetalker.h): log-mel against torchaudio (tests/reference/logmel_twin.py), shapes, masks
// (causality, alignment), teacher forcing vs the cached autoregressive rollout, and tiny trainings
// whose loss must fall.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "phonemenet/core/errors.h"
#include "phonemenet/modules/audio_frontend.h"
#include "phonemenet/modules/codetalker.h"
#include "phonemenet/modules/faceformer.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

torch::Tensor two_tone(int64_t n) {
  const torch::Tensor t = torch::arange(n, torch::kFloat64) / 16000.0;
  return (torch::sin(2 * M_PI * 440 * t) + 0.5 * torch::sin(2 * M_PI * 3000 * t)).to(torch::kFloat32);
}

TEST(LogMel, MatchesTorchaudioTwin) {
  // Values printed by tests/reference/logmel_twin.py (torchaudio MelSpectrogram, HTK, log(x + 1e-6)).
  LogMel lm(AudioFrontendOptions().f_max(8000));
  const torch::Tensor y = lm->forward(two_tone(1600).unsqueeze(0))[0];
  ASSERT_EQ(y.size(0), 11);
  ASSERT_EQ(y.size(1), 80);
  const std::vector<int64_t> bands = {0, 14, 15, 16, 55, 56, 57, 79};
  const std::vector<std::pair<int64_t, std::vector<double>>> expected = {
      {0, {3.5199, 7.7781, 6.6816, 8.0235, 4.2182, 3.5061, 3.0086, 0.1540}},
      {3, {-13.8155, 8.4301, 8.8919, 7.5782, -13.8155, -13.8155, -13.8155, -13.8155}},
      {10, {3.4149, 8.0228, 6.7429, 7.7253, 2.4516, 1.7931, 1.3409, -1.2063}}};
  for (const auto& [f, values] : expected)
    for (size_t b = 0; b < bands.size(); ++b)
      EXPECT_NEAR(y[f][bands[b]].item<double>(), values[b], 1e-2) << "frame " << f << " band " << bands[b];
  const torch::Tensor fb = mel_filterbank(201, 0, 8000, 80, 16000);
  EXPECT_NEAR(fb.sum().item<double>(), 196.151962, 1e-3);
}

TEST(LogMel, SineLandsInItsBand) {
  // A 1 kHz sine: every frame's loudest band is the one whose triangle peaks nearest 1 kHz.
  LogMel lm{AudioFrontendOptions()};
  const torch::Tensor t = torch::arange(8000, torch::kFloat64) / 16000.0;
  const torch::Tensor y = lm->forward(torch::sin(2 * M_PI * 1000 * t).to(torch::kFloat).unsqueeze(0))[0];
  const torch::Tensor fb = lm->filterbank;  // [201, 80]; bin 25 = 1 kHz
  const int64_t band = fb[25].argmax().item<int64_t>();
  for (int64_t f = 2; f < y.size(0) - 2; ++f) EXPECT_EQ(y[f].argmax().item<int64_t>(), band) << "frame " << f;
}

TEST(AudioFrontend, ShapesAndUnknownKind) {
  torch::manual_seed(0);
  AudioFrontend fe(AudioFrontendOptions().channels(16));
  EXPECT_EQ(fe->out_dim(), 16);
  const torch::Tensor y = fe->forward(torch::randn({2, 16000}), 30);
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{2, 30, 16}));
  EXPECT_EQ(fe->forward(torch::randn({1, 300}), 7).sizes(), (std::vector<int64_t>{1, 7, 16}));
  PN_EXPECT_THROW_WITH(AudioFrontend(AudioFrontendOptions().kind("wav2vec3")), ConfigError, "known: logmel");
}

FaceFormerOptions tiny_ff() {
  FaceFormerOptions o(12, 3);
  o.frontend.channels(16).conv_layers(1);
  o.d_model(16).layers(2).heads(4).dropout(0.0).period(5);
  return o;
}

void randomize_head(torch::nn::Linear& l) {
  torch::NoGradGuard ng;
  l->weight.normal_(0, 0.3);
}

TEST(FaceFormer, ZeroInitThenCausalAndAligned) {
  torch::manual_seed(1);
  FaceFormer m(tiny_ff());
  m->eval();
  const torch::Tensor wave = torch::randn({1, 8000});
  const torch::Tensor motion = torch::randn({1, 15, 12});
  const torch::Tensor subj = torch::tensor({1}, torch::kLong);
  torch::NoGradGuard ng;
  EXPECT_EQ(m->forward(wave, motion, subj, torch::Tensor()).abs().max().item<double>(),
            0.0);  // zero-init head
  randomize_head(m->vertice_map_r);
  const torch::Tensor y = m->forward(wave, motion, subj, torch::Tensor());
  ASSERT_EQ(y.sizes(), motion.sizes());
  // Causal: changing the ground truth of frame 9 (input of frame 10) leaves frames 0..9 alone.
  torch::Tensor m2 = motion.clone();
  m2[0][9] += 5.0;
  const torch::Tensor y2 = m->forward(wave, m2, subj, torch::Tensor());
  EXPECT_LT((y2.slice(1, 0, 10) - y.slice(1, 0, 10)).abs().max().item<double>(), 1e-6);
  EXPECT_GT((y2.slice(1, 10) - y.slice(1, 10)).abs().max().item<double>(), 1e-4);
  // The style changes the output.
  const torch::Tensor y3 = m->forward(wave, motion, torch::tensor({2}, torch::kLong), torch::Tensor());
  EXPECT_GT((y3 - y).abs().max().item<double>(), 1e-4);
}

TEST(FaceFormer, RolloutEqualsTeacherForcingOnItsOwnOutput) {
  torch::manual_seed(2);
  FaceFormer m(tiny_ff());
  m->eval();
  randomize_head(m->vertice_map_r);
  torch::NoGradGuard ng;
  const torch::Tensor wave = torch::randn({2, 6400});
  const torch::Tensor subj = torch::tensor({0, 2}, torch::kLong);
  const torch::Tensor g = m->generate(wave, 12, subj);
  ASSERT_EQ(g.sizes(), (std::vector<int64_t>{2, 12, 12}));
  const torch::Tensor tf = m->forward(wave, g, subj, torch::Tensor());
  EXPECT_LT((tf - g).abs().max().item<double>(), 1e-4);
}

/// Motion driven by the audio's loudness envelope: the baselines must learn to follow it.
struct ToyData {
  torch::Tensor wave, motion;
};

ToyData toy(int64_t frames, uint64_t seed, int64_t dim) {
  torch::manual_seed(static_cast<int64_t>(seed));
  const int64_t n = frames * 16000 / 30;
  const torch::Tensor env = torch::rand({frames}).gt(0.5).to(torch::kFloat);  // per frame on/off
  const torch::Tensor per_sample = env.repeat_interleave(n / frames + 1).slice(0, 0, n);
  const torch::Tensor t = torch::arange(n, torch::kFloat64).to(torch::kFloat) / 16000.0;
  ToyData d;
  d.wave = (per_sample * torch::sin(2 * M_PI * 500 * t) + 0.01 * torch::randn({n})).unsqueeze(0);
  d.motion = (env.unsqueeze(1) * torch::linspace(0.5, 1.0, dim).unsqueeze(0)).unsqueeze(0);
  return d;
}

TEST(FaceFormer, TinyTrainLossFalls) {
  torch::manual_seed(3);
  FaceFormerOptions o = tiny_ff();
  o.frontend.dropout(0.0);
  FaceFormer m(o);
  m->train();
  torch::optim::Adam opt(m->parameters(), torch::optim::AdamOptions(3e-3));
  std::vector<ToyData> data;
  for (uint64_t s = 0; s < 4; ++s) data.push_back(toy(20, s, 12));
  const torch::Tensor subj = torch::tensor({0}, torch::kLong);
  double first = 0, last = 0;
  for (int step = 0; step < 60; ++step) {
    const ToyData& d = data[static_cast<size_t>(step) % data.size()];
    opt.zero_grad();
    const torch::Tensor loss =
        masked_mse(m->forward(d.wave, d.motion, subj, torch::Tensor()), d.motion, torch::Tensor());
    loss.backward();
    opt.step();
    if (step < 4) first += loss.item<double>() / 4;
    if (step >= 56) last += loss.item<double>() / 4;
  }
  EXPECT_LT(last, 0.3 * first) << "first " << first << " last " << last;
}

TEST(FaceFormer, AutoregressiveTrainingHasGradients) {
  torch::manual_seed(4);
  FaceFormerOptions o = tiny_ff();
  o.teacher_forcing(false);
  FaceFormer m(o);
  m->train();
  randomize_head(m->vertice_map_r);
  const ToyData d = toy(8, 1, 12);
  const torch::Tensor loss =
      masked_mse(m->forward(d.wave, d.motion, torch::tensor({0}, torch::kLong), torch::Tensor()), d.motion,
                 torch::Tensor());
  loss.backward();
  EXPECT_GT(m->vertice_map->weight.grad().abs().sum().item<double>(), 0.0);  // through the rollout
  EXPECT_GT(m->frontend->convs[0]->as<torch::nn::Conv1dImpl>()->weight.grad().abs().sum().item<double>(),
            0.0);
}

CodeTalkerOptions tiny_ct() {
  CodeTalkerOptions o(2);
  o.vqvae = VqVaeOptions(4).hidden(16).layers(1).heads(2).mlp(32).face_quan_num(4).n_embed(16).dropout(0.0);
  o.frontend.channels(16).conv_layers(1).dropout(0.0);
  o.d_model(16).layers(1).heads(4).dropout(0.0).period(5);
  return o;
}

TEST(CodeTalker, ShapesFrozenStageOneAndLoss) {
  torch::manual_seed(5);
  CodeTalker m(tiny_ct());
  VqVae stage1(tiny_ct().vqvae);
  m->load_vqvae(stage1);
  m->train();
  EXPECT_FALSE(m->autoencoder->is_training());
  for (const auto& p : m->autoencoder->parameters()) EXPECT_FALSE(p.requires_grad());
  const ToyData d = toy(10, 2, 12);
  const CodeTalkerOutput out =
      m->forward(d.wave, d.motion, torch::tensor({1}, torch::kLong), torch::Tensor());
  EXPECT_EQ(out.deltas.sizes(), d.motion.sizes());
  EXPECT_EQ(out.feat_pred.sizes(), (std::vector<int64_t>{1, 40, 4}));
  EXPECT_EQ(out.feat_gt_q.sizes(), out.feat_pred.sizes());
  EXPECT_EQ(out.feat_pred.abs().max().item<double>(), 0.0);  // zero-initialised feat_map
  const CodeTalkerLosses l = codetalker_loss(out, d.motion, torch::Tensor(), m->options);
  EXPECT_NEAR(l.total.item<double>(), l.motion.item<double>() + l.reg.item<double>(), 1e-6);
  // The stage-1 weights were copied.
  EXPECT_TRUE(
      torch::equal(m->autoencoder->quantize_->embedding->weight, stage1->quantize_->embedding->weight));
  m->eval();
  torch::NoGradGuard ng;
  EXPECT_EQ(m->generate(d.wave, 10, torch::tensor({0}, torch::kLong)).sizes(), d.motion.sizes());
}

TEST(CodeTalker, TinyTrainLossFallsAndMotionReachesTheHead) {
  torch::manual_seed(6);
  std::vector<ToyData> data;
  for (uint64_t s = 0; s < 4; ++s) data.push_back(toy(16, s + 10, 12));
  // Stage 1 first (as in use): a tiny VQ-VAE fitted to the toy motion, then frozen inside CodeTalker.
  VqVae stage1(tiny_ct().vqvae);
  {
    torch::optim::Adam o1(stage1->parameters(), torch::optim::AdamOptions(3e-3));
    for (int step = 0; step < 150; ++step) {
      const ToyData& d = data[static_cast<size_t>(step) % data.size()];
      o1.zero_grad();
      const VqVaeOutput vo = stage1->forward(d.motion, torch::Tensor());
      ((vo.recon - d.motion).abs().mean() + vo.quant.loss).backward();
      o1.step();
    }
  }
  CodeTalker m(tiny_ct());
  m->load_vqvae(stage1);
  m->train();
  std::vector<torch::Tensor> params;
  for (const auto& p : m->parameters())
    if (p.requires_grad()) params.push_back(p);
  torch::optim::Adam opt(params, torch::optim::AdamOptions(1e-3));
  double first = 0, last = 0;
  for (int step = 0; step < 80; ++step) {
    const ToyData& d = data[static_cast<size_t>(step) % data.size()];
    opt.zero_grad();
    const CodeTalkerOutput out =
        m->forward(d.wave, d.motion, torch::tensor({0}, torch::kLong), torch::Tensor());
    const CodeTalkerLosses l = codetalker_loss(out, d.motion, torch::Tensor(), m->options);
    l.total.backward();
    opt.step();
    if (step < 4) first += l.total.item<double>() / 4;
    if (step >= 76) last += l.total.item<double>() / 4;
  }
  EXPECT_LT(last, 0.8 * first) << "first " << first << " last " << last;
  // The motion term alone reaches feat_map through the straight-through quantiser and the decoder.
  opt.zero_grad();
  const ToyData& d = data[0];
  const CodeTalkerOutput out =
      m->forward(d.wave, d.motion, torch::tensor({1}, torch::kLong), torch::Tensor());
  codetalker_loss(out, d.motion, torch::Tensor(), m->options).motion.backward();
  EXPECT_GT(m->feat_map->weight.grad().abs().sum().item<double>(), 0.0);
  EXPECT_FALSE(m->autoencoder->decoder->vertice_map_reverse->weight.grad().defined());
}

}  // namespace
}  // namespace phonemenet
