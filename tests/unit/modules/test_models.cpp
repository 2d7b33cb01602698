// VQ-VAE, aligner, modulation and PhonemeNet: shapes, masks, batching, gradients, freezing, the KV
// cache, overfitting, bad input, and parity with the Python twin (tests/reference/codetalker_twin.py)
// including a fake CodeTalker checkpoint through scripts/convert_codetalker.py.
#include <ATen/Parallel.h>
#include <gtest/gtest.h>
#include <torch/nn/module.h>
#include <torch/optim/adam.h>
#include <torch/types.h>

#include <cmath>
#include <filesystem>
#include <limits>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/functional.h"
#include "phonemenet/modules/phonemenet.h"
#include "phonemenet/modules/transformer.h"
#include "phonemenet/modules/weights.h"
#include "tests/support.h"
#include "tests/unit/modules/tensor_checks.h"

namespace phonemenet {
namespace models_test {

using test::longs;
using test::max_abs;

using test::TempDir;

VqVaeOptions tiny_vq(bool compat = false) {
  return VqVaeOptions(10)
      .hidden(32)
      .layers(1)
      .heads(4)
      .mlp(48)
      .face_quan_num(4)
      .n_embed(16)
      .codetalker_compat(compat);
}

AlignerOptions tiny_aligner(int64_t motion = 30, int64_t memory = 16, int64_t out = 32) {
  return AlignerOptions(motion, memory, out).d_model(32).layers(2).heads(4).ffn(64).period(5).max_frames(200);
}

void randomize(torch::nn::Module& m, double scale = 0.1) {
  torch::NoGradGuard g;
  for (auto& p : m.parameters()) p.add_(torch::randn_like(p) * scale);
}

// ---------------------------------------------------------------- functional
TEST(Functional, BiasedCausalMaskMatchesFormula) {
  EXPECT_EQ(alibi_slopes(4), (std::vector<double>{0.25, 0.0625, 0.015625, 0.00390625}));
  torch::Tensor m = biased_causal_mask(4, 7, 3);
  ASSERT_EQ(m.sizes(), (c10::IntArrayRef{4, 7, 7}));
  EXPECT_TRUE(std::isinf(m[0][2][3].item<float>()));
  EXPECT_FLOAT_EQ(m[0][6][6].item<float>(), 0.f);
  EXPECT_FLOAT_EQ(m[0][6][4].item<float>(), 0.f);     // i − j = 2 < period
  EXPECT_FLOAT_EQ(m[0][6][3].item<float>(), -0.25f);  // floor(3/3) = 1
  EXPECT_FLOAT_EQ(m[1][6][0].item<float>(), -2 * 0.0625f);
  torch::Tensor a = alignment_mask(3, 6);
  EXPECT_TRUE(torch::equal(
      a.logical_not().to(torch::kLong),
      torch::tensor({{1, 1, 0, 0, 0, 0}, {0, 0, 1, 1, 0, 0}, {0, 0, 0, 0, 1, 1}}, torch::kLong)));
  EXPECT_THROW(alignment_mask(3, 4), c10::Error);
  // Band 1 over one memory frame per frame (x = blocked):
  //          j 0 1 2 3
  //   i = 0    . . x x
  //   i = 1    . . . x
  //   i = 2    x . . .
  //   i = 3    x x . .
  EXPECT_TRUE(
      torch::equal(alignment_mask(4, 4, torch::kCPU, 1).logical_not().to(torch::kLong),
                   torch::tensor({{1, 1, 0, 0}, {1, 1, 1, 0}, {0, 1, 1, 1}, {0, 0, 1, 1}}, torch::kLong)));
  // Band 1 with two memory positions per frame: frame i sees the memory of frames i − 1 .. i + 1.
  EXPECT_TRUE(torch::equal(
      alignment_mask(3, 6, torch::kCPU, 1).logical_not().to(torch::kLong),
      torch::tensor({{1, 1, 1, 1, 0, 0}, {1, 1, 1, 1, 1, 1}, {0, 0, 1, 1, 1, 1}}, torch::kLong)));
  EXPECT_TRUE(torch::equal(alignment_mask(5, 5, torch::kCPU, 0), alignment_mask(5, 5)));
  EXPECT_THROW(alignment_mask(3, 3, torch::kCPU, -1), c10::Error);
  // The step masks are rows of it.
  const torch::Tensor slopes = torch::tensor(alibi_slopes(4), torch::kDouble).to(torch::kFloat);
  for (int64_t t = 0; t < 4; ++t)
    EXPECT_TRUE(
        torch::equal(step_masks(slopes, t, 4, 3, 1).blocked[0], alignment_mask(4, 4, torch::kCPU, 1)[t]));
  torch::Tensor p = periodic_positions(7, 4, 3);
  EXPECT_TRUE(torch::equal(p[4], p[1]));
  EXPECT_TRUE(torch::equal(p.slice(0, 0, 3), sinusoidal_positions(3, 4)));
}

// Key padding alone: an item's attention is that over its valid keys only, and an item with no
// valid key gives a zero attention output (out_proj of 0 = its bias), not NaN.
TEST(Functional, AttentionOverPaddedKeysAndAnItemWithNoValidKey) {
  torch::manual_seed(2);
  MultiheadAttention mha(8, 2, 0.0);
  {
    torch::NoGradGuard ng;
    mha->out_proj->bias.normal_();
  }
  const torch::Tensor q = torch::randn({3, 2, 8}), kv = torch::randn({3, 4, 8});
  const torch::Tensor padding =
      torch::tensor({0, 0, 1, 1, 0, 0, 0, 0, 1, 1, 1, 1}, torch::kLong).view({3, 4}).to(torch::kBool);
  torch::NoGradGuard ng;
  const torch::Tensor out = mha(q, kv, kv, torch::Tensor(), torch::Tensor(), padding);
  ASSERT_TRUE(torch::isfinite(out).all().item<bool>());
  const torch::Tensor first =
      mha(q.narrow(0, 0, 1), kv.narrow(0, 0, 1).narrow(1, 0, 2), kv.narrow(0, 0, 1).narrow(1, 0, 2),
          torch::Tensor(), torch::Tensor(), torch::Tensor());
  EXPECT_LE((out[0] - first[0]).abs().max().item<double>(), 1e-6);
  const torch::Tensor all = mha(q.narrow(0, 1, 1), kv.narrow(0, 1, 1), kv.narrow(0, 1, 1), torch::Tensor(),
                                torch::Tensor(), torch::Tensor());
  EXPECT_LE((out[1] - all[0]).abs().max().item<double>(), 1e-6);
  EXPECT_TRUE(torch::allclose(out[2], mha->out_proj->bias.expand({2, 8})));
}

TEST(Functional, ReplicatePadPerSequence) {
  torch::Tensor x = torch::arange(5, torch::kFloat).view({1, 1, 5}).repeat({2, 1, 1});
  torch::Tensor y = replicate_pad_channels_first(x, longs({5, 3}), 2);
  EXPECT_TRUE(torch::equal(y[0][0], torch::tensor({0.f, 0.f, 0.f, 1.f, 2.f, 3.f, 4.f, 4.f, 4.f})));
  EXPECT_TRUE(torch::equal(y[1][0].slice(0, 0, 7), torch::tensor({0.f, 0.f, 0.f, 1.f, 2.f, 2.f, 2.f})));
}

// dropout: seeded by torch's generator (same seed, same mask; the next call another), keeps 1 − p
// of the elements scaled by 1/(1 − p), whatever the thread count; its gradient is the same noise;
// dropout_noise_diagonal is the diagonal of the noise a [B, H, T, T] call would draw.
TEST(Functional, DropoutIsSeededKeepsOneMinusPAndItsDiagonal) {
  const torch::Tensor ones = torch::ones({3, 4, 50, 50});
  torch::manual_seed(7);
  const torch::Tensor a = phonemenet::dropout(ones, 0.3, true), b = phonemenet::dropout(ones, 0.3, true);
  torch::manual_seed(7);
  const int threads = at::get_num_threads();
  at::set_num_threads(1);
  const torch::Tensor a1 = phonemenet::dropout(ones, 0.3, true);
  at::set_num_threads(threads);
  EXPECT_TRUE(torch::equal(a, a1));
  EXPECT_FALSE(torch::equal(a, b));
  const torch::Tensor kept = a > 0;
  EXPECT_NEAR(kept.to(torch::kDouble).mean().item<double>(), 0.7, 0.01);  // 30,000 elements
  EXPECT_TRUE(torch::allclose(a.masked_select(kept), torch::full({1}, 1.0f / 0.7f)));
  EXPECT_NEAR(kept.select(3, 0).to(torch::kDouble).mean().item<double>(), 0.7, 0.04);  // no stripes
  EXPECT_TRUE(torch::equal(phonemenet::dropout(ones, 0.3, false), ones));
  EXPECT_TRUE(torch::equal(phonemenet::dropout(ones, 0.0, true), ones));
  torch::manual_seed(7);
  EXPECT_TRUE(torch::equal(dropout_noise_diagonal(3, 4, 50, 0.3), a.diagonal(0, 2, 3)));
  torch::Tensor x = torch::randn({5, 6}).requires_grad_(true);
  torch::manual_seed(8);
  torch::Tensor y = phonemenet::dropout(x, 0.5, true);
  y.sum().backward();
  torch::manual_seed(8);
  EXPECT_TRUE(torch::equal(x.grad(), phonemenet::dropout(torch::ones({5, 6}), 0.5, true)));
  EXPECT_THROW(phonemenet::dropout(x, 1.0, true), c10::Error);
}

// ---------------------------------------------------------------- VQ-VAE
TEST(VqVae, ShapesKeysAndQuantizerPicksNearestCode) {
  torch::manual_seed(0);
  VqVae vq(tiny_vq(true));
  vq->eval();
  torch::Tensor x = torch::randn({2, 7, 30});
  VqVaeOutput o = vq(x, torch::Tensor());
  EXPECT_EQ(o.recon.sizes(), (c10::IntArrayRef{2, 7, 30}));
  EXPECT_EQ(o.z_e.sizes(), (c10::IntArrayRef{2, 28, 8}));
  EXPECT_EQ(o.quant.indices.sizes(), (c10::IntArrayRef{2, 28}));
  // nearest code by brute force
  torch::Tensor e = vq->quantize_->embedding->weight;
  torch::Tensor d = (o.z_e.unsqueeze(2) - e.view({1, 1, 16, 8})).pow(2).sum(-1);
  EXPECT_TRUE(torch::equal(d.argmin(-1), o.quant.indices));
  EXPECT_TRUE(torch::allclose(o.quant.z_q, e.index_select(0, o.quant.indices.flatten()).view({2, 28, 8}),
                              1e-5, 1e-6));
  EXPECT_NEAR(o.quant.usage.sum().item<double>(), 56.0, 1e-6);
  EXPECT_GE(o.quant.perplexity.item<double>(), 1.0);
  bool has_key = false;
  for (auto& [name, t] : named_tensors(*vq)) has_key = has_key || name == "encoder.squasher.0.0.weight";
  EXPECT_TRUE(has_key);
  EXPECT_EQ(vq->named_parameters().size(), 35u);  // encoder 6 + 11 per layer, decoder 6 + 11, codebook 1
}

TEST(VqVae, PaddedBatchEqualsSingleSequences) {
  torch::manual_seed(1);
  VqVae vq(tiny_vq(false));
  randomize(*vq);
  vq->eval();
  torch::Tensor a = torch::randn({1, 9, 30}), b = torch::randn({1, 5, 30});
  torch::Tensor batch = torch::cat({a, torch::cat({b, torch::zeros({1, 4, 30})}, 1)}, 0);
  torch::NoGradGuard g;
  VqVaeOutput ob = vq(batch, longs({9, 5}));
  VqVaeOutput oa = vq(a, torch::Tensor()), o1 = vq(b, torch::Tensor());
  EXPECT_LE(max_abs(ob.recon[0], oa.recon[0]), 1e-5);
  EXPECT_LE(max_abs(ob.recon[1].slice(0, 0, 5), o1.recon[0]), 1e-5);
  EXPECT_TRUE(torch::equal(ob.quant.indices[1].slice(0, 0, 20), o1.quant.indices[0]));
  EXPECT_EQ(ob.recon[1].slice(0, 5).abs().max().item<float>(), 0.f);
}

// model.vqvae.causal: the frames decoded from a prefix of the codes are the first frames of the whole
// decode, and a frame's output depends on no code later than it nor more than layers · lookback + 4
// frames earlier. The paper's decoder has neither property (so this test can tell them apart).
TEST(VqVae, CausalDecoderFramesDependOnlyOnEarlierCodesWithinTheWindow) {
  torch::manual_seed(4);
  const int64_t layers = 2, lookback = 3, reach = layers * lookback + 4;
  VqVae causal(tiny_vq(false).layers(layers).causal(true).lookback(lookback).dropout(0.0));
  VqVae paper(tiny_vq(false).layers(layers).dropout(0.0));
  randomize(*causal);
  randomize(*paper);
  causal->eval();
  paper->eval();
  torch::NoGradGuard g;
  const int64_t T = 24;
  const torch::Tensor codes = torch::randint(0, 16, {1, T * 4}, torch::kLong);
  const torch::Tensor whole = causal->decode_indices(codes, torch::Tensor());  // [1, T, 30]
  const torch::Tensor whole_paper = paper->decode_indices(codes, torch::Tensor());
  double paper_prefix_gap = 0;
  for (int64_t t : {1, 5, 13, 23}) {
    const torch::Tensor prefix = causal->decode_indices(codes.slice(1, 0, t * 4), torch::Tensor());
    EXPECT_LE(max_abs(prefix[0], whole[0].slice(0, 0, t)), 1e-5) << "prefix of " << t << " frames";
    const torch::Tensor pp = paper->decode_indices(codes.slice(1, 0, t * 4), torch::Tensor());
    paper_prefix_gap = std::max(paper_prefix_gap, max_abs(pp[0], whole_paper[0].slice(0, 0, t)));
  }
  EXPECT_GT(paper_prefix_gap, 1e-3);  // the non-causal decoder's frames move when later codes arrive
  // Change frame 0's codes: frames up to `reach` may move, later ones may not.
  torch::Tensor other = codes.clone();
  other.slice(1, 0, 4).copy_((codes.slice(1, 0, 4) + 1) % 16);
  const torch::Tensor moved = (causal->decode_indices(other, torch::Tensor()) - whole).abs().amax({0, 2});
  EXPECT_GT(moved[0].item<float>(), 1e-4);
  EXPECT_LE(moved.slice(0, reach + 1).max().item<float>(), 1e-6) << moved;
  // The padded batch and trunk_at keep the mask.
  const torch::Tensor z = causal->quantize_->lookup(codes).reshape({1, T, -1});
  const torch::Tensor trunk = causal->decoder->trunk(z, torch::Tensor());
  for (int64_t t : {0, 9, 23})
    EXPECT_LE(max_abs(causal->decoder->trunk_at(z, torch::Tensor(), t), trunk.select(1, t)), 1e-5) << t;
  const torch::Tensor batch =
      torch::cat({z, torch::cat({z.slice(1, 0, 10), torch::zeros({1, T - 10, z.size(2)})}, 1)});
  const torch::Tensor out = causal->decoder(batch, longs({T, 10}));
  EXPECT_LE(max_abs(out[1].slice(0, 0, 10), whole[0].slice(0, 0, 10)), 1e-5);
  EXPECT_THROW(VqVae(tiny_vq(false).causal(true).lookback(-1)), c10::Error);
  // One frame at a time (step_causal, the generation loop's path): trunk row t for every t, also
  // well past the window (T = 24 > reach = 10), from the frames' codes alone.
  VqDecoderImpl::CausalState state;
  for (int64_t t = 0; t < T; ++t)
    ASSERT_LE(max_abs(causal->decoder->step_causal(z.select(1, t), state), trunk.select(1, t)), 1e-5) << t;
  EXPECT_EQ(state.keys.size(), static_cast<size_t>(layers));
  EXPECT_EQ(state.keys[0].size(2), lookback + 1);  // only the window is kept
  VqDecoderImpl::CausalState none;
  EXPECT_THROW(paper->decoder->step_causal(z.select(1, 0), none), c10::Error);
}

// Unmeasured frames (CorpusBatch::loss_mask false) do not count: whatever the target holds there,
// both losses equal the loss over the measured frames alone.
TEST(Losses, LossMaskSkipsUnmeasuredFrames) {
  torch::manual_seed(4);
  const torch::Tensor pred = torch::randn({2, 6, 9});
  torch::Tensor target = torch::randn({2, 6, 9});
  const torch::Tensor lengths = torch::tensor({6, 4}, torch::kLong);
  torch::Tensor mask = torch::ones({2, 6}, torch::kBool);
  mask[0][2] = false;
  mask[1][1] = false;
  VqVaeOutput vo;
  vo.recon = pred;
  vo.quant.loss = vo.quant.commit_loss = vo.quant.codebook_loss = vo.quant.perplexity = torch::zeros({});
  PhonemeNetOutput po;
  po.deltas_pred = pred;
  const PhonemeNetOptions opts;
  const double v1 = vqvae_loss(vo, target, lengths, 1.0, mask).recon.item<double>();
  const double p1 = phonemenet_loss(po, target, lengths, opts, mask).motion.item<double>();
  target[0][2].fill_(1e3);  // garbage on the unmeasured frames
  target[1][1].fill_(-1e3);
  EXPECT_DOUBLE_EQ(vqvae_loss(vo, target, lengths, 1.0, mask).recon.item<double>(), v1);
  EXPECT_DOUBLE_EQ(phonemenet_loss(po, target, lengths, opts, mask).motion.item<double>(), p1);
  // Without the mask the garbage counts: the test can fail.
  EXPECT_GT(vqvae_loss(vo, target, lengths, 1.0).recon.item<double>(), 10 * v1);
  // By hand: frames 0..5 of item 0 except 2, frames 0..3 of item 1 except 1 (8 frames, 9 values each).
  torch::Tensor keep = torch::zeros({2, 6});
  keep[0].fill_(1);
  keep[0][2] = 0;
  keep[1].narrow(0, 0, 4).fill_(1);
  keep[1][1] = 0;
  const double l1 = ((pred - target).abs() * keep.unsqueeze(2)).sum().item<double>() / (8 * 9);
  EXPECT_NEAR(v1, l1, 1e-5);
}

TEST(VqVae, GradientsStraightThroughAndFrozen) {
  torch::manual_seed(2);
  VqVae vq(tiny_vq(false));
  torch::Tensor x = torch::randn({1, 6, 30});
  VqVaeLosses l = vqvae_loss(vq(x, torch::Tensor()), x, torch::Tensor());
  l.total.backward();
  for (auto& p : vq->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0.0) << p.key();
  }
  vq->set_frozen(true);
  vq->train();
  EXPECT_FALSE(vq->is_training());
  for (auto& p : vq->parameters()) EXPECT_FALSE(p.requires_grad());
}

TEST(VqVae, BadInputNamesShapeAndLimit) {
  VqVae vq(tiny_vq(false).max_frames(8));
  PN_EXPECT_THROW_WITH(vq(torch::randn({1, 4, 33}), torch::Tensor()), c10::Error,
                       "(10 vertices), got [1, 4, 33]");
  PN_EXPECT_THROW_WITH(vq(torch::randn({1, 9, 30}), torch::Tensor()), c10::Error, "9 frames is outside 1..8");
  PN_EXPECT_THROW_WITH(vq->decode_indices(longs({0, 99, 1, 2}).view({1, 4}), torch::Tensor()), c10::Error,
                       "code index 99 is outside 0..15");
#ifndef NDEBUG
  torch::Tensor bad = torch::zeros({1, 3, 30});
  bad[0][1][2] = std::numeric_limits<float>::quiet_NaN();
  PN_EXPECT_THROW_WITH(vq(bad, torch::Tensor()), c10::Error, "non-finite value (nan) at [0, 1, 2]");
#endif
}

TEST(VqVae, OverfitsTwoSequences) {
  torch::manual_seed(3);
  VqVae vq(VqVaeOptions(10).hidden(32).layers(1).heads(4).mlp(64).face_quan_num(4).n_embed(32).dropout(0.0));
  torch::Tensor t = torch::linspace(0, 1, 12).view({1, 12, 1});
  torch::Tensor basis = torch::randn({1, 1, 30});
  torch::Tensor x = torch::cat({torch::sin(6 * t) * basis, torch::cos(4 * t) * basis.flip(2)}, 0);
  torch::optim::Adam opt(vq->parameters(), torch::optim::AdamOptions(3e-3));
  double first = 0, last = 0;
  for (int step = 0; step < 300; ++step) {
    opt.zero_grad();
    VqVaeLosses l = vqvae_loss(vq(x, torch::Tensor()), x, torch::Tensor());
    l.total.backward();
    opt.step();
    if (step == 0) first = l.recon.item<double>();
    last = l.recon.item<double>();
  }
  RecordProperty("stage1_recon_l1_first", std::to_string(first));
  RecordProperty("stage1_recon_l1_last", std::to_string(last));
  const double scale = x.abs().mean().item<double>();
  EXPECT_LT(last, 0.1 * scale) << "first " << first << " last " << last << " mean |x| " << scale;
}

// ---------------------------------------------------------------- aligner
TEST(Aligner, KvCacheEqualsTeacherForcing) {
  for (int64_t frames : {1, 2, 37, 150}) {
    torch::manual_seed(4);
    Aligner al(tiny_aligner());
    randomize(*al);
    al->eval();
    torch::Tensor motion = torch::randn({2, frames, 30}), memory = torch::randn({2, frames, 16});
    torch::NoGradGuard g;
    torch::Tensor prev = AlignerImpl::shift_right(motion);
    torch::Tensor full = al(prev, memory, torch::Tensor());
    AlignerCache cache = al->start(memory, torch::Tensor());
    std::vector<torch::Tensor> steps;
    for (int64_t t = 0; t < frames; ++t) steps.push_back(al->step(prev.select(1, t), cache));
    const double err = max_abs(torch::stack(steps, 1), full);
    RecordProperty("kv_cache_max_abs_err_T" + std::to_string(frames), std::to_string(err));
    EXPECT_LE(err, 1e-5) << "T = " << frames;
    EXPECT_THROW(al->step(prev.select(1, 0), cache), c10::Error);
  }
}

TEST(Aligner, CausalZeroInitAndLimit) {
  torch::manual_seed(5);
  Aligner al(tiny_aligner());
  torch::Tensor prev = torch::randn({1, 8, 30}), memory = torch::randn({1, 8, 16});
  EXPECT_EQ(al(prev, memory, torch::Tensor()).abs().max().item<float>(), 0.f);  // zero head
  randomize(*al);
  al->eval();
  torch::Tensor base = al(prev, memory, torch::Tensor());
  torch::Tensor prev2 = prev.clone(), memory2 = memory.clone();
  prev2[0][5] += 1.0;
  memory2[0][6] += 1.0;
  torch::Tensor changed = al(prev2, memory2, torch::Tensor());
  EXPECT_LE(max_abs(changed.slice(1, 0, 5), base.slice(1, 0, 5)), 1e-6);  // frames < 5 unaffected
  EXPECT_GT(max_abs(changed.slice(1, 5), base.slice(1, 5)), 1e-4);
  PN_EXPECT_THROW_WITH(al(torch::randn({1, 201, 30}), torch::randn({1, 201, 16}), torch::Tensor()),
                       c10::Error, "201 frames is outside 1..200");
}

// ---------------------------------------------------------------- modulation
TEST(Modulation, IdentityAtInitKlAndSubjects) {
  torch::manual_seed(6);
  Modulation mod(
      ModulationOptions(16, 3).latent_dim(4).mlp_hidden(8).chunk(4).local_layers(1).local_heads(4).local_ffn(
          32));
  torch::Tensor h = torch::randn({2, 11, 16});
  ModulationOutput o = mod(h, longs({11, 6}), longs({0, 2}), LatentMode::kPosterior, 1.0);
  EXPECT_LE(max_abs(o.hidden[0], h[0]), 1e-6);
  EXPECT_EQ(o.z_local.sizes(), (c10::IntArrayRef{2, 3, 4}));
  EXPECT_GE(o.kl_global.item<double>(), 0.0);
  EXPECT_GE(o.kl_local.item<double>(), 0.0);
  PN_EXPECT_THROW_WITH(mod(h, torch::Tensor(), longs({0, 3}), LatentMode::kMean, 1.0), c10::Error,
                       "subject[1] = 3 is outside the subject table 0..2");
  randomize(*mod);
  mod->eval();
  ModulationOutput m1 = mod(h, torch::Tensor(), longs({0, 1}), LatentMode::kMean, 1.0);
  ModulationOutput m2 = mod(h, torch::Tensor(), longs({0, 1}), LatentMode::kMean, 1.0);
  EXPECT_TRUE(torch::equal(m1.hidden, m2.hidden));
  ModulationOutput p1 = mod(h, torch::Tensor(), longs({0, 1}), LatentMode::kPrior, 1.0);
  EXPECT_GT(max_abs(p1.hidden, m1.hidden), 1e-6);
  EXPECT_GT(max_abs(m1.hidden[0], m2.hidden[1]), 1e-6);  // subjects differ
  Modulation off(ModulationOptions(16, 3).global(false).local(false));
  ModulationOutput z = off(h, torch::Tensor(), longs({0, 1}), LatentMode::kMean, 1.0);
  EXPECT_TRUE(torch::equal(z.hidden, h));
  EXPECT_EQ(z.kl_global.item<double>(), 0.0);
}

// ---------------------------------------------------------------- PhonemeNet
PhonemeNetOptions tiny_net(SubjectMode mode, bool vq = true) {
  PhonemeNetOptions o;
  o.text_encoder = TextEncoderOptions(42).d_model(16).layers(1).heads(2).ffn_dim(32);
  o.vqvae = tiny_vq(false).dropout(0.0);
  o.aligner = tiny_aligner().dropout(0.0);
  o.modulation =
      ModulationOptions(16, 2).latent_dim(4).mlp_hidden(8).chunk(4).local_layers(1).local_heads(2).local_ffn(
          32);
  o.mode(mode).use_vq_prior(vq);
  return o;
}

struct TinyBatch {
  torch::Tensor ids, phone_lengths, durations, frame_lengths, target, subject;
};

TinyBatch tiny_batch() {
  TinyBatch b;
  b.ids = torch::tensor({{3, 5, 7, 9}, {4, 6, 8, 0}}, torch::kLong);
  b.phone_lengths = longs({4, 3});
  b.durations = torch::tensor({{2, 3, 1, 3}, {3, 2, 2, 0}}, torch::kLong);
  b.frame_lengths = longs({9, 7});
  torch::Tensor t = torch::linspace(0, 1, 9).view({1, 9, 1});
  b.target = torch::cat({torch::sin(5 * t), torch::cos(3 * t)}, 0) * torch::randn({1, 1, 30});
  b.target[1].slice(0, 7).zero_();
  b.subject = longs({0, 1});
  return b;
}

TEST(PhonemeNet, ForwardShapesGradientsAndFrozenParts) {
  torch::manual_seed(7);
  PhonemeNet net(tiny_net(SubjectMode::kMulti));
  VqVae stage1(tiny_vq(false).dropout(0.0));
  randomize(*stage1);
  net->load_vqvae(stage1);
  net->train();
  EXPECT_FALSE(net->vqvae->is_training());
  TinyBatch b = tiny_batch();
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(1e-3));
  for (int step = 0; step < 3; ++step) {  // zero-initialised heads: gradients reach everything at step 2
    opt.zero_grad();
    PhonemeNetOutput o = net(b.ids, b.phone_lengths, b.durations, b.frame_lengths, b.target, b.subject);
    EXPECT_EQ(o.deltas_pred.sizes(), (c10::IntArrayRef{2, 9, 30}));
    EXPECT_EQ(o.feat_pred.sizes(), (c10::IntArrayRef{2, 36, 8}));
    EXPECT_EQ(o.feat_gt_q.sizes(), (c10::IntArrayRef{2, 36, 8}));
    PhonemeNetLosses l = phonemenet_loss(o, b.target, b.frame_lengths, net->options);
    EXPECT_EQ(l.named().size(), 6u);
    l.total.backward();
    opt.step();
  }
  for (auto& p : net->named_parameters()) {
    const bool frozen = p.key().rfind("vqvae.", 0) == 0 || p.key().rfind("text_encoder.durPred.", 0) == 0;
    if (frozen) {
      EXPECT_FALSE(p.value().requires_grad()) << p.key();
      EXPECT_FALSE(p.value().grad().defined()) << p.key();
    } else {
      ASSERT_TRUE(p.value().grad().defined()) << p.key();
      EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0.0) << p.key();
    }
  }
}

