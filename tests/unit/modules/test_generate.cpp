// Inference modes of PhonemeNet::generate: `exact` (fused input embedding, trunk-only prefix
// re-decode, precomputed diagonal cross-attention, batched samples) equals the straightforward
// `reference` loop up to float rounding; `fast` (Jacobi sweeps) is exact where it must be and
// converges to its fixed point. Plus the building blocks each against its plain counterpart.
#include <gtest/gtest.h>
#include <torch/nn/module.h>
#include <torch/types.h>

#include <string>
#include <vector>

#include "phonemenet/modules/functional.h"
#include "phonemenet/modules/phonemenet.h"
#include "phonemenet/modules/transformer.h"
#include "tests/unit/modules/tensor_checks.h"

namespace phonemenet {
namespace generate_test {

using test::longs;
using test::max_abs;

// Random weights large enough that the aligner's zero-initialised head produces varied codes and
// the fed-back motion matters.
void randomize(torch::nn::Module& m, double scale) {
  torch::NoGradGuard g;
  for (auto& p : m.parameters()) p.add_(torch::randn_like(p) * scale);
}

PhonemeNetOptions small_net(SubjectMode mode, bool vq = true) {
  PhonemeNetOptions o;
  o.text_encoder = TextEncoderOptions(42).d_model(16).layers(1).heads(2).ffn_dim(32);
  o.vqvae = VqVaeOptions(10).hidden(32).layers(2).heads(4).mlp(48).face_quan_num(4).n_embed(16).dropout(0.0);
  o.aligner = AlignerOptions().d_model(32).layers(2).heads(4).ffn(64).period(5).max_frames(200).dropout(0.0);
  o.modulation =
      ModulationOptions(16, 2).latent_dim(4).mlp_hidden(8).chunk(4).local_layers(1).local_heads(2).local_ffn(
          32);
  o.mode(mode).use_vq_prior(vq);
  return o;
}

PhonemeNet make_net(SubjectMode mode, bool vq = true, int64_t band = 0) {
  torch::manual_seed(21);
  PhonemeNetOptions options = small_net(mode, vq);
  options.aligner.band(band);
  PhonemeNet net(options);
  if (vq) {
    VqVae stage1(net->options.vqvae);
    randomize(*stage1, 0.3);
    {
      torch::NoGradGuard g;  // codes far enough apart that float rounding cannot flip a choice
      stage1->quantize_->embedding->weight.normal_(0.0, 1.0);
    }
    net->load_vqvae(stage1);
  }
  randomize(*net->aligner, 0.2);
  randomize(*net->text_encoder, 0.1);
  if (net->modulation) randomize(*net->modulation, 0.2);
  net->eval();
  return net;
}

struct Batch {
  torch::Tensor ids, phone_lengths, durations, subject;
};

// Two items, 23 and 17 frames (the second padded).
Batch batch() {
  Batch b;
  b.ids = torch::tensor({{3, 5, 7, 9, 11}, {4, 6, 8, 0, 0}}, torch::kLong);
  b.phone_lengths = longs({5, 3});
  b.durations = torch::tensor({{4, 6, 3, 5, 5}, {7, 4, 6, 0, 0}}, torch::kLong);
  b.subject = longs({0, 1});
  return b;
}

GenerateOutput run(PhonemeNet& net, const Batch& b, GenerateOptions g) {
  torch::manual_seed(5);
  torch::NoGradGuard no_grad;
  return net->generate(b.ids, b.phone_lengths, b.durations, b.subject, g);
}

TEST(Generate, ExactEqualsReferenceLoop) {
  for (SubjectMode mode : {SubjectMode::kSingle, SubjectMode::kMulti}) {
    SCOPED_TRACE(subject_mode_name(mode));
    PhonemeNet net = make_net(mode);
    const Batch b = batch();
    const GenerateOptions g = GenerateOptions().samples(2).latent(LatentMode::kPosterior);
    GenerateOutput ref = run(net, b, GenerateOptions(g).mode(GenerateMode::kReference));
    GenerateOutput exact = run(net, b, GenerateOptions(g).mode(GenerateMode::kExact));
    ASSERT_EQ(exact.deltas.sizes(), (c10::IntArrayRef{2, 2, 23, 30}));
    ASSERT_EQ(exact.indices.sizes(), ref.indices.sizes());
    const double scale = ref.deltas.abs().max().item<double>();
    ASSERT_GT(scale, 1e-3);
    const double err = max_abs(exact.deltas, ref.deltas);
    RecordProperty("exact_vs_reference_max_abs_" + subject_mode_name(mode), std::to_string(err));
    EXPECT_LE(err, 1e-5 * scale) << "scale " << scale;
    EXPECT_TRUE(torch::equal(exact.indices, ref.indices));
    EXPECT_TRUE(torch::equal(exact.frame_mask, ref.frame_mask));
    EXPECT_EQ(exact.deltas[0][1].slice(0, 17).abs().max().item<float>(), 0.f);  // padded frames
    // The test can see the feedback: codes vary over time, and a loop that fed zero motion back
    // (one Jacobi sweep) gives other codes.
    EXPECT_GT(std::get<0>(at::_unique(ref.indices[0][0])).numel(), 3);
    GenerateOutput no_feedback = run(net, b, GenerateOptions(g).mode(GenerateMode::kFast).fast_sweeps(1));
    EXPECT_FALSE(torch::equal(no_feedback.indices, ref.indices));
    if (mode == SubjectMode::kMulti) {  // stochastic latent: the two samples differ, in both loops alike
      EXPECT_GT(max_abs(ref.deltas[0], ref.deltas[1]), 1e-4);
    } else {
      EXPECT_EQ(max_abs(exact.deltas[0], exact.deltas[1]), 0.0);
    }
  }
}

// With model.vqvae.causal the frames the generation loop has made are final: decoding the codes made
// so far gives the first frames of the finished utterance exactly, so they can be streamed out as
// they come. The paper's decoder changes earlier frames when later codes arrive.
TEST(Generate, CausalDecoderMakesEveryGeneratedPrefixFinal) {
  for (bool causal : {true, false}) {
    SCOPED_TRACE(causal ? "causal" : "paper");
    torch::manual_seed(21);
    PhonemeNetOptions o = small_net(SubjectMode::kSingle);
    o.vqvae.causal(causal).lookback(4);
    PhonemeNet net(o);
    VqVae stage1(o.vqvae);
    randomize(*stage1, 0.3);
    {
      torch::NoGradGuard g;
      stage1->quantize_->embedding->weight.normal_(0.0, 1.0);
    }
    net->load_vqvae(stage1);
    randomize(*net->aligner, 0.2);
    randomize(*net->text_encoder, 0.1);
    net->eval();
    Batch b = batch();
    b.ids = b.ids.slice(0, 0, 1);
    b.phone_lengths = b.phone_lengths.slice(0, 0, 1);
    b.durations = b.durations.slice(0, 0, 1);
    b.subject = b.subject.slice(0, 0, 1);
    const GenerateOutput out = run(net, b, GenerateOptions().mode(GenerateMode::kExact));
    const torch::Tensor indices = out.indices[0];  // [1, T·F]
    const int64_t F = o.vqvae.face_quan_num(), T = out.deltas.size(2);
    double worst = 0;
    torch::NoGradGuard g;
    for (int64_t t = 1; t < T; t += 3) {
      const torch::Tensor prefix = net->vqvae->decode_indices(indices.slice(1, 0, t * F), torch::Tensor());
      worst = std::max(worst, max_abs(prefix[0], out.deltas[0][0].slice(0, 0, t)));
    }
    const double scale = out.deltas.abs().max().item<double>();
    ASSERT_GT(scale, 1e-3);
    RecordProperty(causal ? "causal_prefix_gap" : "paper_prefix_gap", std::to_string(worst / scale));
    if (causal)
      EXPECT_LE(worst, 1e-5 * scale) << "scale " << scale;  // float rounding only
    else
      EXPECT_GT(worst, 1e-2 * scale) << "scale " << scale;
    // on_frame hands each frame out as the loop makes it: the causal decoder's are the final frames.
    std::vector<torch::Tensor> streamed;
    const GenerateOptions live =
        GenerateOptions().mode(GenerateMode::kExact).on_frame([&](int64_t t, const torch::Tensor& d) {
          EXPECT_EQ(t, static_cast<int64_t>(streamed.size()));
          streamed.push_back(d.clone());
        });
    if (!causal) {
      EXPECT_THROW(run(net, b, live), c10::Error);
      continue;
    }
    const GenerateOutput again = run(net, b, live);
    ASSERT_EQ(static_cast<int64_t>(streamed.size()), T);
    EXPECT_LE(max_abs(torch::stack(streamed, 1)[0], again.deltas[0][0]), 1e-5 * scale);
  }
}

TEST(Generate, ExactEqualsReferenceWithoutVqPrior) {
  PhonemeNet net = make_net(SubjectMode::kSingle, false);
  {
    torch::NoGradGuard g;  // the regression head feeds V·3 deltas back: keep them bounded
    net->aligner->feat_map->weight.normal_(0.0, 0.05);
  }
  const Batch b = batch();
  GenerateOutput ref = run(net, b, GenerateOptions().mode(GenerateMode::kReference));
  GenerateOutput exact = run(net, b, GenerateOptions().mode(GenerateMode::kExact));
  EXPECT_FALSE(exact.indices.defined());
  const double scale = ref.deltas.abs().max().item<double>();
  ASSERT_GT(scale, 1e-3);
  EXPECT_LE(max_abs(exact.deltas, ref.deltas), 1e-5 * scale);
}

TEST(Generate, FastSweepsFollowTheirDefinition) {
  PhonemeNet net = make_net(SubjectMode::kSingle);
  Batch one;
  one.ids = torch::tensor({{3}}, torch::kLong);
  one.phone_lengths = longs({1});
  one.durations = torch::tensor({{1}}, torch::kLong);
  one.subject = longs({0});
  GenerateOutput exact1 = run(net, one, GenerateOptions());
  GenerateOutput fast1 =
      run(net, one, GenerateOptions().mode(GenerateMode::kFast).fast_sweeps(1).fast_chunk(0));
  EXPECT_LE(max_abs(fast1.deltas, exact1.deltas), 1e-5 * exact1.deltas.abs().max().item<double>());

  // One chunk of all frames: sweep 1 runs the aligner on zero motion, sweep 2 on the right-shifted
  // full decode of sweep 1's codes; built here from the plain modules.
  const Batch b = batch();
  torch::NoGradGuard no_grad;
  const torch::Tensor lengths = b.durations.sum(1);
  ModulationOutput cond =
      net->condition(b.ids, b.phone_lengths, b.durations, lengths, b.subject, LatentMode::kMean, 1.0);
  const int64_t frames = cond.hidden.size(1);
  auto codes_of = [&](const torch::Tensor& prev) {
    torch::Tensor feat = net->aligner(prev, cond.hidden, lengths);
    return net->vqvae->quantize(feat.reshape({2, frames * 4, 8}), lengths);
  };
  QuantizerOutput q1 = codes_of(torch::zeros({2, frames, 30}));
  QuantizerOutput q2 = codes_of(AlignerImpl::shift_right(net->vqvae->decode(q1.z_q, lengths)));
  torch::Tensor valid = lengths_to_mask(lengths, frames).repeat_interleave(4, 1);
  const GenerateOptions whole = GenerateOptions().mode(GenerateMode::kFast).fast_chunk(0);
  GenerateOutput s1 = run(net, b, GenerateOptions(whole).fast_sweeps(1));
  GenerateOutput s2 = run(net, b, GenerateOptions(whole).fast_sweeps(2));
  EXPECT_TRUE(torch::equal(s1.indices[0].masked_select(valid), q1.indices.masked_select(valid)));
  EXPECT_TRUE(torch::equal(s2.indices[0].masked_select(valid), q2.indices.masked_select(valid)));
  EXPECT_FALSE(torch::equal(q1.indices, q2.indices));  // the feedback changed something
  torch::Tensor deltas2 = net->vqvae->decode(q2.z_q, lengths);
  EXPECT_LE(max_abs(s2.deltas[0], deltas2), 1e-5 * deltas2.abs().max().item<double>());

  // Each item of a padded batch gets its own sequence's result (several chunks).
  Batch second;
  second.ids = b.ids.slice(0, 1, 2).slice(1, 0, 3);
  second.phone_lengths = longs({3});
  second.durations = b.durations.slice(0, 1, 2).slice(1, 0, 3);
  second.subject = longs({1});
  const GenerateOptions chunks = GenerateOptions().mode(GenerateMode::kFast).fast_chunk(5).fast_sweeps(2);
  GenerateOutput s3 = run(net, b, chunks);
  GenerateOutput alone = run(net, second, chunks);
  EXPECT_TRUE(torch::equal(alone.indices[0][0], s3.indices[0][1].slice(0, 0, 17 * 4)));
  EXPECT_THROW(run(net, b, GenerateOptions().mode(GenerateMode::kFast).fast_sweeps(0)), c10::Error);
  EXPECT_THROW(run(net, b, GenerateOptions().mode(GenerateMode::kFast).fast_chunk(-1)), c10::Error);
}

TEST(Generate, FastWithOneFrameChunksIsExact) {
  PhonemeNet net = make_net(SubjectMode::kMulti);
  const Batch b = batch();
  GenerateOutput exact = run(net, b, GenerateOptions().samples(2));
  for (int64_t sweeps : {1, 3}) {
    GenerateOutput fast =
        run(net, b, GenerateOptions().samples(2).mode(GenerateMode::kFast).fast_chunk(1).fast_sweeps(sweeps));
    EXPECT_TRUE(torch::equal(fast.indices, exact.indices)) << "sweeps " << sweeps;
    EXPECT_LE(max_abs(fast.deltas, exact.deltas), 1e-5 * exact.deltas.abs().max().item<double>());
  }
}

TEST(Generate, BuildingBlocksEqualTheirPlainForms) {
  PhonemeNet net = make_net(SubjectMode::kSingle);
  torch::NoGradGuard no_grad;
  torch::manual_seed(3);
  // Decoder trunk: trunk_at(t) = trunk().select(t) and forward = head(trunk).
  torch::Tensor codes = torch::randn({2, 9 * 4, 8});
  torch::Tensor lengths = longs({9, 6});
  torch::Tensor trunk = net->vqvae->decode_trunk(codes, lengths);
  for (int64_t t : {0, 4, 5, 8}) {
    torch::Tensor at = net->vqvae->decode_trunk_at(codes, lengths, t);
    EXPECT_LE(max_abs(at, trunk.select(1, t)), 1e-5) << "t = " << t;
  }
  torch::Tensor full = net->vqvae->decode(codes, lengths);
  torch::Tensor head =
      net->vqvae->decoder->vertice_map_reverse(trunk) * lengths_to_mask(lengths, 9).unsqueeze(2);
  EXPECT_LE(max_abs(full, head), 1e-5);
  EXPECT_THROW(net->vqvae->decode_trunk_at(codes, lengths, 9), c10::Error);

  // Fused input embedding = vertice_map ∘ vertice_map_reverse, recomputed after a weight change.
  torch::Tensor h = torch::randn({3, 32});
  auto fused = net->fused_input_embedding();
  torch::Tensor direct = net->aligner->vertice_map(net->vqvae->decoder->vertice_map_reverse(h));
  EXPECT_LE(max_abs(torch::addmm(fused.second, h, fused.first.t()), direct), 1e-5);
  net->vqvae->decoder->vertice_map_reverse->weight.mul_(2.0);
  auto refused = net->fused_input_embedding();
  direct = net->aligner->vertice_map(net->vqvae->decoder->vertice_map_reverse(h));
  EXPECT_LE(max_abs(torch::addmm(refused.second, h, refused.first.t()), direct), 1e-5);

  // Aligner: step_embedded / forward_embedded over a diagonal cache = step / forward.
  Aligner& al = net->aligner;
  const int64_t frames = 12;
  torch::Tensor motion = torch::randn({2, frames, 30}), memory = torch::randn({2, frames, 16});
  torch::Tensor flen = longs({12, 7});
  torch::Tensor prev = AlignerImpl::shift_right(motion);
  torch::Tensor teacher = al(prev, memory, flen);
  AlignerCache plain = al->start(memory, flen), diag = al->start_diagonal(memory, flen);
  for (int64_t t = 0; t < frames; ++t) {
    torch::Tensor a = al->step(prev.select(1, t), plain);
    torch::Tensor c = al->step_embedded(al->vertice_map(prev.select(1, t)), diag);
    EXPECT_LE(max_abs(a, c), 1e-5) << "t = " << t;
  }
  EXPECT_THROW(al->step_embedded(torch::zeros({2, 32}), diag), c10::Error);
  torch::Tensor tf = al->forward_embedded(al->vertice_map(prev), diag);
  torch::Tensor valid = lengths_to_mask(flen, frames).unsqueeze(2);
  EXPECT_LE(max_abs(tf * valid, teacher * valid), 1e-5);
}

// model.aligner.band: every path of the banded aligner (teacher-forced forward in training and eval,
// the plain KV-cache step, the start_diagonal cache one frame or a chunk at a time, forward_embedded)
// gives the same frames, frame t really sees the phone features of frames t − b .. t + b and no
// farther, and generation's exact loop still equals the reference loop.
TEST(Generate, BandedAlignerPathsAgreeAndLookAhead) {
  const int64_t band = 2, frames = 12;
  PhonemeNet net = make_net(SubjectMode::kSingle, true, band);
  Aligner& al = net->aligner;
  torch::NoGradGuard no_grad;
  torch::manual_seed(4);
  torch::Tensor motion = torch::randn({2, frames, 30}), memory = torch::randn({2, frames, 16});
  torch::Tensor flen = longs({12, 7});
  torch::Tensor prev = AlignerImpl::shift_right(motion);
  torch::Tensor valid = lengths_to_mask(flen, frames).unsqueeze(2);
  torch::Tensor teacher = al(prev, memory, flen) * valid;
  AlignerCache plain = al->start(memory, flen), diag = al->start_diagonal(memory, flen),
               chunked = al->start_diagonal(memory, flen);
  std::vector<torch::Tensor> steps, diag_steps;
  for (int64_t t = 0; t < frames; ++t) {
    steps.push_back(al->step(prev.select(1, t), plain));
    diag_steps.push_back(al->step_embedded(al->vertice_map(prev.select(1, t)), diag));
  }
  const torch::Tensor emb = al->vertice_map(prev);
  torch::Tensor chunks = torch::cat({al->step_embedded_chunk(emb.narrow(1, 0, 5), chunked),
                                     al->step_embedded_chunk(emb.narrow(1, 5, 7), chunked)},
                                    1);
  const double scale = teacher.abs().max().item<double>();
  ASSERT_GT(scale, 1e-3);
  EXPECT_LE(max_abs(torch::stack(steps, 1) * valid, teacher), 1e-5 * scale);
  EXPECT_LE(max_abs(torch::stack(diag_steps, 1) * valid, teacher), 1e-5 * scale);
  EXPECT_LE(max_abs(chunks * valid, teacher), 1e-5 * scale);
  EXPECT_LE(max_abs(al->forward_embedded(emb, diag) * valid, teacher), 1e-5 * scale);
  al->train();  // training's path (the generic masked attention; dropout is 0 here)
  EXPECT_LE(max_abs(al(prev, memory, flen) * valid, teacher), 1e-5 * scale);
  al->eval();

  // Frame 4 sees memory frame 6 (4 + band) but not frame 7.
  for (int64_t j : {6, 7}) {
    torch::Tensor moved = memory.clone();
    moved.select(1, j).add_(1.0);
    torch::Tensor out = al(prev, moved, flen) * valid;
    const double at4 = max_abs(out.select(1, 4), teacher.select(1, 4));
    if (j == 6) {
      EXPECT_GT(at4, 1e-4);
    } else {
      EXPECT_EQ(at4, 0.0);
    }
  }
  // Band 0 (the paper's diagonal): frame 4 does not see memory frame 5.
  PhonemeNet diagonal = make_net(SubjectMode::kSingle, true, 0);
  torch::Tensor moved = memory.clone();
  moved.select(1, 5).add_(1.0);
  EXPECT_EQ(max_abs(diagonal->aligner(prev, moved, flen).select(1, 4),
                    diagonal->aligner(prev, memory, flen).select(1, 4)),
            0.0);

  const Batch b = batch();
  const GenerateOptions g = GenerateOptions().samples(1);
  GenerateOutput ref = run(net, b, GenerateOptions(g).mode(GenerateMode::kReference));
  GenerateOutput exact = run(net, b, GenerateOptions(g).mode(GenerateMode::kExact));
  EXPECT_LE(max_abs(exact.deltas, ref.deltas), 1e-5 * ref.deltas.abs().max().item<double>());
  EXPECT_TRUE(torch::equal(exact.indices, ref.indices));
}

// prefix_feedback (what training with `feedback: prefix` feeds) is exactly what the reference loop
// feeds back: frame t of the decode of the prefix 0..t alone, zero past each length.
TEST(Generate, PrefixFeedbackIsWhatTheReferenceLoopFeedsBack) {
  PhonemeNet net = make_net(SubjectMode::kSingle);
  torch::NoGradGuard no_grad;
  torch::manual_seed(4);
  // 70 frames: three groups of prefixes (0..31, 32..63, 64..69); the second item ends one frame
  // into its second group.
  const int64_t frames = 70;
  torch::Tensor codes = torch::randn({2, frames * 4, 8});
  torch::Tensor lengths = longs({frames, 33});
  torch::Tensor fed = net->prefix_feedback(codes, lengths);
  ASSERT_EQ(fed.sizes(), (std::vector<int64_t>{2, frames, 30}));
  for (int64_t b = 0; b < 2; ++b) {
    const int64_t n = lengths[b].item<int64_t>();
    for (int64_t t = 0; t < frames; ++t) {
      torch::Tensor expected = torch::zeros({30});
      if (t < n)
        expected = net->vqvae->decode(codes[b].narrow(0, 0, (t + 1) * 4).unsqueeze(0), longs({t + 1}))[0][t];
      const double scale = 1.0 + expected.abs().max().item<double>();  // float rounding, other batching
      EXPECT_LE(max_abs(fed[b][t], expected), 5e-6 * scale) << "item " << b << " frame " << t;
    }
  }
  // Not the full decode: the decoder is not causal (so training on the truth differs from inference).
  torch::Tensor full = net->vqvae->decode(codes, lengths);
  EXPECT_GT(max_abs(fed[0].narrow(0, 0, 3), full[0].narrow(0, 0, 3)), 1e-3);
  EXPECT_THROW(net->prefix_feedback(codes.narrow(1, 0, 7), longs({1, 1})), c10::Error);
}

// target_codes reuses the last result only for the very same, unchanged tensors: an in-place change
// of the target, another target and changed stage-1 weights are each computed afresh.
TEST(Generate, TargetCodesReuseOnlyTheSameUnchangedTensors) {
  PhonemeNet net = make_net(SubjectMode::kSingle);
  torch::NoGradGuard no_grad;
  torch::manual_seed(9);
  const torch::Tensor lengths = longs({9, 6});
  torch::Tensor target = torch::randn({2, 9, 30});
  auto direct = [&](const torch::Tensor& t) {
    return net->vqvae->quantize(net->vqvae->encode(t, lengths), lengths).z_q;
  };
  const torch::Tensor first = net->target_codes(target, lengths);
  EXPECT_TRUE(torch::equal(first, direct(target)));
  EXPECT_TRUE(net->target_codes(target, lengths).is_same(first));  // reused
  target.mul_(-3.0);                                               // in place: the version changes
  EXPECT_TRUE(torch::equal(net->target_codes(target, lengths), direct(target)));
  EXPECT_FALSE(torch::equal(net->target_codes(target, lengths), first));
  const torch::Tensor other = torch::randn({2, 9, 30});
  EXPECT_TRUE(torch::equal(net->target_codes(other, lengths), direct(other)));
  net->vqvae->encoder->mapping->weight.mul_(2.0);  // stage-1 weights changed (load_vqvae copies in place)
  EXPECT_TRUE(torch::equal(net->target_codes(other, lengths), direct(other)));
}

// forward_aligned (the aligner's training path: cross-attention without the query/key work) equals
// forward with the alignment mask in training, dropout on and a padded batch: the same outputs, the
// same gradients to the inputs and to every parameter (the cross-attention's query/key rows get
// exactly zero in both), from the same random stream.
TEST(Generate, ForwardAlignedEqualsTheMaskedForwardInTraining) {
  torch::manual_seed(5);
  TransformerDecoderLayer layer(16, 4, 32, 0.3);
  layer->train();
  const int64_t frames = 7;
  const torch::Tensor x0 = torch::randn({2, frames, 16}), m0 = torch::randn({2, frames, 16});
  const torch::Tensor padding = ~lengths_to_mask(longs({7, 4}), frames);
  const torch::Tensor bias = biased_causal_mask(4, frames, 3);
  const torch::Tensor weight = torch::randn({2, frames, 16});
  struct Result {
    torch::Tensor out, dx, dm;
    std::vector<torch::Tensor> grads;
  };
  auto run = [&](bool aligned) {
    Result r;
    torch::Tensor x = x0.clone().requires_grad_(true), m = m0.clone().requires_grad_(true);
    layer->zero_grad();
    torch::manual_seed(99);  // the dropout masks
    r.out = aligned ? layer->forward_aligned(x, m, bias, padding, padding)
                    : layer->forward(x, m, bias, alignment_mask(frames, frames), padding, padding);
    (r.out * weight).sum().backward();
    r.dx = x.grad();
    r.dm = m.grad();
    for (const auto& p : layer->parameters()) r.grads.push_back(p.grad().clone());
    return r;
  };
  const Result masked = run(false), aligned = run(true);
  EXPECT_LE(max_abs(aligned.out, masked.out), 1e-6);
  EXPECT_LE(max_abs(aligned.dx, masked.dx), 1e-5);
  EXPECT_LE(max_abs(aligned.dm, masked.dm), 1e-5);
  ASSERT_EQ(aligned.grads.size(), masked.grads.size());
  for (size_t i = 0; i < masked.grads.size(); ++i)
    EXPECT_LE(max_abs(aligned.grads[i], masked.grads[i]), 1e-5) << i;
  const torch::Tensor qk = layer->multihead_attn->in_proj_weight.grad().narrow(0, 0, 32);
  EXPECT_EQ(qk.abs().max().item<double>(), 0.0);
  // Dropout was on: another seed changes the output.
  torch::manual_seed(100);
  torch::Tensor other = layer->forward_aligned(x0, m0, bias, padding, padding);
  EXPECT_GT(max_abs(other, aligned.out), 1e-3);
  EXPECT_THROW(layer->forward_aligned(x0, m0.narrow(1, 0, 6), bias, padding, padding), c10::Error);
}

}  // namespace generate_test
}  // namespace phonemenet
