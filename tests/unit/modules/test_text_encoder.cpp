// Text encoder (FastSpeech 2, SpeechBrain layout), duration predictor, duration adapter,
// weight loading, the SpeechBrain converter, the model.text_encoder/adapter config keys,
// and parity with the Python twin (tests/reference/fastspeech2_twin.py).
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <set>

#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/experiment.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/duration_adapter.h"
#include "phonemenet/modules/text_encoder.h"
#include "phonemenet/modules/weights.h"
#include "tests/support.h"

namespace phonemenet {
namespace text_encoder_test {

using test::TempDir;

// A small encoder that runs in milliseconds (same layout, smaller sizes).
TextEncoderOptions small_options() {
  return TextEncoderOptions(42).d_model(16).layers(2).heads(2).ffn_dim(32).ffn_kernels({9, 1});
}

torch::Tensor lengths_of(std::vector<int64_t> v) {
  return torch::tensor(v, torch::kLong);
}

// Adapter output for one-hot phone embeddings = the [T, S] weight matrix.
torch::Tensor weights_matrix(AdapterMode mode, const std::vector<int64_t>& d) {
  DurationAdapter adapter(DurationAdapterOptions().mode(mode));
  const auto s = static_cast<int64_t>(d.size());
  return adapter(torch::eye(s), torch::tensor(d, torch::kLong));
}

void expect_rows(const torch::Tensor& got, const std::vector<std::vector<float>>& want) {
  ASSERT_EQ(got.size(0), static_cast<int64_t>(want.size())) << got;
  for (size_t t = 0; t < want.size(); ++t)
    for (size_t s = 0; s < want[t].size(); ++s)
      EXPECT_NEAR(got[t][s].item<float>(), want[t][s], 1e-6) << "frame " << t << " phone " << s << "\n"
                                                             << got;
}

// ---------------------------------------------------------------- duration adapter
// d = [2, 0, 3], phones a, b, c (b has no window):
//   frames  | 0 | 1 | 2 | 3 | 4 |
//   window  | a   a | c   c   c |
TEST(DurationAdapter, InterpolateStartKeyframesSkipsZeroLengthAndHoldsLast) {
  expect_rows(weights_matrix(AdapterMode::kInterpolate, {2, 0, 3}),
              {{1, 0, 0}, {0.5, 0, 0.5}, {0, 0, 1}, {0, 0, 1}, {0, 0, 1}});
  // d = [3, 1, 2]: α = 0, 1/3, 2/3 in a's window; b's single frame is b itself; c holds.
  expect_rows(weights_matrix(AdapterMode::kInterpolate, {3, 1, 2}),
              {{1, 0, 0}, {2.f / 3, 1.f / 3, 0}, {1.f / 3, 2.f / 3, 0}, {0, 1, 0}, {0, 0, 1}, {0, 0, 1}});
  // Leading and trailing zero-length phones: exactly as if deleted.
  expect_rows(weights_matrix(AdapterMode::kInterpolate, {0, 2, 2, 0}),
              {{0, 1, 0, 0}, {0, 0.5, 0.5, 0}, {0, 0, 1, 0}, {0, 0, 1, 0}});
}

TEST(DurationAdapter, InterpolateCenterKeyframesAtWindowCentres) {
  // centres: a at 0.5, c at 3 → t=0 holds a, t=1 α=0.2, t=2 α=0.6, t≥3 holds c.
  expect_rows(weights_matrix(AdapterMode::kInterpolateCenter, {2, 0, 3}),
              {{1, 0, 0}, {0.8f, 0, 0.2f}, {0.4f, 0, 0.6f}, {0, 0, 1}, {0, 0, 1}});
  // d = [0, 2, 2, 0]: centres 0.5, 2.5 → b, .75b+.25c, .25b+.75c, c.
  expect_rows(weights_matrix(AdapterMode::kInterpolateCenter, {0, 2, 2, 0}),
              {{0, 1, 0, 0}, {0, 0.75f, 0.25f, 0}, {0, 0.25f, 0.75f, 0}, {0, 0, 1, 0}});
}

TEST(DurationAdapter, RepeatIsTheLengthRegulator) {
  expect_rows(weights_matrix(AdapterMode::kRepeat, {2, 0, 3}),
              {{1, 0, 0}, {1, 0, 0}, {0, 0, 1}, {0, 0, 1}, {0, 0, 1}});
}

TEST(DurationAdapter, DegenerateSequences) {
  for (AdapterMode mode :
       {AdapterMode::kInterpolate, AdapterMode::kInterpolateCenter, AdapterMode::kRepeat}) {
    expect_rows(weights_matrix(mode, {4}), {{1}, {1}, {1}, {1}});
    EXPECT_EQ(weights_matrix(mode, {0, 0}).sizes(), (std::vector<int64_t>{0, 2}));
  }
}

TEST(DurationAdapter, GradientsReachTheEmbeddingsButNotSkippedPhones) {
  torch::Tensor h = torch::randn({3, 4}, torch::requires_grad());
  DurationAdapter adapter;
  adapter(h, torch::tensor({2, 0, 3}, torch::kLong)).sum().backward();
  // column sums of the interpolate weights: a = 1 + 0.5, b = 0, c = 0.5 + 3
  EXPECT_TRUE(torch::allclose(h.grad().select(1, 0), torch::tensor({1.5f, 0.f, 3.5f})));
  EXPECT_TRUE(torch::allclose(h.grad(), h.grad().select(1, 0).unsqueeze(1).expand({3, 4})));
}

TEST(DurationAdapter, BatchedMatchesSingleAndPadsWithZeros) {
  torch::manual_seed(1);
  for (AdapterMode mode :
       {AdapterMode::kInterpolate, AdapterMode::kInterpolateCenter, AdapterMode::kRepeat}) {
    DurationAdapter adapter(DurationAdapterOptions().mode(mode));
    torch::Tensor h = torch::randn({2, 4, 3});
    torch::Tensor d = torch::tensor({3, 0, 2, 1, 1, 4, 0, 0}, torch::kLong).view({2, 4});
    AdaptedFrames out = adapter->forward_batched(h, lengths_of({4, 2}), d, lengths_of({6, 5}));
    ASSERT_EQ(out.frames.sizes(), (std::vector<int64_t>{2, 6, 3}));
    EXPECT_TRUE(torch::equal(out.lengths, lengths_of({6, 5})));
    EXPECT_TRUE(torch::equal(out.mask[1], torch::tensor({1, 1, 1, 1, 1, 0}).to(torch::kBool)));
    EXPECT_TRUE(torch::allclose(out.frames[0], adapter(h[0], d[0])));
    EXPECT_TRUE(
        torch::allclose(out.frames[1].slice(0, 0, 5), adapter(h[1].slice(0, 0, 2), d[1].slice(0, 0, 2))));
    EXPECT_EQ(out.frames[1][5].abs().sum().item<float>(), 0.f);
  }
}

TEST(DurationAdapter, BadInputNamesTheValues) {
  DurationAdapter adapter;
  torch::Tensor h = torch::randn({3, 2});
  PN_EXPECT_THROW_WITH(adapter(h, torch::tensor({1, -2, 3}, torch::kLong)), c10::Error,
                       "durations[1] = -2 is negative");
  PN_EXPECT_THROW_WITH(adapter(h, torch::tensor({1, 2}, torch::kLong)), c10::Error,
                       "durations must be [S] = [3]");
  PN_EXPECT_THROW_WITH(adapter(h, torch::tensor({1.f, 2.f, 3.f})), c10::Error, "must be an integral tensor");
  PN_EXPECT_THROW_WITH(adapter->forward_checked(h, torch::tensor({1, 2, 3}, torch::kLong), 7), c10::Error,
                       "durations sum to 6 frames but 7 frames were expected");
  torch::Tensor hb = torch::randn({2, 3, 2});
  torch::Tensor db = torch::tensor({1, 1, 1, 2, 2, 5}, torch::kLong).view({2, 3});
  PN_EXPECT_THROW_WITH(adapter->forward_batched(hb, lengths_of({3, 2}), db), c10::Error,
                       "durations[1, 2] = 5 lies beyond lengths[1] = 2 and must be 0");
  PN_EXPECT_THROW_WITH(adapter->forward_batched(hb, lengths_of({3, 3}), db, lengths_of({3, 8})), c10::Error,
                       "item 1: durations sum to 9 frames but total_frames[1] = 8");
  PN_EXPECT_THROW_WITH(adapter->forward_batched(hb, lengths_of({3, 4}), db), c10::Error,
                       "lengths[1] = 4 is outside 0..3");
}

// ---------------------------------------------------------------- encoder
TEST(TextEncoder, ParameterNamesAreTheSpeechBrainKeys) {
  TextEncoder enc;  // defaults: SpeechBrain LJSpeech sizes
  std::vector<std::string> names;
  int64_t enc_params = 0, dur_params = 0;
  for (const auto& p : enc->named_parameters()) {
    names.push_back(p.key());
    (p.key().rfind("durPred.", 0) == 0 ? dur_params : enc_params) += p.value().numel();
  }
  EXPECT_EQ(names, speechbrain_encoder_keys(4));
  EXPECT_EQ(names.size(), 61u);
  EXPECT_TRUE(enc->named_buffers().is_empty());
  // Sizes from text_frontend.md §1.2: embedding + encoder 18.12 M, durPred 0.887 M.
  EXPECT_EQ(enc_params, 18122752);
  EXPECT_EQ(dur_params, 887425);
  EXPECT_EQ(enc->named_parameters()["encoder.layers.3.pos_ffn.0.conv.weight"].sizes(),
            (std::vector<int64_t>{1024, 384, 9}));
  EXPECT_EQ(enc->named_parameters()["encoder.layers.0.self_att.att.in_proj_weight"].sizes(),
            (std::vector<int64_t>{1152, 384}));
}

TEST(TextEncoder, ShapesMasksAndZeroPadding) {
  torch::manual_seed(0);
  TextEncoder enc(small_options());
  enc->eval();
  torch::Tensor tokens = torch::randint(1, 42, {2, 7}, torch::kLong);
  TextEncoderOutput out = enc(tokens, lengths_of({7, 4}));
  EXPECT_EQ(out.hidden.sizes(), (std::vector<int64_t>{2, 7, 16}));
  EXPECT_EQ(out.log_durations.sizes(), (std::vector<int64_t>{2, 7}));
  EXPECT_TRUE(torch::equal(
      out.mask, torch::tensor({1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0}).view({2, 7}).to(torch::kBool)));
  EXPECT_EQ(out.hidden[1].slice(0, 4).abs().sum().item<float>(), 0.f);
  EXPECT_EQ(out.log_durations[1].slice(0, 4).abs().sum().item<float>(), 0.f);
  EXPECT_TRUE(torch::isfinite(out.hidden).all().item<bool>());
  EXPECT_FALSE(enc->encode(tokens, lengths_of({7, 4})).log_durations.defined());
}

// Batched items with padding equal the same sequences run alone (valid positions only).
TEST(TextEncoder, PaddingDoesNotAffectValidOutputs) {
  torch::manual_seed(0);
  TextEncoder enc(small_options());
  enc->eval();
  const std::vector<int64_t> len{9, 6, 3, 1};
  torch::Tensor tokens = torch::randint(1, 42, {4, 9}, torch::kLong);
  TextEncoderOutput batched = enc(tokens, lengths_of(len));
  torch::Tensor other = tokens.clone();
  for (int64_t b = 0; b < 4; ++b) other[b].slice(0, len[b]).fill_(7);  // different padding tokens
  TextEncoderOutput repadded = enc(other, lengths_of(len));
  EXPECT_TRUE(torch::allclose(batched.hidden, repadded.hidden, 0, 1e-6));
  for (int64_t b = 0; b < 4; ++b) {
    torch::Tensor alone_tokens = tokens[b].slice(0, 0, len[b]).unsqueeze(0);
    TextEncoderOutput alone = enc(alone_tokens, lengths_of({len[b]}));
    EXPECT_TRUE(torch::allclose(batched.hidden[b].slice(0, 0, len[b]), alone.hidden[0], 1e-5, 1e-5)) << b;
    EXPECT_TRUE(
        torch::allclose(batched.log_durations[b].slice(0, 0, len[b]), alone.log_durations[0], 1e-5, 1e-5));
  }
}

TEST(TextEncoder, ReflectPaddingPerSequence) {
  // Length ≥ pad + 1: identical to torch's reflect padding.
  torch::Tensor x = torch::randn({1, 7, 3});
  torch::Tensor ref = torch::reflection_pad1d(x.transpose(1, 2), {4, 4}).transpose(1, 2);
  torch::Tensor padded = torch::cat({x, torch::zeros({1, 2, 3})}, 1);  // [1, 9, 3], valid length 7
  EXPECT_TRUE(torch::equal(reflect_pad_time(padded, lengths_of({7}), 4).slice(1, 0, 15), ref));
  // Length 3 < pad 4: the reflection continues periodically (period 4).
  torch::Tensor ramp = torch::arange(3, torch::kFloat).view({1, 3, 1});
  EXPECT_TRUE(torch::equal(reflect_pad_time(ramp, lengths_of({3}), 4).flatten(),
                           torch::tensor({0.f, 1.f, 2.f, 1.f, 0.f, 1.f, 2.f, 1.f, 0.f, 1.f, 2.f})));
  EXPECT_TRUE(
      torch::equal(reflect_pad_time(ramp.slice(1, 0, 1), lengths_of({1}), 2).flatten(), torch::zeros({5})));
}

TEST(TextEncoder, BadInputIsReported) {
  TextEncoder enc(small_options());
  torch::Tensor tokens = torch::ones({1, 5}, torch::kLong);
  PN_EXPECT_THROW_WITH(enc(tokens * 42, lengths_of({5})), c10::Error,
                       "token ids must lie in 0..41, got min 42");
  PN_EXPECT_THROW_WITH(enc(tokens, lengths_of({6})), c10::Error, "lengths[0] = 6 is outside 1..5");
  PN_EXPECT_THROW_WITH(enc(tokens, lengths_of({0})), c10::Error, "lengths[0] = 0 is outside 1..5");
  PN_EXPECT_THROW_WITH(enc(tokens.to(torch::kFloat), lengths_of({5})), c10::Error,
                       "tokens must be int64 [B, S]");
  PN_EXPECT_THROW_WITH(TextEncoder(small_options().heads(3)), c10::Error,
                       "heads (3) must divide d_model (16)");
}

TEST(TextEncoder, GradientsReachEveryParameterAndDropoutOnlyInTraining) {
  torch::manual_seed(0);
  TextEncoder enc(small_options());
  torch::Tensor tokens = torch::randint(1, 42, {2, 6}, torch::kLong);
  TextEncoderOutput out = enc(tokens, lengths_of({6, 5}));
  (out.hidden.pow(2).sum() + out.log_durations.sum()).backward();
  for (const auto& p : enc->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<float>(), 0.f) << p.key();
  }
  torch::Tensor again = enc(tokens, lengths_of({6, 5})).hidden;
  EXPECT_FALSE(torch::allclose(out.hidden, again));  // dropout active
  enc->eval();
  EXPECT_TRUE(torch::equal(enc(tokens, lengths_of({6, 5})).hidden, enc(tokens, lengths_of({6, 5})).hidden));
}

TEST(TextEncoder, FrozenStaysFrozenAndInEvalMode) {
  TextEncoder enc(small_options());
  enc->set_frozen(true);
  for (const auto& p : enc->parameters()) EXPECT_FALSE(p.requires_grad());
  enc->train();
  EXPECT_FALSE(enc->is_training());
  for (const auto& m : enc->modules()) EXPECT_FALSE(m->is_training());
  torch::Tensor tokens = torch::randint(1, 42, {1, 6}, torch::kLong);
  EXPECT_FALSE(enc(tokens, lengths_of({6})).hidden.requires_grad());
  enc->set_frozen(false);
  enc->train();
  EXPECT_TRUE(enc->is_training());
  for (const auto& p : enc->parameters()) EXPECT_TRUE(p.requires_grad());
}

TEST(TextEncoder, CloneIsDeepAndEqual) {
  torch::manual_seed(0);
  TextEncoder enc(small_options());
  enc->eval();
  auto copy = std::dynamic_pointer_cast<TextEncoderImpl>(enc->clone());
  ASSERT_TRUE(copy);
  torch::Tensor tokens = torch::randint(1, 42, {1, 8}, torch::kLong);
  EXPECT_TRUE(
      torch::equal(enc(tokens, lengths_of({8})).hidden, copy->forward(tokens, lengths_of({8})).hidden));
  {
    torch::NoGradGuard g;
    copy->named_parameters()["encoder.layers.0.pos_ffn.0.conv.weight"].add_(1);
  }
  EXPECT_FALSE(
      torch::equal(enc(tokens, lengths_of({8})).hidden, copy->forward(tokens, lengths_of({8})).hidden));
}

TEST(TextEncoder, DurationConversions) {
  EXPECT_TRUE(torch::allclose(log_durations_to_mel_frames(torch::tensor({-1.f, 0.f, std::log(3.f)})),
                              torch::tensor({0.f, 0.f, 2.f})));
  // 30 fps, 256/22050 s per mel frame: 0.3483 video frames each. Cumulative 3, 6, 9 mel → 1.04, 2.09, 3.13.
  EXPECT_TRUE(torch::equal(mel_frames_to_video_frames(torch::tensor({3.f, 3.f, 3.f}), 30),
                           torch::tensor({1, 1, 1}, torch::kLong)));
  // Cumulative 0.35, 0.70, 1.04, 1.39 → boundaries 0, 1, 1, 1.
  EXPECT_TRUE(torch::equal(mel_frames_to_video_frames(torch::tensor({1.f, 1.f, 1.f, 1.f}), 30),
                           torch::tensor({0, 1, 0, 0}, torch::kLong)));
  PN_EXPECT_THROW_WITH(mel_frames_to_video_frames(torch::tensor({1.f, NAN}), 30), c10::Error,
                       "mel_frames[1] = nan is not a finite value >= 0");
}

// ---------------------------------------------------------------- weights
TEST(Weights, RoundTripCopiesEveryTensor) {
  torch::manual_seed(0);
  TextEncoder a(small_options()), b(small_options());
  load_named_tensors(*b, named_tensors(*a), "a.safetensors");
  for (const auto& p : a->named_parameters())
    EXPECT_TRUE(torch::equal(p.value(), b->named_parameters()[p.key()]));
  EXPECT_TRUE(b->parameters()[0].requires_grad());
}

TEST(Weights, AllProblemsInOneErrorAndNothingCopied) {
  TextEncoder a(small_options()), b(small_options());
  auto tensors = named_tensors(*a);
  const torch::Tensor before = b->named_parameters()["encoder.norm.norm.bias"].clone();
  // drop two keys, add one, break one shape, one dtype
  tensors.erase(tensors.begin());                                       // embedding
  tensors.erase(tensors.begin() + 5);                                   // layer 0 pos_ffn.0.conv.bias
  tensors.emplace_back("decoder.norm.norm.weight", torch::ones({16}));  // unexpected
  for (auto& [name, t] : tensors) {
    if (name == "durPred.linear.w.weight") t = torch::zeros({2, 16});             // wrong shape
    if (name == "encoder.norm.norm.weight") t = torch::ones({16}, torch::kLong);  // wrong kind
    if (name == "encoder.norm.norm.bias") t = t + 1;
  }
  try {
    load_named_tensors(*b, tensors, "enc.safetensors");
    FAIL() << "expected DataError";
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("enc.safetensors: cannot load weights: 2 missing ("), std::string::npos) << m;
    EXPECT_NE(m.find("encPreNet.token_embedding.Embedding.weight [42, 16]"), std::string::npos) << m;
    EXPECT_NE(m.find("encoder.layers.0.pos_ffn.0.conv.bias [32]"), std::string::npos) << m;
    EXPECT_NE(m.find("1 unexpected (decoder.norm.norm.weight [16])"), std::string::npos) << m;
    EXPECT_NE(m.find("1 shape mismatch (durPred.linear.w.weight: file [2, 16] vs module [1, 16])"),
              std::string::npos)
        << m;
    EXPECT_NE(m.find("1 dtype mismatch (encoder.norm.norm.weight: file Long vs module Float)"),
              std::string::npos)
        << m;
  }
  EXPECT_TRUE(torch::equal(before, b->named_parameters()["encoder.norm.norm.bias"]));
  auto dup = named_tensors(*a);
  dup.push_back(dup.front());
  PN_EXPECT_THROW_WITH(load_named_tensors(*b, dup, "d.st"), DataError,
                       "1 duplicate (encPreNet.token_embedding.Embedding.weight)");
}