TEST(PhonemeNet, Stage2FitsAndGenerates) {
  torch::manual_seed(8);
  TinyBatch b = tiny_batch();
  VqVae stage1(
      VqVaeOptions(10).hidden(32).layers(1).heads(4).mlp(64).face_quan_num(4).n_embed(32).dropout(0.0));
  {
    torch::optim::Adam opt(stage1->parameters(), torch::optim::AdamOptions(3e-3));
    for (int step = 0; step < 200; ++step) {
      opt.zero_grad();
      vqvae_loss(stage1(b.target, b.frame_lengths), b.target, b.frame_lengths).total.backward();
      opt.step();
    }
  }
  PhonemeNetOptions o = tiny_net(SubjectMode::kSingle);
  o.vqvae = stage1->options;
  PhonemeNet net(o);
  net->load_vqvae(stage1);
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(2e-3));
  double first = 0, last = 0;
  for (int step = 0; step < 200; ++step) {
    opt.zero_grad();
    PhonemeNetOutput out =
        net(b.ids, b.phone_lengths, b.durations, b.frame_lengths, b.target, torch::Tensor());
    PhonemeNetLosses l = phonemenet_loss(out, b.target, b.frame_lengths, net->options);
    l.total.backward();
    opt.step();
    if (step == 0) first = l.total.item<double>();
    last = l.total.item<double>();
  }
  RecordProperty("stage2_loss_first", std::to_string(first));
  RecordProperty("stage2_loss_last", std::to_string(last));
  EXPECT_LT(last, first / 10) << "first " << first << " last " << last;
  net->eval();
  torch::NoGradGuard g;
  GenerateOutput gen =
      net->generate(b.ids, b.phone_lengths, b.durations, torch::Tensor(), GenerateOptions().samples(2));
  EXPECT_EQ(gen.deltas.sizes(), (c10::IntArrayRef{2, 2, 9, 30}));
  EXPECT_EQ(gen.indices.sizes(), (c10::IntArrayRef{2, 2, 36}));
  EXPECT_TRUE(torch::isfinite(gen.deltas).all().item<bool>());
  EXPECT_EQ(gen.deltas[0][1].slice(0, 7).abs().max().item<float>(), 0.f);
}

