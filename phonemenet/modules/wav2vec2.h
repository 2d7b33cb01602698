#pragma once
/// wav2vec 2.0 speech encoder in the Hugging Face `Wav2Vec2Model` layout ("group" feature-extractor
/// norm, post-LN encoder: wav2vec2-base / base-960h, which FaceFormer and CodeTalker use; facts in
/// shared/reference/codetalker_faceformer.md §2.1, §3.4, §5.4 and §7).
///
///   wave [B, S] float32, 16 kHz, normalised (zero mean, unit variance per utterance)
///     ─► feature_extractor: 7 × [Conv1d (no bias) ─► (layer 0 only: GroupNorm, one group per channel)
///        ─► GELU]  kernels/strides (10,5) (3,2)×4 (2,2)×2: 320 samples per frame (50 Hz), receptive
///        field 400 samples ─► CNN features [B, T', 512]
///     ─► [re-timing, forward(wave, frames) only: linear interpolation along time, align_corners,
///        from T' to `frames` — inserted here, between the CNN and the projection, as both baselines do]
///     ─► feature_projection: LayerNorm(512) ─► Linear(512 → 768) ─► dropout
///     ─► [training only: SpecAugment time masking, masked frames replaced by `masked_spec_embed`]
///     ─► encoder: + pos_conv_embed (Conv1d k128, 16 groups, weight norm over dim 2, padding 64,
///        last frame removed (even kernel), GELU) ─► LayerNorm ─► dropout
///        ─► 12 × post-LN layer [x = LN(x + drop(MHA(x)));  x = LN'(x + FFN(x))],
///           MHA 12 heads over 768 (separate q/k/v/out projections), FFN 768 → 3072 → GELU → 768
///     ─► hidden [B, T, 768]
///
/// Parameter names are the Hugging Face state-dict keys (`feature_extractor.conv_layers.0.conv.weight`,
/// `feature_extractor.conv_layers.0.layer_norm.weight`, `feature_projection.projection.weight`,
/// `encoder.pos_conv_embed.conv.weight_g` / `weight_v`, `encoder.layers.3.attention.q_proj.weight`,
/// `encoder.layers.3.feed_forward.intermediate_dense.weight`, `encoder.layers.3.final_layer_norm.bias`,
/// `masked_spec_embed`, ...), so a checkpoint converted by scripts/convert_wav2vec2.py (Hugging Face
/// or torchaudio) loads 1:1 with load_wav2vec2_weights().
///
/// Batches: every item must have the same number of samples (the "group"-norm models take no
/// attention mask; pad or run utterances one at a time). GELU is the exact (erf) form.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <ostream>
#include <string>
#include <utility>
#include <vector>

