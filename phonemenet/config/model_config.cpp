#include "phonemenet/config/model_config.h"

#include "phonemenet/core/errors.h"

namespace phonemenet {

TextEncoderSection text_encoder_from(ConfigReader& r) {
  TextEncoderSection c;
  TextEncoderOptions& o = c.options;
  auto positive = [&r](const char* key, int64_t value) {
    if (value < 1) r.fail(key, "expected a positive integer, got " + std::to_string(value));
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
  r.finish();
  return c;
}

}  // namespace phonemenet
