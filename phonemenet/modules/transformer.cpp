#include "phonemenet/modules/transformer.h"

#include <torch/nn/init.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "phonemenet/modules/functional.h"

namespace phonemenet {

namespace transformer_detail {

namespace F = torch::nn::functional;

// x [B, T, C] → [B, H, T, C/H].
torch::Tensor split_heads(const torch::Tensor& x, int64_t heads) {
  const int64_t b = x.size(0), t = x.size(1), c = x.size(2);
  return x.view({b, t, heads, c / heads}).transpose(1, 2);
}

// [B, H, T, D] → [B, T, H·D].
torch::Tensor merge_heads(const torch::Tensor& x) {
  const int64_t b = x.size(0), h = x.size(1), t = x.size(2), d = x.size(3);
  return x.transpose(1, 2).reshape({b, t, h * d});
}

// Softmax attention of q [B, H, Tq, D] over k, v [B, H, Tk, D] with the masks of transformer.h;
// logits = q·kᵀ·scale. Rows with every key blocked give 0.
torch::Tensor attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, double scale,
                        const torch::Tensor& attn_bias, const torch::Tensor& blocked,
                        const torch::Tensor& key_padding, double dropout, bool training) {
  torch::Tensor logits = torch::matmul(q, k.transpose(-2, -1)) * scale;  // [B, H, Tq, Tk]
  if (attn_bias.defined()) {
    TORCH_CHECK(attn_bias.dim() == 3 || attn_bias.dim() == 4,
                "attn_bias must be [H, Tq, Tk] or [B, H, Tq, Tk], got ", attn_bias.sizes());
    logits = logits + (attn_bias.dim() == 3 ? attn_bias.unsqueeze(0) : attn_bias);
  }
  const float neg_inf = -std::numeric_limits<float>::infinity();
  if (blocked.defined()) {
    TORCH_CHECK(blocked.dim() == 2 || blocked.dim() == 3, "blocked must be [Tq, Tk] or [B, Tq, Tk], got ",
                blocked.sizes());
    logits = logits.masked_fill(
        blocked.dim() == 2 ? blocked.view({1, 1, blocked.size(0), blocked.size(1)}) : blocked.unsqueeze(1),
        neg_inf);
  }
  if (key_padding.defined()) {
    TORCH_CHECK(
        key_padding.dim() == 2 && key_padding.size(0) == q.size(0) && key_padding.size(1) == k.size(2),
        "key_padding must be [B, Tk] = [", q.size(0), ", ", k.size(2), "], got ", key_padding.sizes());
    logits = logits.masked_fill(key_padding.view({key_padding.size(0), 1, 1, key_padding.size(1)}), neg_inf);
  }
  torch::Tensor weights = torch::softmax(logits, -1);
  // A row whose keys are all blocked is NaN after the softmax and must give 0. With key padding
  // alone, that happens only for an item with no valid key (a cheap [B, Tk] test spares the pass
  // over the [B, H, Tq, Tk] weights, e.g. in the prefix decodes of the training feed). On a GPU the
  // test would wait for the device each call, so there the pass always runs.
  const bool empty_rows_possible =
      blocked.defined() || attn_bias.defined() ||
      (key_padding.defined() && (!key_padding.device().is_cpu() || key_padding.all(1).any().item<bool>()));
  if (empty_rows_possible) weights = torch::nan_to_num(weights, 0.0);  // one pass (was isnan + where)
  weights = phonemenet::dropout(weights, dropout, training);
  return torch::matmul(weights, v);
}

}  // namespace transformer_detail

// ---- MultiheadAttention ----
MultiheadAttentionImpl::MultiheadAttentionImpl(int64_t c, int64_t h, double p)
    : channels(c), heads(h), dropout(p) {
  reset();
}

