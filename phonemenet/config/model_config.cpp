#include "phonemenet/config/model_config.h"

#include <algorithm>
#include <string>

#include "phonemenet/config/baseline_config.h"
#include "phonemenet/config/checks.h"
#include "phonemenet/core/errors.h"

namespace phonemenet {

TextEncoderSection text_encoder_from(ConfigReader& r) {
  TextEncoderSection c;
  TextEncoderOptions& o = c.options;
  auto positive = [&r](const char* key, int64_t value) {
    if (value < 1) r.fail(key, "expected a positive integer, got " + std::to_string(value));
    if (value > (1 << 16))
      r.fail(key, "expected at most " + std::to_string(1 << 16) + ", got " + std::to_string(value));
  };
  o.d_model(r.get<int64_t>("d_model", o.d_model()));
  positive("d_model", o.d_model());
  if (o.d_model() % 2 != 0) r.fail("d_model", "expected an even width, got " + std::to_string(o.d_model()));
  o.layers(r.get<int64_t>("layers", o.layers()));
  positive("layers", o.layers());
  o.heads(r.get<int64_t>("heads", o.heads()));
  positive("heads", o.heads());
  if (o.d_model() % o.heads() != 0)
    r.fail("heads",
           std::to_string(o.heads()) + " heads do not divide d_model " + std::to_string(o.d_model()));
  o.ffn_dim(r.get<int64_t>("ffn", o.ffn_dim()));
  positive("ffn", o.ffn_dim());
  o.ffn_kernels(r.get<std::vector<int64_t>>("kernels", o.ffn_kernels()));
  const auto& k = o.ffn_kernels();
  if (k.size() != 2 || k[0] < 1 || k[0] % 2 == 0 || k[1] < 1 || k[1] % 2 == 0)
    r.fail("kernels", "expected two odd positive kernel sizes, e.g. [9, 1]");
  o.duration_kernel(r.get<int64_t>("duration_kernel", o.duration_kernel()));
  if (o.duration_kernel() < 1 || o.duration_kernel() % 2 == 0)
    r.fail("duration_kernel",
           "expected an odd positive kernel size, got " + std::to_string(o.duration_kernel()));
  o.dropout(r.get<double>("dropout", o.dropout()));
  if (!(o.dropout() >= 0 && o.dropout() < 1)) r.fail("dropout", "expected a probability in [0, 1)");
  o.duration_dropout(r.get<double>("duration_dropout", o.duration_dropout()));
  if (!(o.duration_dropout() >= 0 && o.duration_dropout() < 1))
    r.fail("duration_dropout", "expected a probability in [0, 1)");
  c.weights = r.get<std::string>("weights", c.weights);
  c.frozen = r.get<bool>("frozen", !c.weights.empty());
  c.symbols = parse_symbol_table(
      r.choice("symbols", symbol_table_name(c.symbols),
               {symbol_table_name(SymbolTable::kSpeechBrain), symbol_table_name(SymbolTable::kEspnet)}));
  const Tokenizer tokenizer(c.symbols);
  o.vocab_size(tokenizer.size());
  o.padding_idx(tokenizer.pad_id());
  r.finish();
  return c;
}

DurationAdapterOptions duration_adapter_from(ConfigReader& r) {
  std::vector<std::string> names;
  for (AdapterMode m : {AdapterMode::kInterpolate, AdapterMode::kInterpolateCenter, AdapterMode::kRepeat})
    names.push_back(adapter_mode_name(m));
  const std::string mode = r.choice("mode", names[0], names);
  r.finish();
  return DurationAdapterOptions().mode(parse_adapter_mode(mode));
}

namespace model_config_detail {

using config_checks::divides;
using config_checks::non_negative;
using config_checks::positive;
using config_checks::probability;

}  // namespace model_config_detail

VqVaeSection vqvae_from(ConfigReader& r) {
  using namespace model_config_detail;  // NOLINT: function scope
  VqVaeSection c;
  VqVaeOptions& o = c.options;
  o.vertices(positive(r, "vertices", 0, 0));
  o.hidden(positive(r, "hidden", o.hidden()));
  o.layers(positive(r, "layers", o.layers(), 0));
  o.heads(positive(r, "heads", o.heads()));
  divides(r, "heads", o.heads(), o.hidden(), "hidden");
  o.mlp(positive(r, "mlp", o.mlp()));
  o.face_quan_num(positive(r, "face_quan_num", o.face_quan_num()));
  o.code_dim(positive(r, "code_dim", o.code_dim(), 0));
  if (o.code_dim() == 0 && o.hidden() % o.face_quan_num() != 0)
    r.fail("code_dim", "0 (auto) needs face_quan_num " + std::to_string(o.face_quan_num()) +
                           " to divide hidden " + std::to_string(o.hidden()));
  o.n_embed(positive(r, "n_embed", o.n_embed(), 2));
  o.beta(non_negative(r, "beta", o.beta()));
  o.neg_slope(non_negative(r, "neg_slope", o.neg_slope()));
  o.dropout(probability(r, "dropout", o.dropout()));
  o.codetalker_compat(r.get<bool>("codetalker_compat", o.codetalker_compat()));
  o.code_projection(r.get<bool>("code_projection", o.code_projection()));
  o.output_bias(r.get<bool>("output_bias", o.output_bias()));
  o.max_frames(positive(r, "max_frames", o.max_frames()));
  o.causal(r.get<bool>("causal", o.causal()));
  o.lookback(positive(r, "lookback", o.lookback(), 0));
  c.weights = r.get<std::string>("weights", c.weights);
  r.finish();
  return c;
}

AlignerOptions aligner_from(ConfigReader& r) {
  using namespace model_config_detail;  // NOLINT: function scope
  AlignerOptions o;
  o.d_model(positive(r, "d_model", o.d_model(), 2));
  if (o.d_model() % 2 != 0) r.fail("d_model", "expected an even width, got " + std::to_string(o.d_model()));
  o.layers(positive(r, "layers", o.layers()));
  o.heads(positive(r, "heads", o.heads()));
  divides(r, "heads", o.heads(), o.d_model(), "d_model");
  o.ffn(positive(r, "ffn", o.ffn()));
  o.dropout(probability(r, "dropout", o.dropout()));
  o.period(positive(r, "period", o.period()));
  o.max_frames(positive(r, "max_frames", o.max_frames()));
  o.band(positive(r, "band", o.band(), 0));  // 0: the paper's diagonal alignment
  r.finish();
  return o;
}

ModulationSection modulation_from(ConfigReader& r) {
  using namespace model_config_detail;  // NOLINT: function scope
  ModulationSection c;
  ModulationOptions& o = c.options;
  o.global(r.get<bool>("global", o.global()));
  o.local(r.get<bool>("local", o.local()));
  o.latent_dim(positive(r, "latent_dim", o.latent_dim()));
  o.mlp_hidden(positive(r, "mlp_hidden", o.mlp_hidden()));
  o.chunk(positive(r, "chunk", o.chunk()));
  o.local_layers(positive(r, "local_layers", o.local_layers()));
  o.local_heads(positive(r, "local_heads", o.local_heads()));
  o.local_ffn(positive(r, "local_ffn", o.local_ffn()));
  o.dropout(probability(r, "dropout", o.dropout()));
  o.posterior(parse_latent_posterior(r.choice(
      "posterior", latent_posterior_name(o.posterior()),
      {latent_posterior_name(LatentPosterior::kText), latent_posterior_name(LatentPosterior::kMotion)})));
  o.local_kl(parse_local_kl(r.choice("local_kl", local_kl_name(o.local_kl()),
                                     {local_kl_name(LocalKl::kMean), local_kl_name(LocalKl::kSum)})));
  r.finish();
  return c;
}

VqVaeOptions vqvae_options(const ModelConfig& config, int64_t vertices) {
  VqVaeOptions o = config.vqvae.options;
  if (o.vertices() != 0 && o.vertices() != vertices)
    throw ConfigError("model.vqvae.vertices: the config says " + std::to_string(o.vertices()) +
                      " vertices but the data has " + std::to_string(vertices));
  if (vertices < 1) throw ConfigError("model.vqvae.vertices: the data gives no vertex count");
  o.vertices(vertices);
  return o;
}

PhonemeNetOptions phonemenet_options(const ModelConfig& c, int64_t vertices, int64_t subjects) {
  PhonemeNetOptions o;
  o.text_encoder = c.text_encoder.options;
  o.adapter = c.adapter;
  o.vqvae = vqvae_options(c, vertices);
  o.aligner = c.aligner;
  o.modulation = c.modulation.options;
  o.modulation.subjects(std::max<int64_t>(subjects, 1));
  o.mode(c.mode).use_vq_prior(c.use_vq_prior).kl_weight(c.kl_weight).feature_weight(c.feature_weight);
  o.reduction(c.reduction);
  if (c.text_encoder.options.d_model() % c.modulation.options.local_heads() != 0)
    throw ConfigError("model.modulation.local_heads: " + std::to_string(c.modulation.options.local_heads()) +
                      " heads do not divide model.text_encoder.d_model " +
                      std::to_string(c.text_encoder.options.d_model()));
  return o;
}

ModelConfig model_config_from(ConfigReader& r) {
  ModelConfig c;
  {
    ConfigReader s = r.section("text_encoder");
    c.text_encoder = text_encoder_from(s);
  }
  {
    ConfigReader s = r.section("adapter");
    c.adapter = duration_adapter_from(s);
  }
  {
    ConfigReader s = r.section("vqvae");
    c.vqvae = vqvae_from(s);
  }
  {
    ConfigReader s = r.section("aligner");
    c.aligner = aligner_from(s);
  }
  {
    ConfigReader s = r.section("modulation");
    c.modulation = modulation_from(s);
  }
  {
    // The audio-driven baselines' sections (converters in config/baseline_config.h).
    ConfigReader s = r.section("frontend");
    c.frontend = audio_frontend_from(s, c.frontend_weights);
  }
  {
    ConfigReader s = r.section("faceformer");
    c.faceformer = faceformer_from(s);
  }
  {
    ConfigReader s = r.section("codetalker");
    c.codetalker = codetalker_from(s);
  }
  c.mode = parse_subject_mode(r.choice("mode", "single", {"single", "multi"}));
  c.use_vq_prior = r.get<bool>("use_vq_prior", c.use_vq_prior);
  c.kl_weight = model_config_detail::non_negative(r, "kl_weight", c.kl_weight);
  c.feature_weight = model_config_detail::non_negative(r, "feature_weight", c.feature_weight);
  c.reduction = parse_loss_reduction(r.choice("reduction", "frame_sum", {"frame_sum", "element_mean"}));
  r.finish();
  return c;
}

}  // namespace phonemenet