namespace phonemenet {

/// One layer of the convolutional feature extractor.
struct Wav2Vec2ConvLayer {
  int64_t channels;  ///< output channels (512 in base)
  int64_t kernel;    ///< kernel size in input frames
  int64_t stride;    ///< stride in input frames
  bool operator==(const Wav2Vec2ConvLayer& o) const {
    return channels == o.channels && kernel == o.kernel && stride == o.stride;
  }
};

/// The wav2vec2-base conv stack: (512,10,5), (512,3,2)×4, (512,2,2)×2.
std::vector<Wav2Vec2ConvLayer> wav2vec2_base_conv_layers();

/// Sizes and regularisation. Defaults are wav2vec2-base (Hugging Face config of wav2vec2-base-960h;
/// torchaudio `wav2vec2_base()`); dropouts act in train() mode only.
struct Wav2Vec2Options {
  /// Feature-extractor layers (base: 7 layers, 320 samples per frame). The first layer has GroupNorm.
  TORCH_ARG(std::vector<Wav2Vec2ConvLayer>, conv_layers) = wav2vec2_base_conv_layers();
  /// Bias in the feature-extractor convolutions (false in base).
  TORCH_ARG(bool, conv_bias) = false;
  /// Encoder width (768).
  TORCH_ARG(int64_t, hidden) = 768;
  /// Encoder layers (12).
  TORCH_ARG(int64_t, layers) = 12;
  /// Attention heads (12); must divide hidden.
  TORCH_ARG(int64_t, heads) = 12;
  /// Feed-forward width (3072).
  TORCH_ARG(int64_t, ffn_dim) = 3072;
  /// Kernel of the convolutional positional embedding (128); an even kernel drops one output frame.
  TORCH_ARG(int64_t, pos_conv_kernel) = 128;
  /// Groups of the positional convolution (16); must divide hidden.
  TORCH_ARG(int64_t, pos_conv_groups) = 16;
  /// Epsilon of every LayerNorm and of the GroupNorm (1e-5).
  TORCH_ARG(double, norm_eps) = 1e-5;
  /// Dropout after the feature projection (0.1).
  TORCH_ARG(double, feat_proj_dropout) = 0.1;
  /// Dropout after the positional add, after attention and after the FFN (0.1).
  TORCH_ARG(double, hidden_dropout) = 0.1;
  /// Dropout on the attention weights (0.1).
  TORCH_ARG(double, attention_dropout) = 0.1;
  /// Dropout inside the FFN, after GELU (0.1).
  TORCH_ARG(double, activation_dropout) = 0.1;
  /// Probability of skipping a whole encoder layer while training (LayerDrop, 0.1).
  TORCH_ARG(double, layerdrop) = 0.1;
  /// SpecAugment time masking while training: expected fraction of frames starting a span (0.05);
  /// 0 switches it off.
  TORCH_ARG(double, mask_time_prob) = 0.05;
  /// Length of each masked span in frames (10).
  TORCH_ARG(int64_t, mask_time_length) = 10;
  /// Minimum number of spans per utterance when masking (2), as far as the length allows.
  TORCH_ARG(int64_t, mask_time_min_masks) = 2;
};

namespace wav2vec2_detail {

/// `feature_extractor.conv_layers.<i>`: `conv` (+ `layer_norm`, a GroupNorm, on layer 0) + GELU.
class ConvLayerImpl : public torch::nn::Cloneable<ConvLayerImpl> {
 public:
  ConvLayerImpl(int64_t in_channels, Wav2Vec2ConvLayer layer, bool bias, bool group_norm, double eps);
  void reset() override;
  /// x [B, C_in, L] → [B, C_out, (L − kernel) / stride + 1].
  torch::Tensor forward(const torch::Tensor& x);
  int64_t in_channels;
  Wav2Vec2ConvLayer layer;
  bool bias, group_norm;
  double eps;
  torch::nn::Conv1d conv{nullptr};
  torch::nn::GroupNorm layer_norm{nullptr};
};
TORCH_MODULE(ConvLayer);

/// `feature_extractor`: `conv_layers.<i>`.
class FeatureExtractorImpl : public torch::nn::Cloneable<FeatureExtractorImpl> {
 public:
  explicit FeatureExtractorImpl(const Wav2Vec2Options& options);
  void reset() override;
  /// wave [B, S] → CNN features [B, T', C] (channels last), T' = feature_frames(S).
  torch::Tensor forward(const torch::Tensor& wave);
  Wav2Vec2Options options;
  torch::nn::ModuleList conv_layers{nullptr};
};
TORCH_MODULE(FeatureExtractor);

/// `feature_projection`: `layer_norm` + `projection` (+ dropout).
class FeatureProjectionImpl : public torch::nn::Cloneable<FeatureProjectionImpl> {
 public:
  explicit FeatureProjectionImpl(const Wav2Vec2Options& options);
  void reset() override;
  /// features [B, T, C_cnn] → [B, T, hidden].
  torch::Tensor forward(const torch::Tensor& features);
  Wav2Vec2Options options;
  torch::nn::LayerNorm layer_norm{nullptr};
  torch::nn::Linear projection{nullptr};
};
TORCH_MODULE(FeatureProjection);

/// `encoder.pos_conv_embed.conv`: grouped Conv1d whose weight is weight_g · weight_v / ‖weight_v‖,
/// the norm taken per kernel tap (over output and input channels, i.e. weight norm with dim = 2).
/// weight_g [1, 1, K], weight_v [C, C / groups, K], bias [C].
class WeightNormConv1dImpl : public torch::nn::Cloneable<WeightNormConv1dImpl> {
 public:
  WeightNormConv1dImpl(int64_t channels, int64_t kernel, int64_t groups);
  void reset() override;
  /// The effective convolution weight [C, C / groups, K].
  torch::Tensor weight() const;
  /// xt [B, C, T] → [B, C, T + 1] for an even kernel, [B, C, T] for an odd one (padding K / 2).
  torch::Tensor forward(const torch::Tensor& xt);
  int64_t channels, kernel, groups;
  torch::Tensor weight_g, weight_v, bias;
};
TORCH_MODULE(WeightNormConv1d);

/// `encoder.pos_conv_embed`: `conv`, then the extra frame of an even kernel is removed, then GELU.
class PositionalConvImpl : public torch::nn::Cloneable<PositionalConvImpl> {
 public:
  explicit PositionalConvImpl(const Wav2Vec2Options& options);
  void reset() override;
  /// x [B, T, hidden] → positional term [B, T, hidden].
  torch::Tensor forward(const torch::Tensor& x);
  Wav2Vec2Options options;
  WeightNormConv1d conv{nullptr};
};
TORCH_MODULE(PositionalConv);

/// `encoder.layers.<i>.attention`: `q_proj`, `k_proj`, `v_proj`, `out_proj`; scale 1/√head_dim.
class SelfAttentionImpl : public torch::nn::Cloneable<SelfAttentionImpl> {
 public:
  explicit SelfAttentionImpl(const Wav2Vec2Options& options);
  void reset() override;
  /// x [B, T, hidden] → [B, T, hidden] (no mask: every frame sees every frame).
  torch::Tensor forward(const torch::Tensor& x);
  Wav2Vec2Options options;
  torch::nn::Linear q_proj{nullptr}, k_proj{nullptr}, v_proj{nullptr}, out_proj{nullptr};
};
TORCH_MODULE(SelfAttention);

/// `encoder.layers.<i>.feed_forward`: `intermediate_dense` ─► GELU ─► dropout ─► `output_dense` ─► dropout.
class FeedForwardImpl : public torch::nn::Cloneable<FeedForwardImpl> {
 public:
  explicit FeedForwardImpl(const Wav2Vec2Options& options);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x);
  Wav2Vec2Options options;
  torch::nn::Linear intermediate_dense{nullptr}, output_dense{nullptr};
};
TORCH_MODULE(FeedForward);

/// `encoder.layers.<i>`: post-LN block (`attention`, `layer_norm`, `feed_forward`, `final_layer_norm`).
class EncoderLayerImpl : public torch::nn::Cloneable<EncoderLayerImpl> {
 public:
  explicit EncoderLayerImpl(const Wav2Vec2Options& options);
  void reset() override;
  /// x [B, T, hidden] → [B, T, hidden].
  torch::Tensor forward(const torch::Tensor& x);
  Wav2Vec2Options options;
  SelfAttention attention{nullptr};
  torch::nn::LayerNorm layer_norm{nullptr};
  FeedForward feed_forward{nullptr};
  torch::nn::LayerNorm final_layer_norm{nullptr};
};
TORCH_MODULE(EncoderLayer);

/// `encoder`: `pos_conv_embed`, `layer_norm`, `layers.<i>` (LayerDrop while training).
class EncoderImpl : public torch::nn::Cloneable<EncoderImpl> {
 public:
  explicit EncoderImpl(const Wav2Vec2Options& options);
  void reset() override;
  /// x [B, T, hidden] (projected features) → [B, T, hidden].
  torch::Tensor forward(const torch::Tensor& x);
  Wav2Vec2Options options;
  PositionalConv pos_conv_embed{nullptr};
  torch::nn::LayerNorm layer_norm{nullptr};
  torch::nn::ModuleList layers{nullptr};
};
TORCH_MODULE(Encoder);

}  // namespace wav2vec2_detail