void MultiheadAttentionImpl::reset() {
  TORCH_CHECK(channels >= 1 && heads >= 1 && channels % heads == 0, heads, " heads do not divide width ",
              channels);
  in_proj_weight = register_parameter("in_proj_weight", torch::empty({3 * channels, channels}));
  in_proj_bias = register_parameter("in_proj_bias", torch::zeros({3 * channels}));
  out_proj = register_module("out_proj", torch::nn::Linear(channels, channels));
  torch::nn::init::xavier_uniform_(in_proj_weight);
  torch::nn::init::zeros_(out_proj->bias);
}

AttentionCache MultiheadAttentionImpl::project_kv(const torch::Tensor& key, const torch::Tensor& value) {
  using transformer_detail::split_heads;
  const int64_t c = channels;
  torch::Tensor k =
      torch::nn::functional::linear(key, in_proj_weight.slice(0, c, 2 * c), in_proj_bias.slice(0, c, 2 * c));
  torch::Tensor v =
      torch::nn::functional::linear(value, in_proj_weight.slice(0, 2 * c), in_proj_bias.slice(0, 2 * c));
  return {split_heads(k, heads), split_heads(v, heads)};
}

namespace transformer_detail {

// Attention of the projected query q [B, Tq, C] over projected keys/values, then out_proj.
torch::Tensor attend_projected(MultiheadAttentionImpl& m, const torch::Tensor& q, const AttentionCache& kv,
                               const torch::Tensor& attn_bias, const torch::Tensor& blocked,
                               const torch::Tensor& key_padding) {
  const double scale = 1.0 / std::sqrt(static_cast<double>(m.channels / m.heads));
  torch::Tensor out = attention(split_heads(q, m.heads), kv.keys, kv.values, scale, attn_bias, blocked,
                                key_padding, m.dropout, m.is_training());
  return m.out_proj(merge_heads(out));
}

}  // namespace transformer_detail

torch::Tensor MultiheadAttentionImpl::attend(const torch::Tensor& query, const AttentionCache& kv,
                                             const torch::Tensor& attn_bias, const torch::Tensor& blocked,
                                             const torch::Tensor& key_padding) {
  TORCH_CHECK(query.dim() == 3 && query.size(2) == channels, "attention expects query [B, Tq, ", channels,
              "], got ", query.sizes());
  torch::Tensor q = torch::nn::functional::linear(query, in_proj_weight.slice(0, 0, channels),
                                                  in_proj_bias.slice(0, 0, channels));
  return transformer_detail::attend_projected(*this, q, kv, attn_bias, blocked, key_padding);
}

torch::Tensor MultiheadAttentionImpl::forward(const torch::Tensor& query, const torch::Tensor& key,
                                              const torch::Tensor& value, const torch::Tensor& attn_bias,
                                              const torch::Tensor& blocked,
                                              const torch::Tensor& key_padding) {
  if (!(query.is_same(key) && key.is_same(value)))
    return attend(query, project_kv(key, value), attn_bias, blocked, key_padding);
  // Self-attention: one GEMM over the packed in_proj (q|k|v rows). Its gradient is then one GEMM
  // too, instead of three slice gradients, each zero-filled to the full [3C, C] and summed.
  using transformer_detail::split_heads;
  TORCH_CHECK(query.dim() == 3 && query.size(2) == channels, "attention expects query [B, Tq, ", channels,
              "], got ", query.sizes());
  std::vector<torch::Tensor> qkv =
      torch::nn::functional::linear(query, in_proj_weight, in_proj_bias).chunk(3, -1);
  return transformer_detail::attend_projected(*this, qkv[0],
                                              {split_heads(qkv[1], heads), split_heads(qkv[2], heads)},
                                              attn_bias, blocked, key_padding);
}

// ---- TransformerDecoderLayer ----
TransformerDecoderLayerImpl::TransformerDecoderLayerImpl(int64_t c, int64_t h, int64_t f, double p)
    : channels(c), heads(h), ffn(f), dropout(p) {
  reset();
}

