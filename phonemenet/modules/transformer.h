#pragma once
/// Transformer blocks shared by the VQ-VAE, the aligner and the modulation.
///
/// Two families:
/// - PyTorch layout (`MultiheadAttention`, `TransformerDecoderLayer`, `TransformerEncoderLayer`):
///   post-LN, ReLU, the parameter names of torch.nn.Transformer{Encoder,Decoder}Layer
///   (`self_attn.in_proj_weight`, `multihead_attn.out_proj.bias`, `linear1`, `norm3`, ...), batch
///   first. The decoder layer has an incremental `step` with a key/value cache.
/// - CodeTalker stage-1 layout (`CtTransformer`): pre-LN blocks `blocks.<2i>.fn.{norm, fn.to_qkv,
///   fn.to_out}` (attention) and `blocks.<2i+1>.fn.{norm, fn.l1, fn.l2}` (tanh-GELU MLP), no final
///   norm, no dropout, attention scale configurable (CodeTalker: 1/√hidden; clean: 1/√head_dim).
///   The nesting mirrors CodeTalker's Residual(Norm(fn)) wrappers so converted keys load by name.
///   CodeTalker keeps the blocks in an nn.Sequential named `net` (`…_transformer.net.N.fn.…`); this
///   module calls the list `blocks`, and scripts/convert_codetalker.py maps `net` to `blocks`.
///
/// Masks: `attn_bias` is an additive float mask [H, Tq, Tk] or [B, H, Tq, Tk] (−inf = blocked);
/// `blocked` is bool [Tq, Tk] or [B, Tq, Tk] (true = blocked); `key_padding` is bool [B, Tk]
/// (true = padded key). Any may be undefined. A query row with every key blocked returns 0.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <vector>

namespace phonemenet {

/// Keys and values of one attention, split into heads: [B, H, Tk, head_dim] each.
struct AttentionCache {
  torch::Tensor keys, values;
};

/// torch.nn.MultiheadAttention's parameters (in_proj_weight [3C, C] rows q|k|v, in_proj_bias [3C],
/// out_proj) with batch-first inputs; dropout on the attention weights in training.
class MultiheadAttentionImpl : public torch::nn::Cloneable<MultiheadAttentionImpl> {
 public:
  MultiheadAttentionImpl(int64_t channels, int64_t heads, double dropout);
  void reset() override;
  /// query [B, Tq, C], key/value [B, Tk, C] → [B, Tq, C].
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& key, const torch::Tensor& value,
                        const torch::Tensor& attn_bias, const torch::Tensor& blocked,
                        const torch::Tensor& key_padding);
  /// Projected keys and values of key/value [B, Tk, C] (for a cache).
  AttentionCache project_kv(const torch::Tensor& key, const torch::Tensor& value);
  /// Attention of query [B, Tq, C] over cached keys/values → [B, Tq, C].
  torch::Tensor attend(const torch::Tensor& query, const AttentionCache& kv, const torch::Tensor& attn_bias,
                       const torch::Tensor& blocked, const torch::Tensor& key_padding);
  int64_t channels, heads;
  double dropout;
  torch::Tensor in_proj_weight, in_proj_bias;
  torch::nn::Linear out_proj{nullptr};
};
TORCH_MODULE(MultiheadAttention);

/// Cache of one decoder layer: self-attention keys/values of the frames so far, and the
/// projected memory.
struct DecoderLayerCache {
  AttentionCache self, memory;
  /// Diagonal alignment only (memory length = frames, frame t attends memory frame t alone, see
  /// start_diagonal): frame t's cross-attention output [B, S, C], i.e. out_proj(value of memory t),
  /// or out_proj.bias where memory frame t is padded. Undefined for `start`.
  torch::Tensor cross_out;
  /// start_diagonal: `self` is preallocated [B, H, S, head_dim] and holds `filled` frames.
  int64_t filled = 0;
  /// start_diagonal with band b > 0 (frame t attends memory frames t − b .. t + b): `memory` holds the
  /// projected keys/values of all S memory frames and `memory_padding` [B, S] (or undefined) their
  /// padding; cross_out is then undefined.
  int64_t band = 0;
  torch::Tensor memory_padding;
};

