#pragma once
/// Config of the audio-driven baselines (FaceFormer, CodeTalker stage 2; docs/baselines.md):
///
///   model:
///     frontend:   {kind: logmel, n_fft: 400, hop: 160, n_mels: 80, f_min: 0, f_max: 0, channels: 128,
///                  conv_layers: 2, kernel: 3, dropout: 0.1,
///                  # kind: wav2vec2 (base sizes, CNN frozen):
///                  wav2vec2_weights: FILE.safetensors, wav2vec2_init: weights|random,
///                  wav2vec2_mask_time_prob: 0.05, wav2vec2_layerdrop: 0.1}
///     faceformer: {preset: none|vocaset|biwi, d_model, layers, heads, ffn, dropout, period, max_frames,
///                  teacher_forcing}
///     codetalker: {preset: none|vocaset|biwi, d_model, layers, heads, ffn, dropout, period, max_frames,
///                  motion_weight, reg_weight}
///   train:
///     faceformer: {...stage keys...}   # defaults: Adam 1e-4, constant, batch 1 (the references)
///     codetalker: {...}
///
/// The sections are read with the rest of the experiment, once: model_config_from fills
/// ModelConfig::frontend / faceformer / codetalker with these converters and train_config_from
/// fills TrainConfig::faceformer / codetalker.
#include <cstdint>

#include "phonemenet/config/model_config.h"
#include "phonemenet/core/config.h"
#include "phonemenet/modules/audio_frontend.h"
#include "phonemenet/modules/codetalker.h"
#include "phonemenet/modules/faceformer.h"

namespace phonemenet {

/// Options with the data filled in: `motion_dim` = V·3, `subjects` rows of the style table.
FaceFormerOptions faceformer_options(const ModelConfig& config, int64_t motion_dim, int64_t subjects);
CodeTalkerOptions codetalker_options(const ModelConfig& config, const VqVaeOptions& stage1, int64_t subjects);

/// Section converters (each calls reader.finish()).
AudioFrontendOptions audio_frontend_from(ConfigReader& reader, std::string& wav2vec2_weights);
FaceFormerOptions faceformer_from(ConfigReader& reader);
CodeTalkerOptions codetalker_from(ConfigReader& reader);

}  // namespace phonemenet