void TransformerDecoderLayerImpl::reset() {
  self_attn = register_module("self_attn", MultiheadAttention(channels, heads, dropout));
  multihead_attn = register_module("multihead_attn", MultiheadAttention(channels, heads, dropout));
  linear1 = register_module("linear1", torch::nn::Linear(channels, ffn));
  linear2 = register_module("linear2", torch::nn::Linear(ffn, channels));
  norm1 = register_module("norm1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({channels}).eps(1e-5)));
  norm2 = register_module("norm2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({channels}).eps(1e-5)));
  norm3 = register_module("norm3", torch::nn::LayerNorm(torch::nn::LayerNormOptions({channels}).eps(1e-5)));
}

torch::Tensor TransformerDecoderLayerImpl::feed_forward_and_norms(
    torch::Tensor x, const torch::Tensor& self_out,
    const std::function<torch::Tensor(const torch::Tensor&)>& cross) {
  const bool tr = is_training();
  x = norm1(x + phonemenet::dropout(self_out, dropout, tr));
  x = norm2(x + phonemenet::dropout(cross(x), dropout, tr));
  torch::Tensor h = linear2(phonemenet::dropout(torch::relu(linear1(x)), dropout, tr));
  return norm3(x + phonemenet::dropout(h, dropout, tr));
}

torch::Tensor TransformerDecoderLayerImpl::forward(const torch::Tensor& x, const torch::Tensor& memory,
                                                   const torch::Tensor& self_bias,
                                                   const torch::Tensor& memory_blocked,
                                                   const torch::Tensor& self_padding,
                                                   const torch::Tensor& memory_padding) {
  torch::Tensor self_out = self_attn(x, x, x, self_bias, torch::Tensor(), self_padding);
  return feed_forward_and_norms(x, self_out, [&](const torch::Tensor& y) {
    return multihead_attn(y, memory, memory, torch::Tensor(), memory_blocked, memory_padding);
  });
}

torch::Tensor TransformerDecoderLayerImpl::forward_aligned(const torch::Tensor& x,
                                                           const torch::Tensor& memory,
                                                           const torch::Tensor& self_bias,
                                                           const torch::Tensor& self_padding,
                                                           const torch::Tensor& memory_padding) {
  using transformer_detail::merge_heads;
  using transformer_detail::split_heads;
  TORCH_CHECK(x.dim() == 3 && memory.dim() == 3 && memory.size(0) == x.size(0) &&
                  memory.size(1) == x.size(1) && memory.size(2) == channels,
              "decoder forward_aligned expects memory [B, T, ", channels, "] with x's B and T, got x ",
              x.sizes(), ", memory ", memory.sizes());
  torch::Tensor self_out = self_attn(x, x, x, self_bias, torch::Tensor(), self_padding);
  return feed_forward_and_norms(x, self_out, [&](const torch::Tensor&) {
    const int64_t b = memory.size(0), t = memory.size(1), c = channels;
    torch::Tensor v = torch::nn::functional::linear(memory, multihead_attn->in_proj_weight.slice(0, 2 * c),
                                                    multihead_attn->in_proj_bias.slice(0, 2 * c));
    if (memory_padding.defined()) v = v.masked_fill(memory_padding.unsqueeze(2), 0.0);  // weight 0 there
    if (multihead_attn->dropout > 0 && multihead_attn->is_training()) {
      // forward() drops the [B, H, T, T] weights; only the diagonal multiplies a nonzero weight.
      const double p = multihead_attn->dropout;
      torch::Tensor diagonal =
          v.device().is_cpu()
              ? dropout_noise_diagonal(b, heads, t, p).to(v.scalar_type())
              : phonemenet::dropout(torch::ones({b, heads, t, t}, v.options()), p, true).diagonal(0, 2, 3);
      v = merge_heads(split_heads(v, heads) * diagonal.unsqueeze(3));
    }
    return multihead_attn->out_proj(v);
  });
}

DecoderLayerCache TransformerDecoderLayerImpl::start(const torch::Tensor& memory) {
  DecoderLayerCache cache;
  cache.memory = multihead_attn->project_kv(memory, memory);
  return cache;
}

torch::Tensor TransformerDecoderLayerImpl::step(const torch::Tensor& x, DecoderLayerCache& cache,
                                                const torch::Tensor& self_bias,
                                                const torch::Tensor& memory_blocked,
                                                const torch::Tensor& memory_padding) {
  TORCH_CHECK(x.dim() == 3 && x.size(1) == 1, "decoder step expects x [B, 1, C], got ", x.sizes());
  AttentionCache kv = self_attn->project_kv(x, x);
  if (cache.self.keys.defined()) {
    cache.self.keys = torch::cat({cache.self.keys, kv.keys}, 2);
    cache.self.values = torch::cat({cache.self.values, kv.values}, 2);
  } else {
    cache.self = kv;
  }
  torch::Tensor self_out = self_attn->attend(x, cache.self, self_bias, torch::Tensor(), torch::Tensor());
  return feed_forward_and_norms(x, self_out, [&](const torch::Tensor& y) {
    return multihead_attn->attend(y, cache.memory, torch::Tensor(), memory_blocked, memory_padding);
  });
}

DecoderLayerCache TransformerDecoderLayerImpl::start_diagonal(const torch::Tensor& memory,
                                                              const torch::Tensor& memory_padding,
                                                              int64_t band) {
  using transformer_detail::split_heads;
  TORCH_CHECK(memory.dim() == 3 && memory.size(2) == channels, "decoder start expects memory [B, S, ",
              channels, "], got ", memory.sizes());
  TORCH_CHECK(band >= 0, "alignment band must be >= 0, got ", band);
  const int64_t b = memory.size(0), s = memory.size(1), c = channels;
  DecoderLayerCache cache;
  cache.self.keys = torch::empty({b, heads, s, c / heads}, memory.options());
  cache.self.values = torch::empty({b, heads, s, c / heads}, memory.options());
  cache.filled = 0;
  if (band > 0) {
    cache.band = band;
    cache.memory = multihead_attn->project_kv(memory, memory);
    cache.memory_padding = memory_padding;
    return cache;
  }
  torch::Tensor v = torch::nn::functional::linear(memory, multihead_attn->in_proj_weight.slice(0, 2 * c),
                                                  multihead_attn->in_proj_bias.slice(0, 2 * c));
  if (memory_padding.defined()) v = v.masked_fill(memory_padding.unsqueeze(2), 0.0);
  cache.cross_out = multihead_attn->out_proj(v).contiguous();  // padded: out_proj(0) = bias
  return cache;
}

torch::Tensor TransformerDecoderLayerImpl::cached_cross(const torch::Tensor& y,
                                                        const DecoderLayerCache& cache, int64_t t) {
  const int64_t n = y.size(1);
  if (cache.band == 0) return cache.cross_out.narrow(1, t, n);
  const int64_t s = cache.memory.keys.size(2), band = cache.band;
  const int64_t lo = std::max<int64_t>(0, t - band), hi = std::min<int64_t>(s, t + n + band);
  const auto lopt = torch::TensorOptions().dtype(torch::kLong).device(y.device());
  const torch::Tensor blocked =
      (torch::arange(t, t + n, lopt).unsqueeze(1) - torch::arange(lo, hi, lopt).unsqueeze(0)).abs() > band;
  const AttentionCache window{cache.memory.keys.narrow(2, lo, hi - lo),
                              cache.memory.values.narrow(2, lo, hi - lo)};
  const torch::Tensor padding =
      cache.memory_padding.defined() ? cache.memory_padding.narrow(1, lo, hi - lo) : torch::Tensor();
  return multihead_attn->attend(y, window, torch::Tensor(), blocked, padding);
}

torch::Tensor TransformerDecoderLayerImpl::step_diagonal(const torch::Tensor& x, DecoderLayerCache& cache,
                                                         const torch::Tensor& self_bias) {
  using transformer_detail::merge_heads;
  using transformer_detail::split_heads;
  TORCH_CHECK(x.dim() == 3 && x.size(1) >= 1 && x.size(2) == channels, "decoder step expects x [B, n, ",
              channels, "], got ", x.sizes());
  const int64_t t = cache.filled, n = x.size(1);
  TORCH_CHECK((cache.cross_out.defined() || cache.memory.keys.defined()) && t + n <= cache.self.keys.size(2),
              "decoder step_diagonal: cache not started with start_diagonal, or ", t, " + ", n,
              " frames exceed ", cache.self.keys.defined() ? cache.self.keys.size(2) : 0);
  // One GEMV/GEMM over the whole in_proj (q|k|v rows) instead of three.
  std::vector<torch::Tensor> qkv = dense(x, self_attn->in_proj_weight, self_attn->in_proj_bias).chunk(3, -1);
  cache.self.keys.narrow(2, t, n).copy_(split_heads(qkv[1], heads));
  cache.self.values.narrow(2, t, n).copy_(split_heads(qkv[2], heads));
  cache.filled = t + n;
  const double scale = 1.0 / std::sqrt(static_cast<double>(channels / heads));
  torch::Tensor att = transformer_detail::attention(
      split_heads(qkv[0], heads), cache.self.keys.narrow(2, 0, t + n), cache.self.values.narrow(2, 0, t + n),
      scale, self_bias, torch::Tensor(), torch::Tensor(), 0.0, false);
  const torch::nn::Linear& out = self_attn->out_proj;
  torch::Tensor y = norm1(x + dense(merge_heads(att), out->weight, out->bias));
  y = norm2(y + cached_cross(y, cache, t));
  torch::Tensor h = torch::relu(dense(y, linear1->weight, linear1->bias));
  return norm3(y + dense(h, linear2->weight, linear2->bias));
}

torch::Tensor TransformerDecoderLayerImpl::forward_diagonal(const torch::Tensor& x,
                                                            const DecoderLayerCache& cache,
                                                            const torch::Tensor& self_bias,
                                                            const torch::Tensor& self_padding) {
  TORCH_CHECK(x.dim() == 3 && x.size(2) == channels &&
                  (cache.cross_out.defined() || cache.memory.keys.defined()) &&
                  x.size(1) <= cache.self.keys.size(2),
              "decoder forward_diagonal expects x [B, T <= S, ", channels,
              "] and a start_diagonal cache, got ", x.sizes());
  torch::Tensor y = norm1(x + self_attn(x, x, x, self_bias, torch::Tensor(), self_padding));
  y = norm2(y + cached_cross(y, cache, 0));
  return norm3(y + linear2(torch::relu(linear1(y))));
}

// ---- TransformerEncoderLayer ----
TransformerEncoderLayerImpl::TransformerEncoderLayerImpl(int64_t c, int64_t h, int64_t f, double p)
    : channels(c), heads(h), ffn(f), dropout(p) {
  reset();
}

void TransformerEncoderLayerImpl::reset() {
  self_attn = register_module("self_attn", MultiheadAttention(channels, heads, dropout));
  linear1 = register_module("linear1", torch::nn::Linear(channels, ffn));
  linear2 = register_module("linear2", torch::nn::Linear(ffn, channels));
  norm1 = register_module("norm1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({channels}).eps(1e-5)));
  norm2 = register_module("norm2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({channels}).eps(1e-5)));
}

torch::Tensor TransformerEncoderLayerImpl::forward(const torch::Tensor& x, const torch::Tensor& padding) {
  const bool tr = is_training();
  torch::Tensor y = norm1(
      x + phonemenet::dropout(self_attn(x, x, x, torch::Tensor(), torch::Tensor(), padding), dropout, tr));
  torch::Tensor h = linear2(phonemenet::dropout(torch::relu(linear1(y)), dropout, tr));
  return norm2(y + phonemenet::dropout(h, dropout, tr));
}

TransformerEncoderImpl::TransformerEncoderImpl(int64_t n, int64_t c, int64_t h, int64_t f, double p)
    : num_layers(n), channels(c), heads(h), ffn(f), dropout(p) {
  reset();
}

void TransformerEncoderImpl::reset() {
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < num_layers; ++i)
    layers->push_back(TransformerEncoderLayer(channels, heads, ffn, dropout));
}

torch::Tensor TransformerEncoderImpl::forward(const torch::Tensor& x, const torch::Tensor& padding) {
  torch::Tensor y = x;
  for (size_t i = 0; i < layers->size(); ++i)
    y = layers[i]->as<TransformerEncoderLayerImpl>()->forward(y, padding);
  return y;
}

// ---- CodeTalker blocks ----
namespace transformer_detail {

CtAttentionImpl::CtAttentionImpl(int64_t c, int64_t h, double s) : channels(c), heads(h), scale(s) {
  reset();
}

void CtAttentionImpl::reset() {
  TORCH_CHECK(channels >= 1 && heads >= 1 && channels % heads == 0, heads, " heads do not divide width ",
              channels);
  to_qkv = register_module("to_qkv",
                           torch::nn::Linear(torch::nn::LinearOptions(channels, 3 * channels).bias(false)));
  to_out = register_module("to_out", torch::nn::Linear(channels, channels));
}

torch::Tensor CtAttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& key_padding,
                                       const torch::Tensor& blocked) {
  std::vector<torch::Tensor> qkv = to_qkv(x).chunk(3, -1);
  torch::Tensor out =
      attention(split_heads(qkv[0], heads), split_heads(qkv[1], heads), split_heads(qkv[2], heads), scale,
                torch::Tensor(), blocked, key_padding, 0.0, false);
  return to_out(merge_heads(out));
}

CtMlpImpl::CtMlpImpl(int64_t c, int64_t h) : channels(c), hidden(h) {
  reset();
}

void CtMlpImpl::reset() {
  l1 = register_module("l1", torch::nn::Linear(channels, hidden));
  l2 = register_module("l2", torch::nn::Linear(hidden, channels));
}

torch::Tensor CtMlpImpl::forward(const torch::Tensor& x) {
  return l2(gelu_tanh(l1(x)));
}

CtNormImpl::CtNormImpl(int64_t c, int64_t h, double s, int64_t m)
    : channels(c), heads(h), mlp_hidden(m), scale(s) {
  reset();
}

void CtNormImpl::reset() {
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({channels}).eps(1e-5)));
  if (mlp_hidden == 0)
    attention = register_module("fn", CtAttention(channels, heads, scale));
  else
    mlp = register_module("fn", CtMlp(channels, mlp_hidden));
}

torch::Tensor CtNormImpl::forward(const torch::Tensor& x, const torch::Tensor& key_padding,
                                  const torch::Tensor& blocked) {
  torch::Tensor y = norm(x);
  return attention ? attention(y, key_padding, blocked) : mlp(y);
}

// The keys each query may not see under a look-back window: blocked[i][j] = j > q_i or j < q_i − window,
// q_i = first_query + i. [queries, keys] bool; undefined for window < 0.
torch::Tensor window_blocked(int64_t first_query, int64_t queries, int64_t keys, int64_t window,
                             const torch::Device& device) {
  if (window < 0) return torch::Tensor();
  const torch::Tensor q =
      torch::arange(first_query, first_query + queries, torch::dtype(torch::kInt64).device(device));
  const torch::Tensor k = torch::arange(keys, torch::dtype(torch::kInt64).device(device));
  const torch::Tensor d = q.unsqueeze(1) - k.unsqueeze(0);  // query − key
  return (d < 0) | (d > window);
}

CtResidualImpl::CtResidualImpl(int64_t c, int64_t h, double s, int64_t m)
    : channels(c), heads(h), mlp_hidden(m), scale(s) {
  reset();
}

void CtResidualImpl::reset() {
  fn = register_module("fn", CtNorm(channels, heads, scale, mlp_hidden));
}

}  // namespace transformer_detail

