#pragma once
/// Stage 1: CodeTalker's transformer VQ-VAE over vertex deltas (paper §3.2; facts in
/// shared/reference/codetalker_faceformer.md §1). No temporal downsampling: T frames give T·F codes.
///
///   deltas [B, T, V·3] ─► vertice_mapping (Linear + LeakyReLU) ─► squasher (Conv1d k5 replicate
///     ─► LeakyReLU ─► InstanceNorm, no affine) ─► encoder_linear_embedding ─► + PE, dropout
///     ─► encoder_transformer (pre-LN, tanh-GELU) [─► encoder_linear_embedding_post] ─► z_e [B, T·F, d]
///   z_e ─► quantize (nearest of n_embed codes by squared L2, β commitment, straight-through)
///   z_q ─► [decoder_linear_embedding_pre] ─► expander (Conv1d k5 ─► LeakyReLU ─► IN; causal: see options)
///     ─► decoder_linear_embedding ─► + PE ─► decoder_transformer ─► vertice_map_reverse ─► [B, T, V·3]
///
/// Token k of frame t sits at sequence index t·F + k (the frame's F·d features split consecutively).
/// Parameter names are CodeTalker's (`encoder.squasher.0.0.weight`, `quantize.embedding.weight`,
/// ...), in both modes. `codetalker_compat` switches CodeTalker's quirks on:
///   positional term: the constant vector [0, 1, 0, 1, ...] (CodeTalker's batch-indexed PE at B = 1)
///                    instead of true sinusoids over time;
///   attention scale: 1/√hidden instead of 1/√head_dim.
/// Bias of the output head (vocaset: yes, BIWI: no) and the BIWI-style code projections are their
/// own switches (`output_bias`, `code_projection`).
///
/// Batches: every op is length-aware (replicate padding and InstanceNorm statistics per sequence,
/// padded keys masked), so a padded batch gives each item exactly its B = 1 result.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <ostream>
#include <vector>

#include "phonemenet/modules/transformer.h"

namespace phonemenet {

struct VqVaeOptions {
  explicit VqVaeOptions(int64_t vertices = 5023) : vertices_(vertices) {}
  /// code_dim, or hidden / face_quan_num when code_dim is 0.
  int64_t resolved_code_dim() const { return code_dim_ > 0 ? code_dim_ : hidden_ / face_quan_num_; }
  /// Whether the BIWI-style projections exist (asked for, or needed because F·d != hidden).
  bool has_code_projection() const {
    return code_projection_ || resolved_code_dim() * face_quan_num_ != hidden_;
  }
  /// Mesh vertices V (input width V·3). Paper: 7,474 (single subject), ICT face area 9,409 (multi).
  TORCH_ARG(int64_t, vertices);
  /// Width of the convolutions and transformers (paper 384; CodeTalker 1024).
  TORCH_ARG(int64_t, hidden) = 384;
  /// Transformer layers in the encoder and in the decoder, each (6).
  TORCH_ARG(int64_t, layers) = 6;
  /// Attention heads (8); must divide hidden.
  TORCH_ARG(int64_t, heads) = 8;
  /// Hidden width of the transformer MLP (1536).
  TORCH_ARG(int64_t, mlp) = 1536;
  /// Codes per frame F (16).
  TORCH_ARG(int64_t, face_quan_num) = 16;
  /// Code width d; 0 = hidden / face_quan_num (paper: 384/16 = 24).
  TORCH_ARG(int64_t, code_dim) = 0;
  /// Codebook size (128 single-subject, 256 multi-subject).
  TORCH_ARG(int64_t, n_embed) = 128;
  /// Commitment weight β (0.25).
  TORCH_ARG(double, beta) = 0.25;
  /// LeakyReLU negative slope (0.2).
  TORCH_ARG(double, neg_slope) = 0.2;
  /// InstanceNorm epsilon (1e-5).
  TORCH_ARG(double, norm_eps) = 1e-5;
  /// Dropout after the positional term (0.1).
  TORCH_ARG(double, dropout) = 0.1;
  /// CodeTalker's positional term and attention scale (see above); false = the clean variants.
  TORCH_ARG(bool, codetalker_compat) = false;
  /// BIWI-style Linear(hidden → F·d) after the encoder and Linear(F·d → hidden) before the decoder.
  /// Forced on when F·d != hidden.
  TORCH_ARG(bool, code_projection) = false;
  /// Bias on the output head `vertice_map_reverse` (vocaset true, BIWI false).
  TORCH_ARG(bool, output_bias) = true;
  /// Longest sequence accepted, in frames (longer input: one error naming both numbers).
  TORCH_ARG(int64_t, max_frames) = 3600;
  /// A causal decoder: frame t is decoded from the codes of frames ≤ t only, reaching back at most
  /// layers · lookback + 4 frames, so the frames of a prefix of the codes are the first frames of the
  /// whole decode (streaming).
  /// The expander's conv looks back 4 frames instead of 2 each way, its InstanceNorm (statistics over
  /// the whole sequence) is left out, and attention is masked to the window. The encoder is unchanged.
  /// false = the paper's (CodeTalker's) decoder.
  TORCH_ARG(bool, causal) = false;
  /// Causal decoder: frames of attention look-back (>= 0).
  TORCH_ARG(int64_t, lookback) = 30;
};

/// What the quantizer returns for z [B, N, d].
struct QuantizerOutput {
  torch::Tensor z_q;            ///< [B, N, d] straight-through: z + sg(e − z) (values e, gradient to z)
  torch::Tensor indices;        ///< [B, N] int64 nearest code per token
  torch::Tensor loss;           ///< scalar β·commit + codebook
  torch::Tensor commit_loss;    ///< scalar mean((z − sg e)²) over valid tokens
  torch::Tensor codebook_loss;  ///< scalar mean((sg z − e)²) over valid tokens
  torch::Tensor perplexity;     ///< scalar exp(−Σ p log p) of this batch's code usage
  torch::Tensor usage;          ///< [n_embed] float32 count of valid tokens per code
};

/// Codebook `embedding` [n_embed, d], initialised uniform(−1/n, 1/n).
class VectorQuantizerImpl : public torch::nn::Cloneable<VectorQuantizerImpl> {
 public:
  VectorQuantizerImpl(int64_t n_embed, int64_t code_dim, double beta);
  void reset() override;
  /// z [B, N, d]; token_mask [B, N] bool (true = valid; undefined = all) → QuantizerOutput.
  QuantizerOutput forward(const torch::Tensor& z, const torch::Tensor& token_mask);
  /// Code vectors of indices [...] int64 → [..., d].
  torch::Tensor lookup(const torch::Tensor& indices);
  int64_t n_embed, code_dim;
  double beta;
  torch::nn::Embedding embedding{nullptr};
};
TORCH_MODULE(VectorQuantizer);

namespace vqvae_detail {
/// CodeTalker's `LinearEmbedding`: a Linear under `net`.
class LinearEmbeddingImpl : public torch::nn::Cloneable<LinearEmbeddingImpl> {
 public:
  LinearEmbeddingImpl(int64_t in_features, int64_t out_features);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x) { return net(x); }
  int64_t in_features, out_features;
  torch::nn::Linear net{nullptr};
};
TORCH_MODULE(LinearEmbedding);
}  // namespace vqvae_detail

