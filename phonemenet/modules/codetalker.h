#pragma once
/// CodeTalker stage 2 (Xing et al., CVPR'23; reference §2), retrained from scratch on our corpora as
/// an audio-driven baseline of Table 2, on top of the SAME frozen stage-1 VQ-VAE PhonemeNet uses:
///
///   wave [B, S] ─► AudioFrontend (re-timed to T frames) ─► audio_feature_map Linear(A → d) ─► memory
///   right-shifted deltas [B, T, M] ─► vertice_map Linear(M → d) + style + PPE(period), dropout
///     ─► `layers` × TransformerDecoderLayer (biased causal mask, diagonal alignment mask)
///     ─► feat_map Linear(d → F·c, bias-free, zero-initialised) ─► code features [B, T·F, c]
///   ─► autoencoder.quantize (frozen codebook, straight-through) ─► autoencoder.decode ─► deltas [B, T, M]
///
/// Style: learnable_style_emb Embedding(subjects, d), added to every decoder input token; the first
/// token is vertice_map(0) + style in training and inference alike (see faceformer.h).
/// Loss (reference §2.2): motion_weight · MSE(deltas, target) + reg_weight · MSE(features,
/// sg[quantised encoder features of the target]) (the "feature regularisation"; both weights 1.0).
/// Inference is autoregressive: each frame's codes are quantised, the prefix is decoded by the
/// stage-1 decoder and its last frame is fed back (the reference's loop; the decoder part uses a KV
/// cache); the returned deltas are one decode of all frames' codes.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <ostream>

#include "phonemenet/modules/audio_frontend.h"
#include "phonemenet/modules/transformer.h"
#include "phonemenet/modules/vqvae.h"

namespace phonemenet {

struct CodeTalkerOptions {
  explicit CodeTalkerOptions(int64_t subjects = 1) : subjects_(subjects) {}
  /// Feed-forward width: ffn, or 2·d_model when ffn is 0.
  int64_t resolved_ffn() const { return ffn_ > 0 ? ffn_ : 2 * d_model_; }
  /// Width M = V·3 of one frame of deltas.
  int64_t motion_dim() const { return 3 * vqvae.vertices(); }
  AudioFrontendOptions frontend;
  /// The stage-1 model's sizes (vertices give M = V·3; must match the VqVae given to load_vqvae).
  VqVaeOptions vqvae;
  /// Rows of the style table (training subjects).
  TORCH_ARG(int64_t, subjects);
  /// Model width d (reference 1024), decoder layers (vocaset 6, BIWI 12), heads (4), ffn (0 = 2·d).
  TORCH_ARG(int64_t, d_model) = 1024;
  TORCH_ARG(int64_t, layers) = 6;
  TORCH_ARG(int64_t, heads) = 4;
  TORCH_ARG(int64_t, ffn) = 0;
  TORCH_ARG(double, dropout) = 0.1;
  /// PPE and biased-mask period (30; BIWI 25).
  TORCH_ARG(int64_t, period) = 30;
  TORCH_ARG(int64_t, max_frames) = 3600;
  /// Loss weights (reference: 1.0 and 1.0).
  TORCH_ARG(double, motion_weight) = 1.0;
  TORCH_ARG(double, reg_weight) = 1.0;
};

/// What the training forward returns.
struct CodeTalkerOutput {
  torch::Tensor deltas;     ///< [B, T, M] decoded from the quantised predicted codes
  torch::Tensor feat_pred;  ///< [B, T·F, c] predicted code features (before quantisation)
  torch::Tensor feat_gt_q;  ///< [B, T·F, c] quantised encoder features of the target (no gradient)
};

/// Loss terms (scalars): total = motion_weight·motion + reg_weight·reg.
struct CodeTalkerLosses {
  torch::Tensor total, motion, reg;
};

class CodeTalkerImpl : public torch::nn::Cloneable<CodeTalkerImpl> {
 public:
  explicit CodeTalkerImpl(CodeTalkerOptions options = CodeTalkerOptions());
  void reset() override;

  /// Copies the stage-1 weights into `autoencoder` and freezes it. TORCH_CHECK when its sizes differ.
  void load_vqvae(const VqVae& stage1);

  /// Teacher-forced training forward: wave [B, S], motion [B, T, M], subject [B], frame_lengths [B]
  /// (undefined = all T).
  CodeTalkerOutput forward(const torch::Tensor& wave, const torch::Tensor& motion,
                           const torch::Tensor& subject, const torch::Tensor& frame_lengths);
  /// Autoregressive inference: wave [B, S], frames T, subject [B] → deltas [B, T, M].
  torch::Tensor generate(const torch::Tensor& wave, int64_t frames, const torch::Tensor& subject);

  void train(bool on = true) override;
  void pretty_print(std::ostream& stream) const override;

  CodeTalkerOptions options;
  AudioFrontend frontend{nullptr};
  torch::nn::Linear audio_feature_map{nullptr}, vertice_map{nullptr}, feat_map{nullptr};
  torch::nn::Embedding learnable_style_emb{nullptr};
  torch::nn::ModuleList layers{nullptr};  // TransformerDecoderLayer
  VqVae autoencoder{nullptr};             // frozen stage 1

 private:
  torch::Tensor memory(const torch::Tensor& wave, int64_t frames);
  torch::Tensor style(const torch::Tensor& subject);
};
TORCH_MODULE(CodeTalker);

/// The loss of CodeTalkerImpl::forward's output (masked to the real frames).
CodeTalkerLosses codetalker_loss(const CodeTalkerOutput& out, const torch::Tensor& target,
                                 const torch::Tensor& frame_lengths, const CodeTalkerOptions& options);

}  // namespace phonemenet