CtTransformerImpl::CtTransformerImpl(int64_t n, int64_t c, int64_t h, int64_t m, double s)
    : num_layers(n), channels(c), heads(h), mlp_hidden(m), scale(s) {
  reset();
}

void CtTransformerImpl::reset() {
  TORCH_CHECK(mlp_hidden >= 1, "MLP width must be >= 1, got ", mlp_hidden);
  blocks = register_module("blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < num_layers; ++i) {
    blocks->push_back(transformer_detail::CtResidual(channels, heads, scale, 0));
    blocks->push_back(transformer_detail::CtResidual(channels, heads, scale, mlp_hidden));
  }
}

torch::Tensor CtTransformerImpl::forward(const torch::Tensor& x, const torch::Tensor& key_padding) {
  const torch::Tensor blocked =
      transformer_detail::window_blocked(0, x.size(1), x.size(1), window, x.device());
  torch::Tensor y = x;
  for (size_t i = 0; i < blocks->size(); ++i)
    y = blocks[i]->as<transformer_detail::CtResidualImpl>()->forward(y, key_padding, blocked);
  return y;
}

torch::Tensor CtTransformerImpl::forward_at(const torch::Tensor& x, const torch::Tensor& key_padding,
                                            int64_t index) {
  using namespace transformer_detail;
  TORCH_CHECK(x.dim() == 3 && index >= 0 && index < x.size(1), "forward_at: index ", index, " outside the ",
              x.size(1), " frames of ", x.sizes());
  if (blocks->size() < 2) return x.select(1, index);
  torch::Tensor y = x;
  const size_t last = blocks->size() - 2;
  const torch::Tensor blocked = window_blocked(0, x.size(1), x.size(1), window, x.device());
  for (size_t i = 0; i < last; ++i) y = blocks[i]->as<CtResidualImpl>()->forward(y, key_padding, blocked);
  CtNormImpl& att_block = *blocks[last]->as<CtResidualImpl>()->fn;
  CtAttentionImpl& att = *att_block.attention;
  const int64_t c = channels;
  torch::Tensor h = att_block.norm(y);
  torch::Tensor kv = torch::nn::functional::linear(h, att.to_qkv->weight.slice(0, c));  // [B, T, 2C]
  torch::Tensor q = dense(h.narrow(1, index, 1), att.to_qkv->weight.slice(0, 0, c), torch::Tensor());
  std::vector<torch::Tensor> k_v = kv.chunk(2, -1);
  torch::Tensor o = attention(split_heads(q, heads), split_heads(k_v[0], heads), split_heads(k_v[1], heads),
                              scale, torch::Tensor(), window_blocked(index, 1, x.size(1), window, x.device()),
                              key_padding, 0.0, false);
  torch::Tensor row = y.narrow(1, index, 1) + dense(merge_heads(o), att.to_out->weight, att.to_out->bias);
  CtNormImpl& mlp_block = *blocks[last + 1]->as<CtResidualImpl>()->fn;  // [B, 1, C] rows: GEMV when B = 1
  const CtMlpImpl& mlp = *mlp_block.mlp;
  torch::Tensor m = gelu_tanh(dense(mlp_block.norm(row), mlp.l1->weight, mlp.l1->bias));
  return (row + dense(m, mlp.l2->weight, mlp.l2->bias)).squeeze(1);
}