TEST(Weights, SetRequiresGrad) {
  TextEncoder a(small_options());
  set_requires_grad(*a, false);
  for (const auto& p : a->parameters()) EXPECT_FALSE(p.requires_grad());
}

// ---------------------------------------------------------------- config
ExperimentConfig config_from(const std::string& model_yaml, const std::vector<std::string>& overrides = {}) {
  ConfigSource src = load_config_string("data:\n  root: corpus\nmodel:\n" + model_yaml, "exp.yaml");
  for (const auto& o : overrides) apply_override(src, o);
  return experiment_from_source(src);
}

TEST(TextEncoderConfig, DefaultsAndConversion) {
  ExperimentConfig c = config_from("  {}\n");
  const TextEncoderConfig& t = c.model.text_encoder;
  EXPECT_EQ(t.d_model, 384);
  EXPECT_EQ(t.layers, 4);
  EXPECT_EQ(t.heads, 2);
  EXPECT_EQ(t.ffn, 1024);
  EXPECT_EQ(t.kernels, (std::vector<int>{9, 1}));
  EXPECT_EQ(t.weights, "");
  EXPECT_FALSE(t.frozen);
  EXPECT_EQ(t.symbols, "speechbrain");
  EXPECT_EQ(c.model.adapter.mode, "interpolate");
  EXPECT_NE(c.resolved_yaml.find("frozen: false"), std::string::npos) << c.resolved_yaml;
  TextEncoderOptions o = text_encoder_options(t, 42, 0);
  EXPECT_EQ(o.d_model(), 384);
  EXPECT_EQ(o.ffn_dim(), 1024);
  EXPECT_EQ(o.ffn_kernels(), (std::vector<int64_t>{9, 1}));
  EXPECT_DOUBLE_EQ(o.dropout(), 0.2);
  EXPECT_EQ(duration_adapter_options(c.model.adapter).mode(), AdapterMode::kInterpolate);
}

