#pragma once
/// FastSpeech 2 as a text-to-speech model, for pretraining the phoneme encoder PhonemeNet freezes
/// (paper §3.2–3.3; `phonemenet pretrain encoder`, train/pretrain_encoder.h). Its encoder and
/// duration predictor ARE a TextEncoder (modules/text_encoder.h), so the pretrained part is written
/// with TextEncoder's own names (`encPreNet.*`, `encoder.*`, `durPred.*`) and loads into
/// `model.text_encoder.weights` unchanged.
///
///   tokens [B, S] ──► TextEncoder ──► hidden [B, S, C] ──► durPred ──► log1p(d) [B, S] (SpeechBrain mel
///                                       │                                 frames, 22050 Hz / hop 256)
///                                       + spkEmbed(voice)
///                                       ├─► pitchPred  ──► pitch [B, S]   (per phone, normalised log F0)
///                                       ├─► energyPred ──► energy [B, S]  (per phone, normalised log energy)
///                                       + pitchEmbed(p) + energyEmbed(e)  (targets in training, predictions
///                                       │                                  otherwise; Conv1d 1 → C, k 3)
///   length regulator: phone s repeated frames[b, s] times ──► [B, T, C] + sinusoidal positions
///        ──► decoder (FFT blocks of the encoder's sizes, `decoder_layers` of them) ──► linear ──► mel [B, T,
///        n_mels]
///
/// The voice embedding is added after the encoder and after durPred, so the encoder and the duration
/// predictor that PhonemeNet takes see no voice: they are shared by every voice (the duration predictor
/// learns the voices' mean timing). Pitch and energy are predicted per phone (SpeechBrain's choice;
/// the original paper predicts them per frame). No postnet: the mel is a training target here, not
/// something to vocode.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <ostream>

#include "phonemenet/modules/text_encoder.h"

namespace phonemenet {

struct FastSpeech2Options {
  explicit FastSpeech2Options(TextEncoderOptions encoder = TextEncoderOptions())
      : encoder_(std::move(encoder)) {}
  /// The encoder and duration predictor (the part `encoder.safetensors` holds).
  TORCH_ARG(TextEncoderOptions, encoder);
  /// Rows of the voice embedding (≥ 1).
  TORCH_ARG(int64_t, voices) = 1;
  /// Mel bands of the output (80).
  TORCH_ARG(int64_t, n_mels) = 80;
  /// FFT blocks of the mel decoder (4, SpeechBrain); width, heads, FFN as the encoder's.
  TORCH_ARG(int64_t, decoder_layers) = 4;
  /// Kernel and dropout of the pitch and energy predictors (3, 0.5).
  TORCH_ARG(int64_t, variance_kernel) = 3;
  TORCH_ARG(double, variance_dropout) = 0.5;
};

struct FastSpeech2Output {
  torch::Tensor mel;            ///< [B, T, n_mels] float32, 0 past each item's frames
  torch::Tensor frame_mask;     ///< [B, T] bool, true on real frames (t < Σ_s frames[b, s])
  torch::Tensor phone_mask;     ///< [B, S] bool
  torch::Tensor log_durations;  ///< [B, S] durPred output, log1p(SpeechBrain mel frames); 0 at padding
  torch::Tensor pitch;          ///< [B, S] predicted per-phone pitch; 0 at padding
  torch::Tensor energy;         ///< [B, S] predicted per-phone energy; 0 at padding
};

class FastSpeech2Impl : public torch::nn::Cloneable<FastSpeech2Impl> {
 public:
  explicit FastSpeech2Impl(FastSpeech2Options options = FastSpeech2Options());
  void reset() override;

  /// tokens [B, S] int64, phone_lengths [B] int64 (1..S), frames [B, S] int64 ≥ 0 (decoder frames per
  /// phone; 0 past the end; every row sums to ≥ 1), voice [B] int64 in [0, voices). pitch / energy:
  /// [B, S] per-phone targets fed to the embeddings (teacher forcing), or undefined to feed the
  /// predictions. Any device (the module's).
  FastSpeech2Output forward(const torch::Tensor& tokens, const torch::Tensor& phone_lengths,
                            const torch::Tensor& frames, const torch::Tensor& voice,
                            const torch::Tensor& pitch = {}, const torch::Tensor& energy = {});

  void pretty_print(std::ostream& stream) const override;

  FastSpeech2Options options;
  TextEncoder text_encoder{nullptr};        // registered as "text_encoder"; its own names are SpeechBrain's
  torch::nn::Embedding spk_embed{nullptr};  // spkEmbed
  DurationPredictor pitch_pred{nullptr}, energy_pred{nullptr};                // pitchPred, energyPred
  text_encoder_detail::SbConv1d pitch_embed{nullptr}, energy_embed{nullptr};  // pitchEmbed, energyEmbed
  text_encoder_detail::TransformerStack decoder{nullptr};                     // decoder
  text_encoder_detail::SbLinear linear{nullptr};                              // linear (C → n_mels)
};
TORCH_MODULE(FastSpeech2);

/// Length regulator: x [B, S, C], frames [B, S] int64 ≥ 0 → [B, T, C] with row s of item b repeated
/// frames[b, s] times, T = max_b Σ_s frames[b, s] (≥ 1), zeros past each item's total.
torch::Tensor regulate_length(const torch::Tensor& x, const torch::Tensor& frames);

}  // namespace phonemenet
