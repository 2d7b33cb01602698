#pragma once
/// `model:` sections -> the Options structs of each module family (modules/). One converter per
/// family reads its section strictly (unknown keys, ranges, choices) and fills the family's
/// Options directly; a new module family adds one struct field and one function here.
#include <string>

#include "phonemenet/core/config.h"
#include "phonemenet/modules/audio_frontend.h"
#include "phonemenet/modules/codetalker.h"
#include "phonemenet/modules/duration_adapter.h"
#include "phonemenet/modules/faceformer.h"
#include "phonemenet/modules/phonemenet.h"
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

/// `model.vqvae:` stage-1 sizes. `vertices: 0` (default) = taken from the data (rig / corpus).
struct VqVaeSection {
  VqVaeOptions options;  ///< keys: vertices hidden layers heads mlp face_quan_num code_dim n_embed beta
                         ///< neg_slope dropout codetalker_compat code_projection output_bias max_frames
                         ///< causal lookback
  /// `weights`: a converted stage-1 file (scripts/convert_codetalker.py) used as the frozen stage 1 of
  /// PhonemeNet and CodeTalker instead of a stage-1 run (as given; "" = a stage-1 run).
  std::string weights;
};

/// `model.modulation:` keys global local latent_dim mlp_hidden chunk local_layers local_heads local_ffn
/// dropout posterior (text|motion) local_kl (mean|sum). `subjects` comes from the data (subject table).
struct ModulationSection {
  ModulationOptions options;
};

/// `model:` every model section, plus the top-level keys `mode` (single|multi), `use_vq_prior`,
/// `kl_weight`, `feature_weight`, `reduction` (frame_sum|element_mean).
struct ModelConfig {
  TextEncoderSection text_encoder;  ///< model.text_encoder
  DurationAdapterOptions adapter;   ///< model.adapter {mode}
  VqVaeSection vqvae;               ///< model.vqvae
  AlignerOptions aligner;        ///< model.aligner {d_model layers heads ffn dropout period max_frames band}
  ModulationSection modulation;  ///< model.modulation
  // The audio-driven baselines (converters in config/baseline_config.h; docs/baselines.md).
  AudioFrontendOptions frontend;  ///< model.frontend (FaceFormer's and CodeTalker's speech encoder)
  std::string frontend_weights;   ///< model.frontend.wav2vec2_weights (a file: loaded by the trainer)
  FaceFormerOptions faceformer;   ///< model.faceformer (motion_dim, subjects from the data)
  CodeTalkerOptions codetalker;   ///< model.codetalker (vqvae from the stage-1 run)
  SubjectMode mode = SubjectMode::kSingle;
  bool use_vq_prior = true;
  double kl_weight = 0.001;
  double feature_weight = 1.0;
  LossReduction reduction = LossReduction::kFrameSum;
};

/// Options for PhonemeNet from a model config and the data: `vertices` (V of the deltas) and
/// `subjects` (rows of the subject table). A non-zero model.vqvae.vertices must equal `vertices`
/// (ConfigError naming the key and both numbers).
PhonemeNetOptions phonemenet_options(const ModelConfig& config, int64_t vertices, int64_t subjects);
/// The stage-1 options alone (same vertex rule).
VqVaeOptions vqvae_options(const ModelConfig& config, int64_t vertices);

/// Converters, one per family (each calls reader.finish()).
ModelConfig model_config_from(ConfigReader& reader);
TextEncoderSection text_encoder_from(ConfigReader& reader);
DurationAdapterOptions duration_adapter_from(ConfigReader& reader);
VqVaeSection vqvae_from(ConfigReader& reader);
AlignerOptions aligner_from(ConfigReader& reader);
ModulationSection modulation_from(ConfigReader& reader);

}  // namespace phonemenet