TEST(TextEncoderConfig, KeysOverridesAndFrozenDefault) {
  ExperimentConfig c = config_from(
      "  text_encoder: {d_model: 64, layers: 2, heads: 4, ffn: 128, kernels: [3, 1], dropout: 0.1,\n"
      "                 weights: enc.safetensors, symbols: espnet}\n  adapter: {mode: repeat}\n",
      {"model.adapter.mode=interpolate_center"});
  const TextEncoderConfig& t = c.model.text_encoder;
  EXPECT_EQ(t.d_model, 64);
  EXPECT_EQ(t.kernels, (std::vector<int>{3, 1}));
  EXPECT_EQ(t.weights, "enc.safetensors");
  EXPECT_TRUE(t.frozen);  // weights given
  EXPECT_EQ(t.symbols, "espnet");
  EXPECT_NE(c.resolved_yaml.find("frozen: true"), std::string::npos) << c.resolved_yaml;
  EXPECT_EQ(duration_adapter_options(c.model.adapter).mode(), AdapterMode::kInterpolateCenter);
  EXPECT_FALSE(config_from("  text_encoder: {weights: a.st, frozen: false}\n").model.text_encoder.frozen);
  TextEncoder enc(text_encoder_options(t, 78, 0));
  EXPECT_EQ(enc->named_parameters()["encPreNet.token_embedding.Embedding.weight"].sizes(),
            (std::vector<int64_t>{78, 64}));
}

