// TextEncoder: SpeechBrain keys, masks and padding, gradients, freezing, the Python twin
// (tests/reference/fastspeech2_twin.py, which also checks the duration adapter) and the converter.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "phonemenet/core/errors.h"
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
  if (rc == -1 || rc == 77) PN_SKIP_MISSING_DEPENDENCY(python() << " with torch and numpy is not available");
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
    const double err = max_err(adapter->forward_single(phones, durations), *ref.find(name));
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
  if (rc == -1 || rc == 77) PN_SKIP_MISSING_DEPENDENCY(python() << " with torch and numpy is not available");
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