/// Encoder (`encoder.*`).
class VqEncoderImpl : public torch::nn::Cloneable<VqEncoderImpl> {
 public:
  explicit VqEncoderImpl(VqVaeOptions options);
  void reset() override;
  /// deltas [B, T, V·3], frame_lengths [B] (undefined = all T) → [B, T, F·d].
  torch::Tensor forward(const torch::Tensor& deltas, const torch::Tensor& frame_lengths);
  VqVaeOptions options;
  torch::nn::ModuleList vertice_mapping{nullptr};  // 0: Linear(V·3 → hidden)
  torch::nn::ModuleList squasher{nullptr};         // 0.0: Conv1d(hidden, hidden, 5)
  vqvae_detail::LinearEmbedding encoder_linear_embedding{nullptr};
  CtTransformer encoder_transformer{nullptr};
  vqvae_detail::LinearEmbedding encoder_linear_embedding_post{nullptr};  // only with code projection
  torch::nn::Linear mapping{nullptr};                                    // = vertice_mapping[0]
  torch::nn::Conv1d conv{nullptr};                                       // = squasher[0][0]
};
TORCH_MODULE(VqEncoder);

/// Decoder (`decoder.*`).
class VqDecoderImpl : public torch::nn::Cloneable<VqDecoderImpl> {
 public:
  explicit VqDecoderImpl(VqVaeOptions options);
  void reset() override;
  /// features [B, T, F·d], frame_lengths [B] (undefined = all T) → deltas [B, T, V·3].
  /// = vertice_map_reverse(trunk(features, frame_lengths)), 0 at padded frames.
  torch::Tensor forward(const torch::Tensor& features, const torch::Tensor& frame_lengths);
  /// Everything before the output head: features [B, T, F·d] → hidden [B, T, hidden] (rows past
  /// frame_lengths[b] unspecified).
  torch::Tensor trunk(const torch::Tensor& features, const torch::Tensor& frame_lengths);
  /// trunk(features, frame_lengths).select(1, index) → [B, hidden], with the last transformer block
  /// evaluated for frame `index` alone (CtTransformer::forward_at).
  torch::Tensor trunk_at(const torch::Tensor& features, const torch::Tensor& frame_lengths, int64_t index);
  /// A causal decoder's trunk, one frame at a time (options.causal): the state of the frames so far,
  /// then step_causal(features of frame t [B, F·d], state) → trunk row t [B, hidden], the same as
  /// trunk(frames 0..t).select(1, t) to float rounding, at a cost that does not grow with t (the conv's
  /// last 5 inputs and each attention block's last lookback + 1 keys and values are kept).
  struct CausalState {
    int64_t t = 0;
    torch::Tensor conv_in;    ///< [B, hidden, 5] the conv's inputs (frame 0 replicated before the start)
    torch::Tensor positions;  ///< the positional table add_position uses, built at frame 0
    std::vector<torch::Tensor> keys, values;
  };
  torch::Tensor step_causal(const torch::Tensor& features, CausalState& state);
  VqVaeOptions options;
  vqvae_detail::LinearEmbedding decoder_linear_embedding_pre{nullptr};  // only with code projection
  torch::nn::ModuleList expander{nullptr};                              // 0.0: Conv1d(hidden, hidden, 5)
  vqvae_detail::LinearEmbedding decoder_linear_embedding{nullptr};
  CtTransformer decoder_transformer{nullptr};
  torch::nn::Linear vertice_map_reverse{nullptr};
  torch::nn::Conv1d conv{nullptr};  // = expander[0][0]
};
TORCH_MODULE(VqDecoder);

