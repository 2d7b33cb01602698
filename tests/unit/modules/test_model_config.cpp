// model: sections -> Options (config/experiment.h), strictly.
#include <gtest/gtest.h>

#include "phonemenet/config/experiment.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/modules/duration_adapter.h"
#include "phonemenet/modules/text_encoder.h"
#include "tests/support.h"

namespace phonemenet {
namespace model_config_test {

// ---------------------------------------------------------------- config
ExperimentConfig config_from(const std::string& model_yaml, const std::vector<std::string>& overrides = {}) {
  ConfigSource src = load_config_string("data:\n  root: corpus\nmodel:\n" + model_yaml, "exp.yaml");
  for (const auto& o : overrides) apply_override(src, o);
  return experiment_from_source(src);
}

TEST(TextEncoderConfig, DefaultsAndConversion) {
  ExperimentConfig c = config_from("  {}\n");
  const TextEncoderSection& t = c.model.text_encoder;
  const TextEncoderOptions& o = t.options;
  EXPECT_EQ(o.vocab_size(), 42);
  EXPECT_EQ(o.padding_idx(), 0);
  EXPECT_EQ(o.d_model(), 384);
  EXPECT_EQ(o.layers(), 4);
  EXPECT_EQ(o.heads(), 2);
  EXPECT_EQ(o.ffn_dim(), 1024);
  EXPECT_EQ(o.ffn_kernels(), (std::vector<int64_t>{9, 1}));
  EXPECT_DOUBLE_EQ(o.dropout(), 0.2);
  EXPECT_EQ(t.weights, "");
  EXPECT_FALSE(t.frozen);
  EXPECT_EQ(t.symbols, SymbolTable::kSpeechBrain);
  EXPECT_EQ(c.model.adapter.mode(), AdapterMode::kInterpolate);
  EXPECT_NE(c.resolved_yaml.find("frozen: false"), std::string::npos) << c.resolved_yaml;
  EXPECT_NE(c.resolved_yaml.find("mode: interpolate"), std::string::npos) << c.resolved_yaml;
}

TEST(TextEncoderConfig, KeysOverridesAndFrozenDefault) {
  ExperimentConfig c = config_from(
      "  text_encoder: {d_model: 64, layers: 2, heads: 4, ffn: 128, kernels: [3, 1], dropout: 0.1,\n"
      "                 weights: enc.safetensors, symbols: espnet}\n  adapter: {mode: repeat}\n",
      {"model.adapter.mode=interpolate_center"});
  const TextEncoderSection& t = c.model.text_encoder;
  EXPECT_EQ(t.options.d_model(), 64);
  EXPECT_EQ(t.options.ffn_kernels(), (std::vector<int64_t>{3, 1}));
  EXPECT_EQ(t.weights, "enc.safetensors");
  EXPECT_TRUE(t.frozen);  // weights given
  EXPECT_EQ(t.symbols, SymbolTable::kEspnet);
  EXPECT_EQ(t.options.vocab_size(), 78);  // from the symbol table
  EXPECT_NE(c.resolved_yaml.find("frozen: true"), std::string::npos) << c.resolved_yaml;
  EXPECT_EQ(c.model.adapter.mode(), AdapterMode::kInterpolateCenter);
  EXPECT_FALSE(config_from("  text_encoder: {weights: a.st, frozen: false}\n").model.text_encoder.frozen);
  TextEncoder enc(t.options);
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
  // A typo'd size names its key instead of ending in LibTorch's allocator.
  PN_EXPECT_THROW_WITH(config_from("  vqvae: {hidden: 2000000000}\n"), ConfigError,
                       "model.vqvae.hidden: expected at most 65536, got 2000000000");
  PN_EXPECT_THROW_WITH(config_from("  text_encoder: {ffn: 9999999}\n"), ConfigError,
                       "model.text_encoder.ffn: expected at most 65536");
}

TEST(VqVaeConfig, CausalDecoderKeys) {
  EXPECT_FALSE(config_from("  vqvae: {}\n").model.vqvae.options.causal());
  const ExperimentConfig c = config_from("  vqvae: {causal: true, lookback: 12}\n");
  EXPECT_TRUE(c.model.vqvae.options.causal());
  EXPECT_EQ(c.model.vqvae.options.lookback(), 12);
  PN_EXPECT_THROW_WITH(config_from("  vqvae: {causal: true, lookback: -1}\n"), ConfigError,
                       "model.vqvae.lookback");
  PN_EXPECT_THROW_WITH(config_from("  vqvae: {causal: maybe}\n"), ConfigError, "model.vqvae.causal");
}

}  // namespace model_config_test
}  // namespace phonemenet
