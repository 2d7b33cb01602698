#pragma once
/// Audio front ends of the audio-driven baselines (FaceFormer, CodeTalker; reference §2–3, §5.4):
/// speech at 16 kHz (normalised per utterance, formats/audio_input.h) → one feature vector per
/// motion frame.
///
///   AudioFrontend fe(AudioFrontendOptions());                 // kind "logmel"
///   torch::Tensor f = fe->forward(wave, frames);              // [B, frames, fe->out_dim()]
///
/// Kinds (AudioFrontendOptions::kind; an unknown kind is a ConfigError listing these):
///   logmel   80-band log-mel spectrogram at 100 Hz computed in torch (Hann-windowed DFT as a matmul
///            with a fixed basis, HTK mel filterbank, log(mel + 1e-6)), LayerNorm over the bands, a
///            small trainable Conv1d + GELU stack, then linear re-timing (interpolation with aligned
///            corners, as the references re-time wav2vec 2.0 features) to the motion frame count.
///            Trainable from scratch: the in-repo baselines use it (no pretrained weights here).
///   wav2vec2 wav2vec 2.0 (modules/wav2vec2.h, Hugging Face layout, base sizes by default) with the
///            baselines' re-timing between the CNN and the feature projection: forward(wave, frames)
///            → [B, frames, 768]. The CNN is frozen, projection + transformer are trainable (as both
///            baselines do). The module starts from random weights; the caller loads converted
///            weights (model.frontend.wav2vec2_weights, scripts/convert_wav2vec2.py) with
///            load_wav2vec2_weights() unless `wav2vec2_init` is "random" (train/speech_family.cpp does
///            both; modules read no files and their options hold no paths).
///
/// Batches: wave rows are padded with zeros to S samples; the features of a padded row are those of
/// its padded wave (the baselines train with batch size 1, as the references do).
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "phonemenet/modules/wav2vec2.h"

namespace phonemenet {

struct AudioFrontendOptions {
  /// logmel (see the file comment).
  TORCH_ARG(std::string, kind) = "logmel";
  /// Input rate in Hz (16000).
  TORCH_ARG(int64_t, sample_rate) = 16000;
  /// logmel: DFT size and window length in samples (400 = 25 ms).
  TORCH_ARG(int64_t, n_fft) = 400;
  /// logmel: hop in samples (160 = 10 ms, i.e. 100 Hz).
  TORCH_ARG(int64_t, hop) = 160;
  /// logmel: mel bands (80) and their frequency range in Hz (0 .. sample_rate / 2 when f_max is 0).
  TORCH_ARG(int64_t, n_mels) = 80;
  TORCH_ARG(double, f_min) = 0.0;
  TORCH_ARG(double, f_max) = 0.0;
  /// logmel: width of the conv stack = out_dim (128).
  TORCH_ARG(int64_t, channels) = 128;
  /// logmel: Conv1d layers (2), odd kernel (3).
  TORCH_ARG(int64_t, conv_layers) = 2;
  TORCH_ARG(int64_t, kernel) = 3;
  /// logmel: dropout after each conv block (0.1).
  TORCH_ARG(double, dropout) = 0.1;
  /// wav2vec2: sizes and regularisation of the encoder (base by default).
  TORCH_ARG(Wav2Vec2Options, wav2vec2) = Wav2Vec2Options();
  /// wav2vec2: "weights" (the trainer loads the converted weights named by the config's
  /// model.frontend.wav2vec2_weights; required) or "random" (explicit random init, warned).
  TORCH_ARG(std::string, wav2vec2_init) = "weights";
};

/// The kinds AudioFrontendOptions::kind accepts.
const std::vector<std::string>& audio_frontend_kinds();

/// HTK mel filterbank [n_freqs, n_mels] float32 (triangles on the HTK mel scale 2595·log10(1 + f/700),
/// no area normalisation; torchaudio's melscale_fbanks with norm=None, mel_scale="htk").
torch::Tensor mel_filterbank(int64_t n_freqs, double f_min, double f_max, int64_t n_mels,
                             int64_t sample_rate);

/// The log-mel spectrogram alone: wave [B, S] float32 → [B, 1 + S / hop, n_mels] float32
/// (centered frames, reflect padding of n_fft / 2; zero padding for waves shorter than that),
/// power spectrum, log(mel + 1e-6).
class LogMelImpl : public torch::nn::Cloneable<LogMelImpl> {
 public:
  explicit LogMelImpl(AudioFrontendOptions options = AudioFrontendOptions());
  void reset() override;
  torch::Tensor forward(const torch::Tensor& wave);
  AudioFrontendOptions options;
  torch::Tensor dft_real, dft_imag;  ///< [n_fft, n_fft/2 + 1] windowed DFT basis (buffers)
  torch::Tensor filterbank;          ///< [n_fft/2 + 1, n_mels] (buffer)
};
TORCH_MODULE(LogMel);

class AudioFrontendImpl : public torch::nn::Cloneable<AudioFrontendImpl> {
 public:
  /// Throws ConfigError for an unknown kind (listing the known ones).
  explicit AudioFrontendImpl(AudioFrontendOptions options = AudioFrontendOptions());
  void reset() override;
  /// wave [B, S] float32 at 16 kHz (normalised), frames ≥ 1 → [B, frames, out_dim()].
  torch::Tensor forward(const torch::Tensor& wave, int64_t frames);
  /// Feature width per frame.
  int64_t out_dim() const;

  AudioFrontendOptions options;
  LogMel logmel{nullptr};                // logmel
  torch::nn::LayerNorm norm{nullptr};    // logmel
  torch::nn::ModuleList convs{nullptr};  // logmel: Conv1d
  Wav2Vec2 wav2vec2{nullptr};            // wav2vec2 (CNN frozen)
};
TORCH_MODULE(AudioFrontend);

}  // namespace phonemenet