/// torch.nn.TransformerDecoderLayer (post-LN, ReLU, batch_first).
class TransformerDecoderLayerImpl : public torch::nn::Cloneable<TransformerDecoderLayerImpl> {
 public:
  TransformerDecoderLayerImpl(int64_t channels, int64_t heads, int64_t ffn, double dropout);
  void reset() override;
  /// x [B, T, C], memory [B, S, C] → [B, T, C]. self_bias: additive [H, T, T] or [B, H, T, T];
  /// memory_blocked: bool [T, S] or [B, T, S]; paddings bool [B, T] / [B, S] (true = padded).
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& memory, const torch::Tensor& self_bias,
                        const torch::Tensor& memory_blocked, const torch::Tensor& self_padding,
                        const torch::Tensor& memory_padding);
  /// `forward` with the diagonal alignment mask (S = T: frame t sees memory frame t alone), without
  /// what cannot change its result. Each cross-attention row has one admissible key, so its softmax
  /// weight is exactly 1 (0 on padded frames) whatever the query, and its gradient to the query and
  /// key projections is exactly 0: the cross-attention is out_proj(value(memory_t)) and the query /
  /// key projections, the [B, H, T, T] logits, masks and softmax are skipped (≈ 11 % of a paper-size
  /// training step). In training the attention dropout draws the same [B, H, T, T] mask as `forward`
  /// (same calls, same random stream) and applies its diagonal. Values and gradients equal
  /// forward(x, memory, self_bias, alignment_mask(T, T), self_padding, memory_padding) up to float
  /// rounding (tests/unit/modules/test_generate.cpp), the query/key rows of the cross-attention's
  /// in_proj gradient included (zero in both).
  torch::Tensor forward_aligned(const torch::Tensor& x, const torch::Tensor& memory,
                                const torch::Tensor& self_bias, const torch::Tensor& self_padding,
                                const torch::Tensor& memory_padding);
  /// Starts a cache: projects memory [B, S, C] once; the self part starts empty.
  DecoderLayerCache start(const torch::Tensor& memory);
  /// One new frame x [B, 1, C] attending to the cached frames plus itself (its keys/values are
  /// appended to cache.self). self_bias [H, 1, t+1] or [B, H, 1, t+1]; memory_blocked [1, S] or
  /// [B, 1, S]; memory_padding [B, S] → [B, 1, C].
  torch::Tensor step(const torch::Tensor& x, DecoderLayerCache& cache, const torch::Tensor& self_bias,
                     const torch::Tensor& memory_blocked, const torch::Tensor& memory_padding);

  /// Diagonal-alignment cache (eval only): with one memory frame per output frame and the
  /// alignment mask, frame t's cross-attention has a single key, so its softmax is exactly 1 and its
  /// output is out_proj(value of memory t), independent of the query. start_diagonal computes that
  /// for every t in one GEMM (memory [B, S, C], memory_padding [B, S] or undefined) and preallocates
  /// the self keys/values for S frames, so no step reads the cross-attention's query or output weights.
  ///
  /// band b > 0 (alignment_mask's band: frame t attends memory frames t − b .. t + b): the softmax then
  /// has up to 2b + 1 keys, so the cross-attention is computed per step over that window of keys and
  /// values, which start_diagonal projects once for all S frames.
  DecoderLayerCache start_diagonal(const torch::Tensor& memory, const torch::Tensor& memory_padding,
                                   int64_t band = 0);
  /// n new frames x [B, n, C] at positions t = cache.filled .. t+n−1, attending to the cached frames
  /// and each other (self_bias [H, n, t+n], rows t.. of the biased causal mask) → [B, n, C]; their
  /// keys/values are written into the cache (set `filled` back to redo frames). For n = 1 equals
  /// `step` with the alignment mask up to float rounding.
  torch::Tensor step_diagonal(const torch::Tensor& x, DecoderLayerCache& cache,
                              const torch::Tensor& self_bias);
  /// Teacher-forced frames 0..T−1 over a start_diagonal cache (its self part is not touched):
  /// x [B, T, C], self_bias [H, T, T], self_padding [B, T] → [B, T, C]; equals `forward` with the
  /// alignment mask up to float rounding.
  torch::Tensor forward_diagonal(const torch::Tensor& x, const DecoderLayerCache& cache,
                                 const torch::Tensor& self_bias, const torch::Tensor& self_padding);
  int64_t channels, heads, ffn;
  double dropout;
  MultiheadAttention self_attn{nullptr}, multihead_attn{nullptr};
  torch::nn::Linear linear1{nullptr}, linear2{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr}, norm3{nullptr};

 private:
  torch::Tensor feed_forward_and_norms(torch::Tensor x, const torch::Tensor& self_out,
                                       const std::function<torch::Tensor(const torch::Tensor&)>& cross);
  /// Cross-attention output of the n query rows y [B, n, C] at frames t .. t + n − 1 over a
  /// start_diagonal cache (band 0: the precomputed rows; band b: the window of keys t − b .. t + n − 1 + b).
  torch::Tensor cached_cross(const torch::Tensor& y, const DecoderLayerCache& cache, int64_t t);
};
TORCH_MODULE(TransformerDecoderLayer);

