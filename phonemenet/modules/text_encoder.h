#pragma once
/// FastSpeech 2 text encoder and duration predictor in the SpeechBrain layout
/// (speechbrain/tts-fastspeech2-ljspeech; facts in shared/reference/text_frontend.md §1.2).
///
///   tokens [B, S] int64 ──► Embedding ──► + sinusoidal PE ──► × mask
///        ──► 4 × pre-LN FFT block [LN → MHA (2 heads) → +res → LN → conv k9 → ReLU → conv k1 → +res]
///        ──► LN ──► × mask ──► hidden [B, S, 384]
///   hidden ──► duration predictor [conv k3 → ReLU → LN → dropout] × 2 → Linear(384 → 1)
///        ──► log-domain durations log1p(d) in mel frames (22050 Hz, hop 256).
///
/// Parameter names equal the SpeechBrain checkpoint keys (`encPreNet.token_embedding.Embedding.weight`,
/// `encoder.layers.0.self_att.att.in_proj_weight`, ..., `durPred.linear.w.bias`), so a converted
/// checkpoint (scripts/convert_speechbrain_fastspeech2.py) loads by name with load_named_tensors().
/// The positional table is recomputed, not stored (SpeechBrain's `...pe` buffer is dropped).
///
/// Differences from SpeechBrain, all of which leave single-sequence (B = 1) outputs unchanged:
/// - "same" convolutions reflect at each sequence's own end (lengths), so padding never reaches the
///   valid positions of a batch (SpeechBrain mixes the masks of batch items, see §1.2);
/// - a sequence shorter than the reflect padding (k = 9 needs ≥ 5 tokens) continues the reflection
///   periodically (for length 1 it repeats the token) where SpeechBrain raises.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

#include "phonemenet/modules/functional.h"  // sinusoidal_positions, reflect_pad_time (moved there)

namespace phonemenet {

/// Sizes of the encoder and its duration predictor. Defaults are SpeechBrain's LJSpeech recipe.
struct TextEncoderOptions {
  explicit TextEncoderOptions(int64_t vocab_size = 42) : vocab_size_(vocab_size) {}
  /// Rows of the token embedding (42 SpeechBrain symbols, 78 ESPnet symbols).
  TORCH_ARG(int64_t, vocab_size);
  /// Token id of padding ("@@" = 0); that embedding row starts at zero and gets no gradient.
  TORCH_ARG(int64_t, padding_idx) = 0;
  /// Model width C (384).
  TORCH_ARG(int64_t, d_model) = 384;
  /// Number of FFT blocks (4).
  TORCH_ARG(int64_t, layers) = 4;
  /// Attention heads (2); must divide d_model.
  TORCH_ARG(int64_t, heads) = 2;
  /// Hidden channels of the convolutional feed-forward network (1024).
  TORCH_ARG(int64_t, ffn_dim) = 1024;
  /// Kernel sizes of the two FFN convolutions ({9, 1}); odd.
  TORCH_ARG(std::vector<int64_t>, ffn_kernels) = std::vector<int64_t>{9, 1};
  /// Dropout after attention, after the FFN and on the attention weights (0.2).
  TORCH_ARG(double, dropout) = 0.2;
  /// LayerNorm epsilon inside the encoder (1e-6).
  TORCH_ARG(double, norm_eps) = 1e-6;
  /// Kernel size of the duration predictor's convolutions (3); odd.
  TORCH_ARG(int64_t, duration_kernel) = 3;
  /// Dropout inside the duration predictor (0.5).
  TORCH_ARG(double, duration_dropout) = 0.5;
  /// LayerNorm epsilon inside the duration predictor (1e-5).
  TORCH_ARG(double, duration_norm_eps) = 1e-5;
};

/// What the encoder returns.
struct TextEncoderOutput {
  torch::Tensor hidden;         ///< [B, S, C] float32 phoneme embeddings; exactly 0 at padding
  torch::Tensor mask;           ///< [B, S] bool, true at real tokens (s < phone_lengths[b])
  torch::Tensor log_durations;  ///< [B, S] float32 log1p(mel frames); 0 at padding (undefined from encode())
};

/// Inverts the predictor's log domain the way SpeechBrain does at inference:
/// clamp(expm1(x), min = 0), in mel frames (float, same shape).
torch::Tensor log_durations_to_mel_frames(const torch::Tensor& log_durations);

/// Mel-frame durations [S] (float, hop/sample_rate seconds each) → video frames [S] int64 at `fps`
/// by rounding cumulative boundaries (text_frontend.md §1.6): c_k = Σ_{j≤k} d_j,
/// D_k = round(fps·c_k·hop/sr) − round(fps·c_{k−1}·hop/sr), round half away from zero.
/// The sum is round(fps · total seconds); single phones may get 0 frames.
torch::Tensor mel_frames_to_video_frames(const torch::Tensor& mel_frames, double fps,
                                         double sample_rate = 22050, double hop_length = 256);

// ------------------------------------------------------------------------------------------
// Building blocks. Their names reproduce the SpeechBrain wrappers (Conv1d → `.conv.`,
// LayerNorm → `.norm.`, Linear → `.w.`, Embedding → `.Embedding.`).
namespace text_encoder_detail {

/// `<name>.conv` : Conv1d over [B, T, C] with reflect "same" padding per sequence.
class SbConv1dImpl : public torch::nn::Cloneable<SbConv1dImpl> {
 public:
  SbConv1dImpl(int64_t in_channels, int64_t out_channels, int64_t kernel);
  void reset() override;
  /// x [B, T, C_in], lengths [B] → [B, T, C_out].
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& lengths);
  int64_t in_channels, out_channels, kernel;
  torch::nn::Conv1d conv{nullptr};
};
TORCH_MODULE(SbConv1d);

/// `<name>.norm` : LayerNorm over the last dimension.
class SbLayerNormImpl : public torch::nn::Cloneable<SbLayerNormImpl> {
 public:
  SbLayerNormImpl(int64_t channels, double eps);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x) { return norm(x); }
  int64_t channels;
  double eps;
  torch::nn::LayerNorm norm{nullptr};
};
TORCH_MODULE(SbLayerNorm);