TEST(TextEncoderConfig, StrictKeysAndRanges) {
  PN_EXPECT_THROW_WITH(config_from("  text_encoder: {d_modle: 64}\n"), ConfigError,
                       "model.text_encoder.d_modle: unknown key; did you mean 'd_model'?");
  PN_EXPECT_THROW_WITH(config_from("  adaptr: {}\n"), ConfigError, "model.adaptr: unknown key");
  PN_EXPECT_THROW_WITH(config_from("  text_encoder: {heads: 5}\n"), ConfigError,
                       "model.text_encoder.heads: 5 heads do not divide d_model 384");
  PN_EXPECT_THROW_WITH(config_from("  text_encoder: {kernels: [9]}\n"), ConfigError,
                       "model.text_encoder.kernels: expected two odd positive kernel sizes");
  PN_EXPECT_THROW_WITH(config_from("  text_encoder: {dropout: 1.5}\n"), ConfigError,
                       "model.text_encoder.dropout");
  PN_EXPECT_THROW_WITH(config_from("  text_encoder: {symbols: ipa}\n"), ConfigError, "'ipa'");
  PN_EXPECT_THROW_WITH(config_from("  adapter: {mode: center}\n"), ConfigError, "model.adapter.mode");
}

// ---------------------------------------------------------------- Python twin and converter
std::string python() {
  return test::env_or("PHONEMENET_PYTHON", "/usr/bin/python3");
}
std::string source_dir() {
  return test::env_or("PHONEMENET_SOURCE_DIR", test::test_data() + "/../..");
}