/// The layer stack every motion decoder shares (Aligner, FaceFormer, CodeTalker): `layers` holds
/// TransformerDecoderLayers with ALiBi-biased causal self-attention of period `period` and
/// cross-attention along the diagonal alignment (frame t attends memory frames t·k .. t·k+k−1).
///
/// Teacher forcing: x [B, T, C] (the embedded previous frames, positions added) over memory
/// [B, S, C] (S = k·T) → [B, T, C]; padding [B, T] and memory_padding [B, S] true = padded, or
/// undefined. `shortcut` with S = T and band 0 takes forward_aligned (the same values, less work).
/// band: alignment_mask's band (0: the diagonal).
torch::Tensor decode_layers(torch::nn::ModuleList& layers, torch::Tensor x, const torch::Tensor& memory,
                            int64_t heads, int64_t period, const torch::Tensor& padding,
                            const torch::Tensor& memory_padding, bool shortcut = false, int64_t band = 0);
/// Autoregressive decoding: one cache per layer over memory [B, S, C] ...
std::vector<DecoderLayerCache> start_layers(torch::nn::ModuleList& layers, const torch::Tensor& memory);
/// ... then frame t of `frames`: x [B, 1, C] → [B, 1, C] (slopes: alibi_slopes(heads) as float32 on
/// the device; memory_padding [B, S] or undefined).
torch::Tensor step_layers(torch::nn::ModuleList& layers, torch::Tensor x,
                          std::vector<DecoderLayerCache>& caches, const torch::Tensor& slopes, int64_t t,
                          int64_t frames, int64_t period, const torch::Tensor& memory_padding,
                          int64_t band = 0);

/// torch.nn.TransformerEncoderLayer (post-LN, ReLU, batch_first).
class TransformerEncoderLayerImpl : public torch::nn::Cloneable<TransformerEncoderLayerImpl> {
 public:
  TransformerEncoderLayerImpl(int64_t channels, int64_t heads, int64_t ffn, double dropout);
  void reset() override;
  /// x [B, T, C], padding bool [B, T] (true = padded; may be undefined) → [B, T, C].
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& padding);
  int64_t channels, heads, ffn;
  double dropout;
  MultiheadAttention self_attn{nullptr};
  torch::nn::Linear linear1{nullptr}, linear2{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
};
TORCH_MODULE(TransformerEncoderLayer);

/// A stack of TransformerEncoderLayer under `layers.<i>` (torch.nn.TransformerEncoder, no final norm).
class TransformerEncoderImpl : public torch::nn::Cloneable<TransformerEncoderImpl> {
 public:
  TransformerEncoderImpl(int64_t layers, int64_t channels, int64_t heads, int64_t ffn, double dropout);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& padding);
  int64_t num_layers, channels, heads, ffn;
  double dropout;
  torch::nn::ModuleList layers{nullptr};
};
TORCH_MODULE(TransformerEncoder);