/// `<name>.w` : Linear.
class SbLinearImpl : public torch::nn::Cloneable<SbLinearImpl> {
 public:
  SbLinearImpl(int64_t in_features, int64_t out_features);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x) { return w(x); }
  int64_t in_features, out_features;
  torch::nn::Linear w{nullptr};
};
TORCH_MODULE(SbLinear);

/// `<name>.Embedding` : token embedding.
class SbEmbeddingImpl : public torch::nn::Cloneable<SbEmbeddingImpl> {
 public:
  SbEmbeddingImpl(int64_t vocab_size, int64_t channels, int64_t padding_idx);
  void reset() override;
  /// tokens [B, S] int64 → [B, S, C].
  torch::Tensor forward(const torch::Tensor& tokens) { return Embedding(tokens); }
  int64_t vocab_size, channels, padding_idx;
  torch::nn::Embedding Embedding{nullptr};  // NOLINT: named after the checkpoint key
};
TORCH_MODULE(SbEmbedding);

/// `encPreNet` : `token_embedding`.
class EncoderPreNetImpl : public torch::nn::Cloneable<EncoderPreNetImpl> {
 public:
  EncoderPreNetImpl(int64_t vocab_size, int64_t channels, int64_t padding_idx);
  void reset() override;
  /// tokens [B, S] int64 → [B, S, C].
  torch::Tensor forward(const torch::Tensor& tokens) { return token_embedding(tokens); }
  int64_t vocab_size, channels, padding_idx;
  SbEmbedding token_embedding{nullptr};
};
TORCH_MODULE(EncoderPreNet);

/// `att` : packed multi-head attention with torch.nn.MultiheadAttention's parameter layout
/// (in_proj_weight [3C, C] rows q|k|v, in_proj_bias [3C], out_proj.{weight, bias}).
class PackedAttentionImpl : public torch::nn::Cloneable<PackedAttentionImpl> {
 public:
  PackedAttentionImpl(int64_t channels, int64_t heads, double dropout);
  void reset() override;
  /// Self-attention: x [B, S, C], key_padding [B, S] bool (true = ignore key) → [B, S, C].
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& key_padding);
  int64_t channels, heads;
  double dropout;
  torch::Tensor in_proj_weight, in_proj_bias;
  torch::nn::Linear out_proj{nullptr};
};
TORCH_MODULE(PackedAttention);

/// `self_att` : `att`.
class SbSelfAttentionImpl : public torch::nn::Cloneable<SbSelfAttentionImpl> {
 public:
  SbSelfAttentionImpl(int64_t channels, int64_t heads, double dropout);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& key_padding) {
    return att(x, key_padding);
  }
  int64_t channels, heads;
  double dropout;
  PackedAttention att{nullptr};
};
TORCH_MODULE(SbSelfAttention);