TEST(PhonemeNet, RegressionBaselineAndBadInput) {
  torch::manual_seed(9);
  PhonemeNet net(tiny_net(SubjectMode::kSingle, false));
  EXPECT_FALSE(net->vqvae);
  TinyBatch b = tiny_batch();
  PhonemeNetOutput o = net(b.ids, b.phone_lengths, b.durations, b.frame_lengths, b.target, torch::Tensor());
  EXPECT_EQ(o.deltas_pred.sizes(), (c10::IntArrayRef{2, 9, 30}));
  EXPECT_FALSE(o.feat_pred.defined());
  PhonemeNetLosses l = phonemenet_loss(o, b.target, b.frame_lengths, net->options);
  EXPECT_EQ(l.feature.item<double>(), 0.0);
  PhonemeNet vqnet(tiny_net(SubjectMode::kSingle));
  PN_EXPECT_THROW_WITH(vqnet->load_vqvae(VqVae(tiny_vq(false).vertices(11))), c10::Error,
                       "stage-1 model has vertices = 11 but this model expects 10");
  PN_EXPECT_THROW_WITH(vqnet->load_vqvae(VqVae(tiny_vq(false).n_embed(8))), c10::Error, "n_embed = 8");
  PN_EXPECT_THROW_WITH(
      vqnet(b.ids, b.phone_lengths, b.durations, b.frame_lengths, torch::randn({2, 9, 33}), torch::Tensor()),
      c10::Error, "target deltas must be [B, T, 30]");
}