// ------------------------------------------------------------------------------------------------
// CodeTalker stage-1 blocks.
namespace transformer_detail {

/// `to_qkv` (bias-free, q|k|v then heads) + `to_out`; softmax(q·kᵀ·scale).
class CtAttentionImpl : public torch::nn::Cloneable<CtAttentionImpl> {
 public:
  CtAttentionImpl(int64_t channels, int64_t heads, double scale);
  void reset() override;
  /// blocked [Tq, Tk] bool (true = not attended; may be undefined).
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& key_padding,
                        const torch::Tensor& blocked = torch::Tensor());
  int64_t channels, heads;
  double scale;
  torch::nn::Linear to_qkv{nullptr}, to_out{nullptr};
};
TORCH_MODULE(CtAttention);

/// `l1` → tanh-GELU → `l2`.
class CtMlpImpl : public torch::nn::Cloneable<CtMlpImpl> {
 public:
  CtMlpImpl(int64_t channels, int64_t hidden);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x);
  int64_t channels, hidden;
  torch::nn::Linear l1{nullptr}, l2{nullptr};
};
TORCH_MODULE(CtMlp);

/// `norm` then `fn` (an attention when `mlp_hidden` == 0, else an MLP).
class CtNormImpl : public torch::nn::Cloneable<CtNormImpl> {
 public:
  CtNormImpl(int64_t channels, int64_t heads, double scale, int64_t mlp_hidden);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& key_padding,
                        const torch::Tensor& blocked = torch::Tensor());
  int64_t channels, heads, mlp_hidden;
  double scale;
  torch::nn::LayerNorm norm{nullptr};
  CtAttention attention{nullptr};  // registered as `fn` when mlp_hidden == 0
  CtMlp mlp{nullptr};              // registered as `fn` otherwise
};
TORCH_MODULE(CtNorm);

/// `fn` (a CtNorm) plus the residual.
class CtResidualImpl : public torch::nn::Cloneable<CtResidualImpl> {
 public:
  CtResidualImpl(int64_t channels, int64_t heads, double scale, int64_t mlp_hidden);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& key_padding,
                        const torch::Tensor& blocked = torch::Tensor()) {
    return x + fn(x, key_padding, blocked);
  }
  int64_t channels, heads, mlp_hidden;
  double scale;
  CtNorm fn{nullptr};
};
TORCH_MODULE(CtResidual);

}  // namespace transformer_detail

/// CodeTalker's stage-1 `Transformer`: `layers` × [x + Attn(LN(x)); x + MLP(LN(x))] under `blocks`.
class CtTransformerImpl : public torch::nn::Cloneable<CtTransformerImpl> {
 public:
  /// scale: attention logit scale (CodeTalker: channels^-0.5; clean: (channels/heads)^-0.5).
  CtTransformerImpl(int64_t layers, int64_t channels, int64_t heads, int64_t mlp_hidden, double scale);
  void reset() override;
  /// x [B, T, C], key_padding bool [B, T] (true = padded; may be undefined) → [B, T, C].
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& key_padding);
  /// forward(x, key_padding).select(1, index) → [B, C], computing only what that row needs: the last
  /// block's queries, output projection and MLP run for frame `index` alone (keys/values for all).
  torch::Tensor forward_at(const torch::Tensor& x, const torch::Tensor& key_padding, int64_t index);
  /// One frame of a windowed (causal) stack, incrementally: x [B, C], the next frame's input →
  /// its output [B, C] = forward(all frames so far).select(1, last) (to float rounding). `keys` and
  /// `values` hold each attention block's last window + 1 rows [B, H, n, C/H] (start empty: one entry
  /// per block, appended and trimmed here). Needs window >= 0 (forward_at is the general path).
  torch::Tensor step(const torch::Tensor& x, std::vector<torch::Tensor>& keys,
                     std::vector<torch::Tensor>& values);
  int64_t num_layers, channels, heads, mlp_hidden;
  double scale;
  /// -1: every frame attends to every frame (CodeTalker). >= 0: frame t attends to t − window .. t
  /// only (the causal VQ decoder, VqVaeOptions::causal).
  int64_t window = -1;
  torch::nn::ModuleList blocks{nullptr};
};
TORCH_MODULE(CtTransformer);

}  // namespace phonemenet