/// `encoder.layers.<i>` : one pre-LN FFT block (`self_att.att`, `pos_ffn.{0,2}.conv`, `norm1/2.norm`).
class FftBlockImpl : public torch::nn::Cloneable<FftBlockImpl> {
 public:
  explicit FftBlockImpl(const TextEncoderOptions& options);
  void reset() override;
  /// x [B, S, C], lengths [B], key_padding [B, S] bool (true at padding) → [B, S, C].
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& lengths,
                        const torch::Tensor& key_padding);
  TextEncoderOptions options;
  SbSelfAttention self_att{nullptr};
  torch::nn::ModuleList pos_ffn{nullptr};  // SbConv1d k9, ReLU, SbConv1d k1 (accessed by index: clone-safe)
  SbLayerNorm norm1{nullptr}, norm2{nullptr};
};
TORCH_MODULE(FftBlock);

/// `encoder` : `layers.<i>` + final `norm`.
class TransformerStackImpl : public torch::nn::Cloneable<TransformerStackImpl> {
 public:
  explicit TransformerStackImpl(const TextEncoderOptions& options);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& lengths,
                        const torch::Tensor& key_padding);
  TextEncoderOptions options;
  torch::nn::ModuleList layers{nullptr};
  SbLayerNorm norm{nullptr};
};
TORCH_MODULE(TransformerStack);

}  // namespace text_encoder_detail

/// Sizes of the duration predictor.
struct DurationPredictorOptions {
  explicit DurationPredictorOptions(int64_t channels = 384) : channels_(channels) {}
  /// Input and hidden channels (384).
  TORCH_ARG(int64_t, channels);
  /// Convolution kernel size (3); odd.
  TORCH_ARG(int64_t, kernel) = 3;
  /// Dropout after each LayerNorm (0.5).
  TORCH_ARG(double, dropout) = 0.5;
  /// LayerNorm epsilon (1e-5).
  TORCH_ARG(double, norm_eps) = 1e-5;
};

/// SpeechBrain's DurationPredictor (`conv1/conv2.conv`, `ln1/ln2.norm`, `linear.w`).
class DurationPredictorImpl : public torch::nn::Cloneable<DurationPredictorImpl> {
 public:
  explicit DurationPredictorImpl(DurationPredictorOptions options = DurationPredictorOptions());
  void reset() override;
  /// hidden [B, S, C], mask [B, S] bool (true at real tokens) → log1p(mel frames) [B, S], 0 at padding.
  torch::Tensor forward(const torch::Tensor& hidden, const torch::Tensor& mask);
  void pretty_print(std::ostream& stream) const override;
  DurationPredictorOptions options;
  text_encoder_detail::SbConv1d conv1{nullptr}, conv2{nullptr};
  text_encoder_detail::SbLayerNorm ln1{nullptr}, ln2{nullptr};
  text_encoder_detail::SbLinear linear{nullptr};
};
TORCH_MODULE(DurationPredictor);

/// The encoder (`encPreNet`, `encoder`) plus the duration predictor (`durPred`).
class TextEncoderImpl : public torch::nn::Cloneable<TextEncoderImpl> {
 public:
  explicit TextEncoderImpl(TextEncoderOptions options = TextEncoderOptions());
  void reset() override;

  /// tokens [B, S] int64 ids in [0, vocab_size) (pad with padding_idx), phone_lengths [B] int64 in
  /// 1..S (any device) → hidden, mask and log durations. Valid outputs of item b do not depend on
  /// tokens at s ≥ phone_lengths[b] nor on the other items. Run with eval() (and NoGradGuard) for
  /// inference.
  TextEncoderOutput forward(const torch::Tensor& tokens, const torch::Tensor& phone_lengths);
  /// Same without the duration predictor (log_durations stays undefined).
  TextEncoderOutput encode(const torch::Tensor& tokens, const torch::Tensor& phone_lengths);

  /// Frozen: every parameter stops requiring grad and the module stays in eval mode (dropout off)
  /// even when a parent calls train(). Unfreezing restores requires_grad (mode follows train()).
  void set_frozen(bool frozen);
  bool frozen() const { return frozen_; }
  void train(bool on = true) override;

  void pretty_print(std::ostream& stream) const override;

  TextEncoderOptions options;
  text_encoder_detail::EncoderPreNet pre_net{nullptr};     // encPreNet
  text_encoder_detail::TransformerStack encoder{nullptr};  // encoder
  DurationPredictor duration_predictor{nullptr};           // durPred

 private:
  bool frozen_ = false;
};
TORCH_MODULE(TextEncoder);

/// The SpeechBrain FastSpeech 2 checkpoint keys of the token embedding, `layers` FFT blocks, the final
/// encoder norm and the duration predictor, in TextEncoder's named_parameters() order (4 layers: 61
/// keys). The recomputable `sinusoidal_positional_embed_encoder.pe` buffer is not among them.
std::vector<std::string> speechbrain_encoder_keys(int64_t layers = 4);

}  // namespace phonemenet