// Runs the twin; 77 = torch/numpy missing (the twin's own exit code), -1 = no interpreter.
int run_python(const std::string& args, const std::string& log) {
  if (!std::filesystem::exists(python())) return -1;
  const int rc = std::system((python() + " " + args + " > " + log + " 2>&1").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : 128;
}

// Random weights that are not at their neutral init (LayerNorm ≠ 1/0, biases ≠ 0).
void randomize(torch::nn::Module& m) {
  torch::NoGradGuard g;
  for (auto& p : m.parameters()) p.add_(torch::randn_like(p) * 0.1);
}

TEST(TextEncoderTwin, MatchesPythonReference) {
  torch::manual_seed(3);
  TempDir dir("twin");
  // PHONEMENET_TWIN_FULL=1 checks the full SpeechBrain size (d = 384, 4 layers; slower).
  const bool full = test::env_or("PHONEMENET_TWIN_FULL", "") == "1";
  const int64_t width = full ? 384 : 64;
  TextEncoder enc(full ? TextEncoderOptions(42)
                       : TextEncoderOptions(42).d_model(64).layers(2).heads(2).ffn_dim(128));
  randomize(*enc);
  enc->eval();
  write_safetensors(dir.file("w.safetensors"), named_tensors(*enc));
  torch::Tensor tokens = torch::randint(0, 42, {3, 12}, torch::kLong);
  torch::Tensor lengths = lengths_of({12, 7, 5});
  torch::Tensor phones = torch::randn({6, width});
  torch::Tensor durations = torch::tensor({3, 0, 1, 2, 0, 4}, torch::kLong);
  write_safetensors(dir.file("in.safetensors"), {{"tokens", tokens},
                                                 {"lengths", lengths},
                                                 {"adapter_phones", phones},
                                                 {"adapter_durations", durations}});
  const std::string twin = source_dir() + "/tests/reference/fastspeech2_twin.py";
  const int rc = run_python(twin + " forward --weights " + dir.file("w.safetensors") + " --inputs " +
                                dir.file("in.safetensors") + " --out " + dir.file("out.safetensors"),
                            dir.file("log.txt"));
  if (rc == -1 || rc == 77) GTEST_SKIP() << python() << " with torch and numpy is not available";
  ASSERT_EQ(rc, 0) << test::read_file(dir.file("log.txt"));
  SafetensorsFile ref = read_safetensors(dir.file("out.safetensors"));
  TextEncoderOutput out;
  {
    torch::NoGradGuard g;
    out = enc(tokens, lengths);
  }
  auto max_err = [](const torch::Tensor& a, const torch::Tensor& b) {
    EXPECT_EQ(a.sizes(), b.sizes());
    return (a - b).abs().max().item<double>();
  };
  const double hidden_err = max_err(out.hidden, *ref.find("hidden"));
  const double duration_err = max_err(out.log_durations, *ref.find("log_durations"));
  RecordProperty("hidden_max_abs_err", std::to_string(hidden_err));
  RecordProperty("log_durations_max_abs_err", std::to_string(duration_err));
  EXPECT_LE(hidden_err, 1e-5);
  EXPECT_LE(duration_err, 1e-5);
  for (auto [mode, name] : {std::pair{AdapterMode::kInterpolate, "adapt_interpolate"},
                            std::pair{AdapterMode::kInterpolateCenter, "adapt_interpolate_center"},
                            std::pair{AdapterMode::kRepeat, "adapt_repeat"}}) {
    DurationAdapter adapter(DurationAdapterOptions().mode(mode));
    const double err = max_err(adapter(phones, durations), *ref.find(name));
    RecordProperty(std::string(name) + "_max_abs_err", std::to_string(err));
    EXPECT_LE(err, 1e-5) << name;
  }
}

TEST(TextEncoderTwin, ConverterKeepsEncoderKeysOfASpeechBrainCheckpoint) {
  TempDir dir("convert");
  // The twin writes a fake SpeechBrain model.ckpt, then runs the converter's main() on it.
  const int rc = run_python(source_dir() + "/tests/reference/fastspeech2_twin.py make-ckpt --out " +
                                dir.file("model.ckpt") + " --expected " + dir.file("expected.safetensors") +
                                " --convert " + source_dir() + "/scripts/convert_speechbrain_fastspeech2.py" +
                                " --converted " + dir.file("enc.safetensors"),
                            dir.file("log.txt"));
  if (rc == -1 || rc == 77) GTEST_SKIP() << python() << " with torch and numpy is not available";
  ASSERT_EQ(rc, 0) << test::read_file(dir.file("log.txt"));
  EXPECT_NE(test::read_file(dir.file("log.txt")).find("\"pe_max_abs_diff\": 0.0"), std::string::npos)
      << test::read_file(dir.file("log.txt"));
  SafetensorsFile f = read_safetensors(dir.file("enc.safetensors"));
  EXPECT_EQ(f.metadata.at("source"), "speechbrain.fastspeech2");
  EXPECT_EQ(f.metadata.at("layers"), "2");
  TextEncoder enc(small_options());
  load_named_tensors(*enc, f.tensors, dir.file("enc.safetensors"));
  SafetensorsFile expected = read_safetensors(dir.file("expected.safetensors"));
  ASSERT_EQ(expected.tensors.size(), 37u);
  for (const auto& [name, t] : expected.tensors)
    EXPECT_TRUE(torch::equal(enc->named_parameters()[name], t)) << name;
}

}  // namespace text_encoder_test
}  // namespace phonemenet
