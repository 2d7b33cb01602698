#pragma once
/// `model:` sections -> the Options structs of each module family (modules/). One converter per
/// family reads its section strictly (unknown keys, ranges, choices) and fills the family's
/// Options directly; a new module family adds one struct field and one function here.
#include <string>

#include "phonemenet/core/config.h"
#include "phonemenet/modules/duration_adapter.h"
#include "phonemenet/modules/text_encoder.h"
#include "phonemenet/text/tokenizer.h"

namespace phonemenet {

/// `model.text_encoder:` the FastSpeech 2 encoder + duration predictor. The YAML keys
/// (d_model, layers, heads, ffn, kernels, dropout, duration_kernel, duration_dropout) fill
/// `options` directly; vocab_size and padding_idx come from the `symbols` table.
struct TextEncoderSection {
  TextEncoderOptions options;  ///< sizes (defaults: SpeechBrain LJSpeech, 42 symbols)
  std::string weights;         ///< converted safetensors file (as given); "" = random init
  bool frozen = false;         ///< no gradients, eval mode; default: true iff weights != ""
  SymbolTable symbols = SymbolTable::kSpeechBrain;  ///< token table: speechbrain (42) | espnet (78)
};

/// `model:` every model section.
struct ModelConfig {
  TextEncoderSection text_encoder;  ///< model.text_encoder
  DurationAdapterOptions adapter;   ///< model.adapter {mode}
};

/// Converters, one per family (each calls reader.finish()).
ModelConfig model_config_from(ConfigReader& reader);
TextEncoderSection text_encoder_from(ConfigReader& reader);
DurationAdapterOptions duration_adapter_from(ConfigReader& reader);

}  // namespace phonemenet