/// The whole model (`feature_extractor`, `feature_projection`, `encoder`, `masked_spec_embed`).
class Wav2Vec2Impl : public torch::nn::Cloneable<Wav2Vec2Impl> {
 public:
  explicit Wav2Vec2Impl(Wav2Vec2Options options = Wav2Vec2Options());
  void reset() override;

  /// The baselines' path: wave [B, S] → CNN features [B, T', C] → linear re-timing to `frames`
  /// (≥ 1) → projection → encoder → [B, frames, hidden]. S must cover the receptive field.
  torch::Tensor forward(const torch::Tensor& wave, int64_t frames);
  /// Plain wav2vec 2.0 (no re-timing; what torchaudio / Hugging Face compute):
  /// wave [B, S] → [B, feature_frames(S), hidden].
  torch::Tensor forward(const torch::Tensor& wave);

  /// The CNN alone: wave [B, S] → [B, feature_frames(S), conv channels].
  torch::Tensor extract_features(const torch::Tensor& wave);
  /// Projection (+ SpecAugment while training) + encoder: features [B, T, conv channels] → [B, T, hidden].
  torch::Tensor encode(const torch::Tensor& features);

  /// CNN frames for S samples: the conv stack's output length (0 when S is below the receptive field).
  int64_t feature_frames(int64_t samples) const;
  /// Samples the CNN needs for one frame (base: 400).
  int64_t receptive_field() const;

  /// CNN parameters stop requiring grad (the baselines fine-tune projection + transformer only).
  void freeze_feature_extractor();

  void pretty_print(std::ostream& stream) const override;

  Wav2Vec2Options options;
  wav2vec2_detail::FeatureExtractor feature_extractor{nullptr};
  wav2vec2_detail::FeatureProjection feature_projection{nullptr};
  wav2vec2_detail::Encoder encoder{nullptr};
  /// SpecAugment time masking (what encode() applies in train() mode when mask_time_prob > 0):
  /// x [B, T, hidden] → same, with random spans of mask_time_length frames (Hugging Face's rule for
  /// how many: floor(p·T/L + u), u ~ U[0, 1), at least mask_time_min_masks, at most what fits)
  /// replaced by masked_spec_embed. Uses the global torch generator.
  torch::Tensor mask_time(const torch::Tensor& x);

  torch::Tensor masked_spec_embed;  ///< [hidden], replaces SpecAugment-masked frames
};
TORCH_MODULE(Wav2Vec2);

/// Linear interpolation along time with aligned corners (torch `interpolate(mode = linear,
/// align_corners = true)`): features [B, T, C] → [B, frames, C]; first and last frames are kept.
torch::Tensor retime_linear(const torch::Tensor& features, int64_t frames);

/// Loads converted wav2vec 2.0 weights (Hugging Face names, scripts/convert_wav2vec2.py) into `model`.
/// All problems are reported in one DataError naming `source_name`: missing, unexpected and
/// shape-mismatched keys; a checkpoint of another layout (torchaudio `encoder.transformer.*`, Hugging
/// Face `wav2vec2.*` prefixes, a "layer"-norm / stable-layer-norm large model, or something else
/// entirely) is named as such with its keys listed and the converter command to run.
void load_wav2vec2_weights(Wav2Vec2Impl& model,
                           const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                           const std::string& source_name);

}  // namespace phonemenet
