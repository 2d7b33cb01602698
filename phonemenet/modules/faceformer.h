#pragma once
/// FaceFormer (Fan et al., CVPR'22; reference §3), retrained from scratch on our corpora as an
/// audio-driven baseline of Table 2:
///
///   wave [B, S] ─► AudioFrontend (re-timed to T frames) ─► audio_feature_map Linear(A → d) ─► memory
///   right-shifted deltas [B, T, M] (frame 0 zeros) ─► vertice_map Linear(M → d) + style + PPE(period),
///     dropout ─► `layers` × TransformerDecoderLayer (post-LN, ReLU; biased causal self-attention
///     mask, diagonal alignment memory mask) ─► vertice_map_r Linear(d → M, zero-initialised)
///   ─► deltas [B, T, M] (offsets from the subject's neutral face)
///
/// Style: obj_vector Linear(subjects → d, bias-free) of the subject's one-hot, added to every
/// decoder input token. Deviation from the reference, for consistency between training and
/// inference: the first token is vertice_map(0) + style in both modes (the reference's autoregressive
/// loop starts from the bare style vector while its teacher forcing starts from vertice_map(0) + style).
/// Training: teacher forcing (default) or, with teacher_forcing false, the reference's autoregressive
/// rollout (gradients through the whole rollout). Inference is autoregressive with a KV cache
/// (exactly the reference's full-prefix re-run, since every layer is causal). Loss: MSE over real frames.
/// Presets (reference §3.4): vocaset d 64, period 30; BIWI d 128, period 25; 1 layer, 4 heads, ffn 2d.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <ostream>

#include "phonemenet/modules/audio_frontend.h"
#include "phonemenet/modules/transformer.h"

namespace phonemenet {

struct FaceFormerOptions {
  FaceFormerOptions(int64_t motion_dim = 0, int64_t subjects = 1)
      : motion_dim_(motion_dim), subjects_(subjects) {}
  /// Feed-forward width: ffn, or 2·d_model when ffn is 0.
  int64_t resolved_ffn() const { return ffn_ > 0 ? ffn_ : 2 * d_model_; }
  AudioFrontendOptions frontend;
  /// Width M of one frame of deltas (V·3).
  TORCH_ARG(int64_t, motion_dim);
  /// Rows of the style table (training subjects).
  TORCH_ARG(int64_t, subjects);
  /// Model width d (vocaset 64, BIWI 128).
  TORCH_ARG(int64_t, d_model) = 64;
  /// Decoder layers (1), heads (4; the biased mask has one slope per head), feed-forward (0 = 2·d).
  TORCH_ARG(int64_t, layers) = 1;
  TORCH_ARG(int64_t, heads) = 4;
  TORCH_ARG(int64_t, ffn) = 0;
  /// Dropout in PPE and the decoder layers (0.1).
  TORCH_ARG(double, dropout) = 0.1;
  /// PPE and biased-mask period in frames (30 at 30 fps; BIWI 25).
  TORCH_ARG(int64_t, period) = 30;
  /// Longest sequence in frames.
  TORCH_ARG(int64_t, max_frames) = 3600;
  /// Training scheme: teacher forcing (true) or the reference's autoregressive rollout (false).
  TORCH_ARG(bool, teacher_forcing) = true;
};

class FaceFormerImpl : public torch::nn::Cloneable<FaceFormerImpl> {
 public:
  explicit FaceFormerImpl(FaceFormerOptions options = FaceFormerOptions());
  void reset() override;

  /// Training forward: wave [B, S] (16 kHz, normalised), motion [B, T, M] ground-truth deltas (the
  /// teacher-forcing input; only its shape is used in autoregressive training), subject [B] int64,
  /// frame_lengths [B] int64 (undefined = all T) → predicted deltas [B, T, M].
  torch::Tensor forward(const torch::Tensor& wave, const torch::Tensor& motion, const torch::Tensor& subject,
                        const torch::Tensor& frame_lengths);
  /// Autoregressive inference (KV cache): wave [B, S], frames T, subject [B] → deltas [B, T, M].
  torch::Tensor generate(const torch::Tensor& wave, int64_t frames, const torch::Tensor& subject);
  /// Audio memory [B, T, d] of a wave (front end + audio_feature_map).
  torch::Tensor memory(const torch::Tensor& wave, int64_t frames);
  /// Style vectors [B, 1, d] of subject ids [B].
  torch::Tensor style(const torch::Tensor& subject);

  void pretty_print(std::ostream& stream) const override;

  FaceFormerOptions options;
  AudioFrontend frontend{nullptr};
  torch::nn::Linear audio_feature_map{nullptr}, vertice_map{nullptr}, obj_vector{nullptr},
      vertice_map_r{nullptr};
  torch::nn::ModuleList layers{nullptr};  // TransformerDecoderLayer

 private:
  torch::Tensor rollout(const torch::Tensor& mem, const torch::Tensor& style, int64_t frames);
};
TORCH_MODULE(FaceFormer);

/// MSE over the real frames: pred/target [B, T, M], frame_lengths [B] (undefined = all) → scalar.
torch::Tensor masked_mse(const torch::Tensor& pred, const torch::Tensor& target,
                         const torch::Tensor& frame_lengths);

}  // namespace phonemenet