// ---------------------------------------------------------------- Python twin
std::string python() {
  return test::env_or("PHONEMENET_PYTHON", "/usr/bin/python3");
}
std::string source_dir() {
  return test::env_or("PHONEMENET_SOURCE_DIR", test::test_data() + "/../..");
}
int run_python(const std::string& args, const std::string& log) {
  if (!std::filesystem::exists(python())) return -1;
  const int rc = std::system((python() + " " + args + " > " + log + " 2>&1").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : 128;
}
std::string twin() {
  return source_dir() + "/tests/reference/codetalker_twin.py";
}
torch::Tensor find(const SafetensorsFile& f, const std::string& name) {
  const torch::Tensor* t = f.find(name);
  EXPECT_NE(t, nullptr) << name;
  return t ? *t : torch::Tensor();
}

TEST(ModelsTwin, VqVaeAlignerModulationMatchPython) {
  TempDir dir("twin");
  for (bool compat : {true, false}) {
    torch::manual_seed(10);
    VqVae vq(tiny_vq(compat));
    randomize(*vq);
    vq->eval();
    torch::Tensor deltas = torch::randn({1, 9, 30});
    write_safetensors(dir.file("w.safetensors"), named_tensors(*vq));
    write_safetensors(dir.file("in.safetensors"), {{"deltas", deltas}});
    const int rc = run_python(twin() + " vqvae --heads 4 --fqn 4 " + (compat ? "--compat " : "") +
                                  "--weights " + dir.file("w.safetensors") + " --inputs " +
                                  dir.file("in.safetensors") + " --out " + dir.file("out.safetensors"),
                              dir.file("log.txt"));
    if (rc == -1 || rc == 77)
      PN_SKIP_MISSING_DEPENDENCY(python() << " with torch and numpy is not available");
    ASSERT_EQ(rc, 0) << test::read_file(dir.file("log.txt"));
    SafetensorsFile ref = read_safetensors(dir.file("out.safetensors"));
    torch::NoGradGuard g;
    VqVaeOutput o = vq(deltas, torch::Tensor());
    const double ez = max_abs(o.z_e, find(ref, "z_e")), er = max_abs(o.recon, find(ref, "recon"));
    RecordProperty(std::string("vqvae_z_e_err_compat") + (compat ? "1" : "0"), std::to_string(ez));
    RecordProperty(std::string("vqvae_recon_err_compat") + (compat ? "1" : "0"), std::to_string(er));
    EXPECT_LE(ez, 1e-5);
    EXPECT_LE(er, 1e-5);
    EXPECT_TRUE(torch::equal(o.quant.indices, find(ref, "indices")));
  }
  {
    torch::manual_seed(11);
    Aligner al(tiny_aligner());
    randomize(*al);
    al->eval();
    torch::Tensor prev = AlignerImpl::shift_right(torch::randn({1, 13, 30})),
                  memory = torch::randn({1, 13, 16});
    write_safetensors(dir.file("w.safetensors"), named_tensors(*al));
    write_safetensors(dir.file("in.safetensors"), {{"prev", prev}, {"memory", memory}});
    ASSERT_EQ(
        run_python(twin() + " aligner --heads 4 --period 5 --weights " + dir.file("w.safetensors") +
                       " --inputs " + dir.file("in.safetensors") + " --out " + dir.file("out.safetensors"),
                   dir.file("log.txt")),
        0)
        << test::read_file(dir.file("log.txt"));
    torch::NoGradGuard g;
    const double e = max_abs(al(prev, memory, torch::Tensor()),
                             find(read_safetensors(dir.file("out.safetensors")), "feat"));
    RecordProperty("aligner_err", std::to_string(e));
    EXPECT_LE(e, 1e-5);
  }
  {
    torch::manual_seed(12);
    Modulation mod(ModulationOptions(16, 3)
                       .latent_dim(4)
                       .mlp_hidden(8)
                       .chunk(4)
                       .local_layers(1)
                       .local_heads(4)
                       .local_ffn(32));
    randomize(*mod, 0.2);
    mod->eval();
    torch::Tensor h = torch::randn({1, 11, 16}), subject = longs({2});
    write_safetensors(dir.file("w.safetensors"), named_tensors(*mod));
    write_safetensors(dir.file("in.safetensors"), {{"hidden", h}, {"subject", subject}});
    ASSERT_EQ(
        run_python(twin() + " modulation --heads 4 --chunk 4 --weights " + dir.file("w.safetensors") +
                       " --inputs " + dir.file("in.safetensors") + " --out " + dir.file("out.safetensors"),
                   dir.file("log.txt")),
        0)
        << test::read_file(dir.file("log.txt"));
    SafetensorsFile ref = read_safetensors(dir.file("out.safetensors"));
    torch::NoGradGuard g;
    ModulationOutput o = mod(h, torch::Tensor(), subject, LatentMode::kMean, 1.0);
    const double e = max_abs(o.hidden, find(ref, "hidden"));
    RecordProperty("modulation_err", std::to_string(e));
    EXPECT_LE(e, 1e-5);
    EXPECT_NEAR(o.kl_global.item<double>(), find(ref, "kl_global").item<double>(), 1e-4);
    EXPECT_NEAR(o.kl_local.item<double>(), find(ref, "kl_local").item<double>(), 1e-4);
  }
}

TEST(ModelsTwin, FakeCodeTalkerCheckpointConvertsAndMatches) {
  TempDir dir("ct");
  torch::manual_seed(13);
  torch::Tensor deltas = torch::randn({1, 8, 30}) * 0.1;
  write_safetensors(dir.file("in.safetensors"), {{"deltas", deltas}});
  const int rc = run_python(twin() +
                                " make-ckpt --compat --prefix --vertices 10 --hidden 32 --layers 1 --heads 4 "
                                "--mlp 48 --fqn 4 --n-embed 16 --out " +
                                dir.file("model.pth.tar") + " --inputs " + dir.file("in.safetensors") +
                                " --expected " + dir.file("ref.safetensors"),
                            dir.file("log.txt"));
  if (rc == -1 || rc == 77) PN_SKIP_MISSING_DEPENDENCY(python() << " with torch and numpy is not available");
  ASSERT_EQ(rc, 0) << test::read_file(dir.file("log.txt"));
  ASSERT_EQ(run_python(source_dir() + "/scripts/convert_codetalker.py " + dir.file("model.pth.tar") + " " +
                           dir.file("vq.safetensors") + " --heads 4",
                       dir.file("conv.txt")),
            0)
      << test::read_file(dir.file("conv.txt"));
  // The twin writes CodeTalker's real names (`*_transformer.net.N.*`); the converter maps them and
  // prints every size model.vqvae needs, heads as given (they are not in the weights).
  const std::string conv = test::read_file(dir.file("conv.txt"));
  for (const char* want : {"\"layers\": 1", "\"mlp\": 48", "\"heads\": 4", "\"hidden\": 32",
                           "\"vertices\": 10", "\"face_quan_num\": 4", "\"n_embed\": 16",
                           "\"codetalker_compat\": true", "\"renamed_keys\": 22", "    layers: 1"})
    EXPECT_NE(conv.find(want), std::string::npos) << want << "\n" << conv;
  VqVae vq(tiny_vq(true));
  load_named_tensors(*vq, read_safetensors(dir.file("vq.safetensors")).tensors, "vq.safetensors");
  vq->eval();
  SafetensorsFile ref = read_safetensors(dir.file("ref.safetensors"));
  torch::NoGradGuard g;
  VqVaeOutput o = vq(deltas, torch::Tensor());
  EXPECT_TRUE(torch::equal(o.quant.indices, find(ref, "indices")));
  const double e = max_abs(o.recon, find(ref, "recon"));
  RecordProperty("codetalker_ckpt_recon_err", std::to_string(e));
  EXPECT_LE(e, 1e-5);
  // Another vertex count or code layout: one error listing the mis-shaped keys.
  VqVae other(tiny_vq(true).vertices(11));
  PN_EXPECT_THROW_WITH(
      load_named_tensors(*other, read_safetensors(dir.file("vq.safetensors")).tensors, "vq.safetensors"),
      DataError, "encoder.vertice_mapping.0.weight: file [32, 30] vs module [32, 33]");

  // A state dict without transformer blocks: the converter says which size it cannot infer.
  ASSERT_EQ(run_python(twin() +
                           " make-ckpt --compat --vertices 10 --hidden 32 --layers 0 --heads 4 --mlp 48 "
                           "--fqn 4 --n-embed 16 --out " +
                           dir.file("flat.pth.tar") + " --inputs " + dir.file("in.safetensors") +
                           " --expected " + dir.file("flat_ref.safetensors"),
                       dir.file("log0.txt")),
            0)
      << test::read_file(dir.file("log0.txt"));
  EXPECT_EQ(run_python(source_dir() + "/scripts/convert_codetalker.py " + dir.file("flat.pth.tar") + " " +
                           dir.file("flat.safetensors"),
                       dir.file("conv0.txt")),
            1);
  EXPECT_NE(test::read_file(dir.file("conv0.txt")).find("cannot infer model.vqvae.layers"), std::string::npos)
      << test::read_file(dir.file("conv0.txt"));
  EXPECT_FALSE(std::filesystem::exists(dir.file("flat.safetensors")));
}

// CodeTalker's VOCASET stage-1 sizes (5,023 FLAME vertices, hidden 1024, 6 layers of 8 heads and MLP
// 1536, 16 codes of 64 from 256): the converted twin checkpoint gives the twin's codes and reconstruction.
TEST(ModelsTwin, VocasetSizedCodeTalkerCheckpointConvertsAndMatches) {
  TempDir dir("ct_voca");
  torch::manual_seed(17);
  const torch::Tensor deltas = torch::randn({1, 4, 3 * 5023}) * 0.01;
  write_safetensors(dir.file("in.safetensors"), {{"deltas", deltas}});
  const int rc =
      run_python(twin() +
                     " make-ckpt --compat --vertices 5023 --hidden 1024 --layers 6 --heads 8 --mlp 1536 "
                     "--fqn 16 --n-embed 256 --out " +
                     dir.file("model.pth.tar") + " --inputs " + dir.file("in.safetensors") + " --expected " +
                     dir.file("ref.safetensors"),
                 dir.file("log.txt"));
  if (rc == -1 || rc == 77) PN_SKIP_MISSING_DEPENDENCY(python() << " with torch and numpy is not available");
  ASSERT_EQ(rc, 0) << test::read_file(dir.file("log.txt"));
  ASSERT_EQ(run_python(source_dir() + "/scripts/convert_codetalker.py " + dir.file("model.pth.tar") + " " +
                           dir.file("vq.safetensors"),
                       dir.file("conv.txt")),
            0)
      << test::read_file(dir.file("conv.txt"));
  std::filesystem::remove(dir.file("model.pth.tar"));
  const std::string conv = test::read_file(dir.file("conv.txt"));
  for (const char* want : {"\"vertices\": 5023", "\"hidden\": 1024", "\"layers\": 6", "\"heads\": 8",
                           "\"mlp\": 1536", "\"face_quan_num\": 16", "\"code_dim\": 64", "\"n_embed\": 256"})
    EXPECT_NE(conv.find(want), std::string::npos) << want << "\n" << conv;
  VqVae vq(VqVaeOptions(5023)
               .hidden(1024)
               .layers(6)
               .heads(8)
               .mlp(1536)
               .face_quan_num(16)
               .n_embed(256)
               .codetalker_compat(true));
  load_named_tensors(*vq, read_safetensors(dir.file("vq.safetensors")).tensors, "vq.safetensors");
  vq->eval();
  const SafetensorsFile ref = read_safetensors(dir.file("ref.safetensors"));
  torch::NoGradGuard g;
  const VqVaeOutput o = vq(deltas, torch::Tensor());
  EXPECT_TRUE(torch::equal(o.quant.indices, find(ref, "indices")));
  const double e = max_abs(o.recon, find(ref, "recon"));
  RecordProperty("codetalker_vocaset_recon_err", std::to_string(e));
  EXPECT_LE(e, 1e-4);
}

}  // namespace models_test
}  // namespace phonemenet