torch::Tensor CtTransformerImpl::step(const torch::Tensor& x, std::vector<torch::Tensor>& keys,
                                      std::vector<torch::Tensor>& values) {
  using namespace transformer_detail;
  TORCH_CHECK(window >= 0, "CtTransformer::step needs a look-back window (the causal decoder)");
  TORCH_CHECK(x.dim() == 2 && x.size(1) == channels, "CtTransformer::step expects x [B, ", channels,
              "], got ", x.sizes());
  const size_t n_att = blocks->size() / 2;
  if (keys.empty()) keys.resize(n_att), values.resize(n_att);
  TORCH_CHECK(keys.size() == n_att && values.size() == n_att, "CtTransformer::step: ", keys.size(),
              " caches for ", n_att, " attention blocks");
  const int64_t c = channels;
  torch::Tensor row = x.unsqueeze(1);  // [B, 1, C]
  for (size_t l = 0; l < n_att; ++l) {
    CtNormImpl& att_block = *blocks[2 * l]->as<CtResidualImpl>()->fn;
    CtAttentionImpl& att = *att_block.attention;
    torch::Tensor qkv = dense(att_block.norm(row), att.to_qkv->weight, torch::Tensor());  // [B, 1, 3C]
    torch::Tensor k = split_heads(qkv.narrow(2, c, c), heads),
                  v = split_heads(qkv.narrow(2, 2 * c, c), heads);
    keys[l] = keys[l].defined() ? torch::cat({keys[l], k}, 2) : k;
    values[l] = values[l].defined() ? torch::cat({values[l], v}, 2) : v;
    if (keys[l].size(2) > window + 1) {  // frame t sees t − window .. t
      keys[l] = keys[l].narrow(2, keys[l].size(2) - window - 1, window + 1).contiguous();
      values[l] = values[l].narrow(2, values[l].size(2) - window - 1, window + 1).contiguous();
    }
    torch::Tensor o = attention(split_heads(qkv.narrow(2, 0, c), heads), keys[l], values[l], scale,
                                torch::Tensor(), torch::Tensor(), torch::Tensor(), 0.0, false);
    row = row + dense(merge_heads(o), att.to_out->weight, att.to_out->bias);
    CtNormImpl& mlp_block = *blocks[2 * l + 1]->as<CtResidualImpl>()->fn;
    const CtMlpImpl& mlp = *mlp_block.mlp;
    row = row + dense(gelu_tanh(dense(mlp_block.norm(row), mlp.l1->weight, mlp.l1->bias)), mlp.l2->weight,
                      mlp.l2->bias);
  }
  return row.squeeze(1);
}