/// Stage-1 output.
struct VqVaeOutput {
  torch::Tensor recon;    ///< [B, T, V·3] reconstructed deltas (0 at padded frames)
  torch::Tensor z_e;      ///< [B, T·F, d] encoder output before quantisation
  QuantizerOutput quant;  ///< z_q, indices [B, T·F], loss terms, perplexity, usage
};

class VqVaeImpl : public torch::nn::Cloneable<VqVaeImpl> {
 public:
  explicit VqVaeImpl(VqVaeOptions options = VqVaeOptions());
  void reset() override;

  /// deltas [B, T, V·3] float, frame_lengths [B] int64 in 1..T (undefined = all T) → z_e [B, T·F, d].
  torch::Tensor encode(const torch::Tensor& deltas, const torch::Tensor& frame_lengths);
  /// z [B, T·F, d] → QuantizerOutput (padded frames' tokens excluded from losses and statistics).
  QuantizerOutput quantize(const torch::Tensor& z, const torch::Tensor& frame_lengths);
  /// z_q [B, T·F, d] → deltas [B, T, V·3].
  torch::Tensor decode(const torch::Tensor& z_q, const torch::Tensor& frame_lengths);
  /// The decoder without its output head: z_q [B, T·F, d] → hidden [B, T, hidden] (VqDecoder::trunk).
  torch::Tensor decode_trunk(const torch::Tensor& z_q, const torch::Tensor& frame_lengths);
  /// decode_trunk(z_q, frame_lengths).select(1, index) → [B, hidden] (VqDecoder::trunk_at).
  torch::Tensor decode_trunk_at(const torch::Tensor& z_q, const torch::Tensor& frame_lengths, int64_t index);
  /// Code indices [B, T·F] → deltas [B, T, V·3].
  torch::Tensor decode_indices(const torch::Tensor& indices, const torch::Tensor& frame_lengths);
  /// encode → quantize → decode.
  VqVaeOutput forward(const torch::Tensor& deltas, const torch::Tensor& frame_lengths);

  /// Frozen: no parameter requires grad and the module stays in eval mode under train().
  void set_frozen(bool frozen);
  bool frozen() const { return frozen_; }
  void train(bool on = true) override;
  void pretty_print(std::ostream& stream) const override;

  int64_t code_dim() const { return options.resolved_code_dim(); }
  int64_t codes_per_frame() const { return options.face_quan_num(); }

  VqVaeOptions options;
  VqEncoder encoder{nullptr};
  VqDecoder decoder{nullptr};
  VectorQuantizer quantize_{nullptr};  // registered as `quantize`

 private:
  bool frozen_ = false;
};
TORCH_MODULE(VqVae);

/// Running code-usage statistics across batches (stage-1 logging; dead-code detection).
struct CodeUsage {
  torch::Tensor counts;  ///< [n_embed] float64 accumulated token counts
  void add(const torch::Tensor& usage);
  double perplexity() const;     ///< exp(entropy) of the accumulated distribution
  int64_t used_codes() const;    ///< codes with a count > 0
  double used_fraction() const;  ///< used_codes / n_embed
};

}  // namespace phonemenet
