// Wav2Vec2: Hugging Face layout of the base model, parity with torchaudio 0.13 on a small seeded model
// (fixture from tests/reference/make_wav2vec2_fixture.py), re-timing, freezing, SpecAugment, the loader.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "phonemenet/config/baseline_config.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/audio_frontend.h"
#include "phonemenet/modules/faceformer.h"
#include "phonemenet/modules/wav2vec2.h"
#include "phonemenet/modules/weights.h"
#include "phonemenet/train/speech_family.h"
#include "tests/support.h"
#include "tests/unit/modules/tensor_checks.h"

namespace phonemenet {
namespace wav2vec2_test {

// The sizes of the fixture's small torchaudio model (make_wav2vec2_fixture.py SMALL).
Wav2Vec2Options small_options() {
  return Wav2Vec2Options()
      .conv_layers({{32, 10, 5}, {32, 3, 2}, {32, 2, 2}})
      .hidden(32)
      .layers(2)
      .heads(4)
      .ffn_dim(64)
      .pos_conv_kernel(16)
      .pos_conv_groups(4);
}

struct Fixture {
  SafetensorsFile file;
  std::vector<std::pair<std::string, torch::Tensor>> weights;  // "model." stripped
  const torch::Tensor& at(const std::string& name) const {
    const torch::Tensor* t = file.find(name);
    if (t == nullptr) throw std::runtime_error("fixture lacks " + name);
    return *t;
  }
};

using test::max_abs;

Fixture load_fixture(const std::string& path) {
  Fixture f{read_safetensors(path), {}};
  for (const auto& [name, t] : f.file.tensors)
    if (name.rfind("model.", 0) == 0) f.weights.emplace_back(name.substr(6), t);
  return f;
}

TEST(Wav2Vec2, BaseParametersAreTheHuggingFaceKeysAndShapes) {
  Fixture f = load_fixture(test::test_data("wav2vec2/small_parity.safetensors"));
  std::map<std::string, std::vector<int64_t>> expected;
  for (const auto& item : nlohmann::json::parse(f.file.metadata.at("base_layout")))
    expected[item[0].get<std::string>()] = item[1].get<std::vector<int64_t>>();
  Wav2Vec2 model;  // defaults: base
  std::map<std::string, std::vector<int64_t>> ours;
  int64_t count = 0;
  for (const auto& p : model->named_parameters()) {
    ours[p.key()] = p.value().sizes().vec();
    count += p.value().numel();
  }
  EXPECT_TRUE(model->named_buffers().is_empty());
  EXPECT_EQ(ours, expected);
  EXPECT_EQ(ours.size(), 211u);  // 7 conv + 2 group norm + 4 projection + 3 pos conv + 2 norm + 12·16 + 1
  EXPECT_EQ(count, 94370944 + 768);  // torchaudio wav2vec2_base() + masked_spec_embed
  EXPECT_EQ(ours.at("encoder.pos_conv_embed.conv.weight_v"), (std::vector<int64_t>{768, 48, 128}));
  EXPECT_EQ(ours.at("encoder.pos_conv_embed.conv.weight_g"), (std::vector<int64_t>{1, 1, 128}));
  EXPECT_EQ(model->receptive_field(), 400);
  EXPECT_EQ(model->feature_frames(16000), 49);
  EXPECT_EQ(model->feature_frames(80000), 249);
  EXPECT_EQ(model->feature_frames(399), 0);
  EXPECT_EQ(model->feature_frames(400), 1);
}

TEST(Wav2Vec2, MatchesTorchaudioOnTheSmallFixture) {
  Fixture f = load_fixture(test::test_data("wav2vec2/small_parity.safetensors"));
  auto config = nlohmann::json::parse(f.file.metadata.at("config"));
  EXPECT_EQ(config["encoder_embed_dim"].get<int64_t>(), 32);
  EXPECT_EQ(config["encoder_pos_conv_kernel"].get<int64_t>(), 16);
  torch::manual_seed(3);
  Wav2Vec2 model(small_options());
  load_wav2vec2_weights(*model, f.weights, "small_parity.safetensors");
  model->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor wave = f.at("input.wave");
  const double features_err = max_abs(model->extract_features(wave), f.at("expected.features"));
  const double hidden_err = max_abs(model->forward(wave), f.at("expected.hidden"));
  const double down_err = max_abs(model->forward(wave, 31), f.at("expected.retimed.31"));
  const double up_err = max_abs(model->forward(wave, 113), f.at("expected.retimed.113"));
  std::printf(
      "wav2vec2 small parity max abs: features %.3g, hidden %.3g, retimed 31 %.3g, retimed 113 %.3g\n",
      features_err, hidden_err, down_err, up_err);
  EXPECT_LE(features_err, 1e-4);
  EXPECT_LE(hidden_err, 1e-4);
  EXPECT_LE(down_err, 1e-4);
  EXPECT_LE(up_err, 1e-4);
  // The outputs are not trivially small (a broken model would not pass by accident).
  EXPECT_GT(f.at("expected.hidden").abs().max().item<double>(), 0.5);
  // Batch items are independent: item 1 alone equals item 1 of the batch.
  EXPECT_LE(max_abs(model->forward(wave.slice(0, 1, 2)), f.at("expected.hidden").slice(0, 1, 2)), 1e-4);
}

// Opt-in full-size check (not in CI): the file comes from
//   /usr/bin/python3 tests/reference/make_wav2vec2_fixture.py --full /tmp/w2v/base_parity.safetensors
TEST(Wav2Vec2, FullBaseParityFromEnv) {
  const char* path = std::getenv("PHONEMENET_W2V_FULL");
  if (path == nullptr || *path == 0) GTEST_SKIP() << "set PHONEMENET_W2V_FULL to a --full fixture";
  Fixture f = load_fixture(path);
  Wav2Vec2 model;
  load_wav2vec2_weights(*model, f.weights, path);
  model->eval();
  torch::NoGradGuard no_grad;
  const double err = max_abs(model->forward(f.at("input.wave")), f.at("expected.hidden"));
  std::printf("wav2vec2 full base parity max abs: %.3g (output %s)\n", err,
              c10::str(f.at("expected.hidden").sizes()).c_str());
  EXPECT_LE(err, 1e-4);
}

TEST(Wav2Vec2, RetimeLinearKeepsEndsAndInterpolates) {
  torch::Tensor x = torch::tensor({0.f, 10.f, 20.f, 40.f}).view({1, 4, 1});
  torch::Tensor y = retime_linear(x, 7);  // positions 0, .5, 1, 1.5, 2, 2.5, 3
  EXPECT_TRUE(torch::allclose(y.flatten(), torch::tensor({0.f, 5.f, 10.f, 15.f, 20.f, 30.f, 40.f})));
  EXPECT_TRUE(torch::allclose(retime_linear(x, 2).flatten(), torch::tensor({0.f, 40.f})));
  EXPECT_TRUE(torch::equal(retime_linear(x, 4), x));
  EXPECT_TRUE(torch::allclose(retime_linear(x.narrow(1, 0, 1), 3).flatten(), torch::zeros({3})));
  EXPECT_THROW(retime_linear(x, 0), c10::Error);
}

TEST(Wav2Vec2, ForwardShapesAndBadInput) {
  torch::manual_seed(0);
  Wav2Vec2 model(small_options());
  model->eval();
  torch::NoGradGuard no_grad;
  torch::Tensor wave = torch::randn({2, 900});
  EXPECT_EQ(model->forward(wave).sizes(), (std::vector<int64_t>{2, model->feature_frames(900), 32}));
  EXPECT_EQ(model->forward(wave, 17).sizes(), (std::vector<int64_t>{2, 17, 32}));
  EXPECT_EQ(model->receptive_field(), 10 + 5 * (2 + 2 * 1));  // 30 samples
  EXPECT_THROW(model->forward(torch::randn({1, 29})), c10::Error);
  EXPECT_THROW(model->forward(torch::randn({900})), c10::Error);
  EXPECT_THROW(model->forward(wave, 0), c10::Error);
}

TEST(Wav2Vec2, FrozenFeatureExtractorGetsNoGradient) {
  torch::manual_seed(0);
  Wav2Vec2 model(small_options());
  model->freeze_feature_extractor();
  model->train();
  torch::Tensor out = model->forward(torch::randn({1, 700}), 12);
  out.pow(2).mean().backward();
  for (const auto& p : model->named_parameters()) {
    const bool cnn = p.key().rfind("feature_extractor.", 0) == 0;
    EXPECT_EQ(p.value().requires_grad(), !cnn) << p.key();
    if (cnn) {
      EXPECT_FALSE(p.value().grad().defined()) << p.key();
    }
  }
  EXPECT_TRUE(model->named_parameters()["feature_projection.projection.weight"].grad().defined());
  EXPECT_GT(
      model->named_parameters()["encoder.layers.1.attention.q_proj.weight"].grad().abs().sum().item<double>(),
      0.0);
}

TEST(Wav2Vec2, SpecAugmentReplacesFramesOnlyWhileTraining) {
  auto quiet = small_options()
                   .feat_proj_dropout(0)
                   .hidden_dropout(0)
                   .attention_dropout(0)
                   .activation_dropout(0)
                   .layerdrop(0);
  torch::manual_seed(0);
  Wav2Vec2 plain(Wav2Vec2Options(quiet).mask_time_prob(0));
  torch::manual_seed(0);
  Wav2Vec2 masked(Wav2Vec2Options(quiet).mask_time_prob(0.5).mask_time_length(3));
  torch::Tensor wave = torch::randn({1, 1200});
  torch::NoGradGuard no_grad;
  plain->train();
  masked->eval();
  torch::Tensor reference = masked->forward(wave, 40);
  EXPECT_TRUE(torch::allclose(plain->forward(wave, 40), reference, 1e-5, 1e-6));  // same weights, no noise
  masked->train();
  EXPECT_FALSE(torch::allclose(masked->forward(wave, 40), reference, 1e-3, 1e-3));
  // The masking itself: whole frames are replaced by masked_spec_embed, in spans of 3 frames.
  torch::Tensor x = torch::zeros({2, 40, 32});
  torch::Tensor y = masked->mask_time(x);
  torch::Tensor is_embed = (y - masked->masked_spec_embed.view({1, 1, -1})).abs().amax(-1) == 0;  // [2, 40]
  torch::Tensor is_zero = y.abs().amax(-1) == 0;
  EXPECT_TRUE((is_embed ^ is_zero).all().item<bool>());
  for (int64_t b = 0; b < 2; ++b) {
    const int64_t n = is_embed[b].sum().item<int64_t>();
    EXPECT_GE(n, 3);
    EXPECT_LT(n, 40);
  }
}

TEST(Wav2Vec2, LoaderNamesOtherLayoutsAndListsProblems) {
  torch::manual_seed(0);
  Wav2Vec2 model(small_options());
  std::vector<std::pair<std::string, torch::Tensor>> good;
  for (const auto& p : model->named_parameters()) good.emplace_back(p.key(), p.value().detach().clone());

  // torchaudio names (not converted): named as such, keys listed.
  std::vector<std::pair<std::string, torch::Tensor>> torchaudio{
      {"feature_extractor.conv_layers.0.conv.weight", torch::zeros({32, 1, 10})},
      {"encoder.transformer.layers.0.attention.q_proj.weight", torch::zeros({32, 32})}};
  PN_EXPECT_THROW_WITH(load_wav2vec2_weights(*model, torchaudio, "ta.safetensors"), DataError,
                       "ta.safetensors: not a converted wav2vec 2.0");
  PN_EXPECT_THROW_WITH(load_wav2vec2_weights(*model, torchaudio, "ta.safetensors"), DataError,
                       "torchaudio layout");
  PN_EXPECT_THROW_WITH(load_wav2vec2_weights(*model, torchaudio, "ta.safetensors"), DataError,
                       "encoder.transformer.layers.0.attention.q_proj.weight");
  // Something else entirely.
  PN_EXPECT_THROW_WITH(load_wav2vec2_weights(*model, {{"decoder.weight", torch::zeros({2})}}, "x.st"),
                       DataError, "not a wav2vec 2.0 checkpoint; convert it with");

  // Converted layout with problems: one missing, one unexpected, one shape mismatch in one message.
  auto bad = good;
  bad.erase(std::find_if(bad.begin(), bad.end(), [](const auto& kv) {
    return kv.first == "feature_extractor.conv_layers.1.conv.weight";
  }));
  bad.emplace_back("encoder.layers.9.layer_norm.weight", torch::zeros({32}));
  for (auto& [name, t] : bad)
    if (name == "encoder.pos_conv_embed.conv.weight_v") t = torch::zeros({32, 16, 16});
  try {
    load_wav2vec2_weights(*model, bad, "bad.safetensors");
    ADD_FAILURE() << "expected DataError";
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(
        m.find(
            "bad.safetensors: cannot load weights: 1 missing (feature_extractor.conv_layers.1.conv.weight"),
        std::string::npos)
        << m;
    EXPECT_NE(m.find("1 unexpected (encoder.layers.9.layer_norm.weight"), std::string::npos) << m;
    EXPECT_NE(m.find("encoder.pos_conv_embed.conv.weight_v: file [32, 16, 16] vs module [32, 8, 16]"),
              std::string::npos)
        << m;
  }
  EXPECT_NO_THROW(load_wav2vec2_weights(*model, good, "good.safetensors"));
}

// scripts/convert_wav2vec2.py on a Hugging Face Wav2Vec2ForCTC-style safetensors file ("wav2vec2." prefix,
// positional conv stored as torch parametrizations, an lm_head), then on a file of another layout.
TEST(Wav2Vec2, ConverterMapsHuggingFaceForCtcKeys) {
  const std::string python = test::env_or("PHONEMENET_PYTHON", "/usr/bin/python3");
  if (!std::filesystem::exists(python)) PN_SKIP_MISSING_DEPENDENCY(python << " is not available");
  const std::string script =
      test::env_or("PHONEMENET_SOURCE_DIR", test::test_data() + "/../..") + "/scripts/convert_wav2vec2.py";
  test::TempDir dir("w2v_convert");
  torch::manual_seed(5);
  Wav2Vec2 source(small_options());
  std::vector<std::pair<std::string, torch::Tensor>> hf;
  for (const auto& p : source->named_parameters()) {
    std::string name = p.key();
    if (name == "encoder.pos_conv_embed.conv.weight_g")
      name = "encoder.pos_conv_embed.conv.parametrizations.weight.original0";
    if (name == "encoder.pos_conv_embed.conv.weight_v")
      name = "encoder.pos_conv_embed.conv.parametrizations.weight.original1";
    hf.emplace_back("wav2vec2." + name, p.value().detach().clone());
  }
  hf.emplace_back("lm_head.weight", torch::zeros({5, 32}));
  write_safetensors(dir.file("model.safetensors"), hf);
  auto run = [&](const std::string& in, const std::string& out) {
    const int rc = std::system(
        (python + " " + script + " " + in + " " + out + " > " + dir.file("log.txt") + " 2>&1").c_str());
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : 128;
  };
  ASSERT_EQ(run(dir.file("model.safetensors"), dir.file("out.safetensors")), 0)
      << test::read_file(dir.file("log.txt"));
  const std::string log = test::read_file(dir.file("log.txt"));
  EXPECT_NE(log.find("\"layout\": \"huggingface\""), std::string::npos) << log;
  EXPECT_NE(log.find("\"dropped\": [\"lm_head.weight\"]"), std::string::npos) << log;
  SafetensorsFile converted = read_safetensors(dir.file("out.safetensors"));
  EXPECT_EQ(converted.metadata.at("format"), "phonemenet.wav2vec2");
  Wav2Vec2 target(small_options());
  load_wav2vec2_weights(*target, converted.tensors, "out.safetensors");
  for (const auto& p : source->named_parameters())
    EXPECT_TRUE(torch::equal(target->named_parameters()[p.key()], p.value())) << p.key();

  // Another layout: refused with its keys listed.
  write_safetensors(dir.file("other.safetensors"), {{"w2v_encoder.proj.weight", torch::zeros({2, 2})}});
  EXPECT_EQ(run(dir.file("other.safetensors"), dir.file("other_out.safetensors")), 1);
  const std::string err = test::read_file(dir.file("log.txt"));
  EXPECT_NE(err.find("error: "), std::string::npos) << err;
  EXPECT_NE(err.find("unknown layout"), std::string::npos) << err;
  EXPECT_NE(err.find("1 keys: w2v_encoder.proj.weight"), std::string::npos) << err;
  EXPECT_FALSE(std::filesystem::exists(dir.file("other_out.safetensors")));
}

// ---------------------------------------------------------------- the baselines' front end
AudioFrontendOptions tiny_frontend() {
  return AudioFrontendOptions().kind("wav2vec2").wav2vec2(small_options()).wav2vec2_init("random");
}

TEST(Wav2Vec2Frontend, TinyFaceFormerRunsWithFrozenCnnAndTrainableTransformer) {
  torch::manual_seed(0);
  AudioFrontend fe(tiny_frontend());
  EXPECT_EQ(fe->out_dim(), 32);
  EXPECT_EQ(fe->forward(torch::randn({2, 1600}), 9).sizes(), (std::vector<int64_t>{2, 9, 32}));

  FaceFormerOptions o(12, 3);
  o.frontend = tiny_frontend();
  o.d_model(16).layers(1).heads(4).dropout(0.0).period(5);
  FaceFormer ff(o);
  ff->train();
  const torch::Tensor wave = torch::randn({1, 8000});  // 0.5 s → 15 frames at 30 fps
  const torch::Tensor motion = torch::randn({1, 15, 12});
  const torch::Tensor pred = ff->forward(wave, motion, torch::tensor({1}, torch::kLong), torch::Tensor());
  EXPECT_EQ(pred.sizes(), (std::vector<int64_t>{1, 15, 12}));
  (pred - motion).pow(2).mean().backward();
  int64_t cnn = 0, transformer = 0;
  for (const auto& p : ff->named_parameters()) {
    if (p.key().rfind("frontend.wav2vec2.feature_extractor.", 0) == 0) {
      ++cnn;
      EXPECT_FALSE(p.value().requires_grad()) << p.key();
    } else if (p.key().rfind("frontend.wav2vec2.encoder.", 0) == 0) {
      ++transformer;
      EXPECT_TRUE(p.value().requires_grad()) << p.key();
    }
  }
  EXPECT_EQ(cnn, 5);  // 3 conv weights + the group norm's weight and bias
  EXPECT_EQ(transformer, 3 + 2 + 2 * 16);
  // The output head starts at zero (FaceFormer), so the gradient reaches the front end only through
  // later steps; the audio map and the head itself get one now.
  EXPECT_TRUE(ff->named_parameters()["audio_feature_map.weight"].requires_grad());
  torch::NoGradGuard no_grad;
  ff->eval();
  EXPECT_EQ(ff->generate(wave, 15, torch::tensor({0}, torch::kLong)).sizes(),
            (std::vector<int64_t>{1, 15, 12}));
}

TEST(Wav2Vec2Frontend, ConfigNeedsWeightsOrExplicitRandomInit) {
  std::string weights;
  auto parse = [&weights](const std::string& yaml) {
    ConfigSource src = load_config_string(yaml, "frontend.yaml");
    ConfigReader r(src);
    weights.clear();
    return audio_frontend_from(r, weights);
  };
  PN_EXPECT_THROW_WITH(parse("kind: wav2vec2\n"), ConfigError, "wav2vec2_weights");
  PN_EXPECT_THROW_WITH(parse("kind: wav2vec2\n"), ConfigError, "wav2vec2_init: random");
  PN_EXPECT_THROW_WITH(parse("kind: logmel\nwav2vec2_weights: w.safetensors\n"), ConfigError,
                       "only used with kind: wav2vec2");
  PN_EXPECT_THROW_WITH(parse("kind: wav2vec2\nwav2vec2_init: pretrained\n"), ConfigError, "weights|random");
  const AudioFrontendOptions r = parse("kind: wav2vec2\nwav2vec2_init: random\nwav2vec2_layerdrop: 0\n");
  EXPECT_EQ(r.wav2vec2_init(), "random");
  EXPECT_EQ(r.wav2vec2().layerdrop(), 0.0);
  EXPECT_EQ(r.wav2vec2().hidden(), 768);  // base
  const AudioFrontendOptions w = parse("kind: wav2vec2\nwav2vec2_weights: /x/w2v.safetensors\n");
  EXPECT_EQ(weights, "/x/w2v.safetensors");  // the path stays in the config, not in the options
  EXPECT_EQ(w.wav2vec2().mask_time_prob(), 0.05);
}

TEST(Wav2Vec2Frontend, TrainerInitLoadsConvertedWeightsOrRefuses) {
  test::TempDir dir("w2v_init");
  torch::manual_seed(1);
  Wav2Vec2 source(small_options());
  write_safetensors(dir.file("w.safetensors"), named_tensors(*source));
  AudioFrontend fe(tiny_frontend().wav2vec2_init("weights"));
  EXPECT_EQ(init_wav2vec2_frontend(*fe, dir.file("w.safetensors"), "faceformer"), dir.file("w.safetensors"));
  for (const auto& p : source->named_parameters())
    EXPECT_TRUE(torch::equal(fe->wav2vec2->named_parameters()[p.key()], p.value())) << p.key();
  EXPECT_FALSE(
      fe->wav2vec2->named_parameters()["feature_extractor.conv_layers.0.conv.weight"].requires_grad());

  AudioFrontend missing(tiny_frontend().wav2vec2_init("weights"));
  PN_EXPECT_THROW_WITH(init_wav2vec2_frontend(*missing, dir.file("nope.safetensors"), "faceformer"),
                       ConfigError, "model.frontend.wav2vec2_weights: file not found");
  // A torchaudio-named file: refused with its keys listed.
  write_safetensors(dir.file("ta.safetensors"),
                    {{"encoder.transformer.layer_norm.weight", torch::ones({32})},
                     {"encoder.feature_projection.projection.bias", torch::zeros({32})}});
  AudioFrontend ta(tiny_frontend().wav2vec2_init("weights"));
  PN_EXPECT_THROW_WITH(init_wav2vec2_frontend(*ta, dir.file("ta.safetensors"), "faceformer"), DataError,
                       "torchaudio layout (encoder.transformer.*); convert it with");
  AudioFrontend random(tiny_frontend());
  EXPECT_EQ(init_wav2vec2_frontend(*random, "", "faceformer"), "random");
  AudioFrontend logmel(AudioFrontendOptions().channels(8));
  EXPECT_EQ(init_wav2vec2_frontend(*logmel, "", "faceformer"), "");
}

}  // namespace wav2vec2_test
}  // namespace phonemenet