torch::Tensor decode_layers(torch::nn::ModuleList& layers, torch::Tensor x, const torch::Tensor& memory,
                            int64_t heads, int64_t period, const torch::Tensor& padding,
                            const torch::Tensor& memory_padding, bool shortcut, int64_t band) {
  const int64_t frames = x.size(1);
  const torch::Tensor self_bias = biased_causal_mask(heads, frames, period, x.device());
  if (shortcut && band == 0 &&
      memory.size(1) == frames) {  // one memory frame per output frame: the diagonal shortcut
    for (size_t i = 0; i < layers->size(); ++i)
      x = layers[i]->as<TransformerDecoderLayerImpl>()->forward_aligned(x, memory, self_bias, padding,
                                                                        memory_padding);
    return x;
  }
  const torch::Tensor blocked = alignment_mask(frames, memory.size(1), x.device(), band);
  for (size_t i = 0; i < layers->size(); ++i)
    x = layers[i]->as<TransformerDecoderLayerImpl>()->forward(x, memory, self_bias, blocked, padding,
                                                              memory_padding);
  return x;
}

std::vector<DecoderLayerCache> start_layers(torch::nn::ModuleList& layers, const torch::Tensor& memory) {
  std::vector<DecoderLayerCache> caches;
  for (size_t i = 0; i < layers->size(); ++i)
    caches.push_back(layers[i]->as<TransformerDecoderLayerImpl>()->start(memory));
  return caches;
}

torch::Tensor step_layers(torch::nn::ModuleList& layers, torch::Tensor x,
                          std::vector<DecoderLayerCache>& caches, const torch::Tensor& slopes, int64_t t,
                          int64_t frames, int64_t period, const torch::Tensor& memory_padding, int64_t band) {
  const StepMasks m = step_masks(slopes, t, frames, period, band);
  for (size_t i = 0; i < layers->size(); ++i)
    x = layers[i]->as<TransformerDecoderLayerImpl>()->step(x, caches[i], m.self_bias, m.blocked,
                                                           memory_padding);
  return x;
}

}  // namespace phonemenet
