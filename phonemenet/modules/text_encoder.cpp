#include "phonemenet/modules/text_encoder.h"

#include <torch/nn/functional/activation.h>
#include <torch/nn/functional/padding.h>
#include <torch/nn/init.h>
#include <torch/nn/modules/activation.h>

#include <cmath>
#include <limits>
#include <string>

#include "phonemenet/core/timing.h"
#include "phonemenet/modules/functional.h"

namespace phonemenet {

namespace text_encoder_detail {

namespace F = torch::nn::functional;

// ---- SbConv1d ----
SbConv1dImpl::SbConv1dImpl(int64_t in, int64_t out, int64_t k)
    : in_channels(in), out_channels(out), kernel(k) {
  reset();
}
void SbConv1dImpl::reset() {
  TORCH_CHECK(kernel >= 1 && kernel % 2 == 1, "convolution kernel must be odd and positive, got ", kernel);
  conv =
      register_module("conv", torch::nn::Conv1d(torch::nn::Conv1dOptions(in_channels, out_channels, kernel)));
}
torch::Tensor SbConv1dImpl::forward(const torch::Tensor& x, const torch::Tensor& lengths) {
  TORCH_CHECK(x.dim() == 3 && x.size(2) == in_channels, "SbConv1d expects [B, T, ", in_channels, "], got ",
              x.sizes());
  torch::Tensor xt = reflect_pad_channels_first(x.transpose(1, 2), lengths, (kernel - 1) / 2);
  return conv(xt).transpose(1, 2);
}

// ---- SbLayerNorm / SbLinear / SbEmbedding / EncoderPreNet ----
SbLayerNormImpl::SbLayerNormImpl(int64_t c, double e) : channels(c), eps(e) {
  reset();
}
void SbLayerNormImpl::reset() {
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({channels}).eps(eps)));
}

SbLinearImpl::SbLinearImpl(int64_t in, int64_t out) : in_features(in), out_features(out) {
  reset();
}
void SbLinearImpl::reset() {
  w = register_module("w", torch::nn::Linear(in_features, out_features));
}

SbEmbeddingImpl::SbEmbeddingImpl(int64_t v, int64_t c, int64_t p)
    : vocab_size(v), channels(c), padding_idx(p) {
  reset();
}
void SbEmbeddingImpl::reset() {
  TORCH_CHECK(vocab_size >= 1, "vocab_size must be positive, got ", vocab_size);
  TORCH_CHECK(padding_idx >= 0 && padding_idx < vocab_size, "padding_idx ", padding_idx, " is outside 0..",
              vocab_size - 1);
  Embedding = register_module(
      "Embedding",
      torch::nn::Embedding(torch::nn::EmbeddingOptions(vocab_size, channels).padding_idx(padding_idx)));
}

EncoderPreNetImpl::EncoderPreNetImpl(int64_t v, int64_t c, int64_t p)
    : vocab_size(v), channels(c), padding_idx(p) {
  reset();
}
void EncoderPreNetImpl::reset() {
  token_embedding = register_module("token_embedding", SbEmbedding(vocab_size, channels, padding_idx));
}

// ---- attention ----
PackedAttentionImpl::PackedAttentionImpl(int64_t c, int64_t h, double d) : channels(c), heads(h), dropout(d) {
  reset();
}
void PackedAttentionImpl::reset() {
  TORCH_CHECK(heads >= 1 && channels % heads == 0, "heads (", heads, ") must divide d_model (", channels,
              ")");
  in_proj_weight = register_parameter("in_proj_weight", torch::empty({3 * channels, channels}));
  in_proj_bias = register_parameter("in_proj_bias", torch::zeros({3 * channels}));
  out_proj = register_module("out_proj", torch::nn::Linear(channels, channels));
  torch::NoGradGuard no_grad;
  torch::nn::init::xavier_uniform_(in_proj_weight);
  out_proj->bias.zero_();
}
torch::Tensor PackedAttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& key_padding) {
  TORCH_CHECK(x.dim() == 3 && x.size(2) == channels, "attention expects [B, S, ", channels, "], got ",
              x.sizes());
  const int64_t batch = x.size(0), len = x.size(1), head_dim = channels / heads;
  // [B, S, 3C] → 3 × [B, H, S, D]
  auto qkv = torch::linear(x, in_proj_weight, in_proj_bias).view({batch, len, 3, heads, head_dim});
  qkv = qkv.permute({2, 0, 3, 1, 4});
  torch::Tensor q = qkv[0] * (1.0 / std::sqrt(static_cast<double>(head_dim)));
  torch::Tensor scores = torch::matmul(q, qkv[1].transpose(-2, -1));  // [B, H, S, S]
  if (key_padding.defined())
    scores =
        scores.masked_fill(key_padding.view({batch, 1, 1, len}), -std::numeric_limits<float>::infinity());
  torch::Tensor weights = torch::softmax(scores, -1);
  weights = phonemenet::dropout(weights, dropout, is_training());
  torch::Tensor out = torch::matmul(weights, qkv[2]);  // [B, H, S, D]
  return out_proj(out.transpose(1, 2).reshape({batch, len, channels}));
}

SbSelfAttentionImpl::SbSelfAttentionImpl(int64_t c, int64_t h, double d) : channels(c), heads(h), dropout(d) {
  reset();
}
void SbSelfAttentionImpl::reset() {
  att = register_module("att", PackedAttention(channels, heads, dropout));
}

// ---- FFT block and stack ----
FftBlockImpl::FftBlockImpl(const TextEncoderOptions& o) : options(o) {
  reset();
}
void FftBlockImpl::reset() {
  const auto& o = options;
  TORCH_CHECK(o.ffn_kernels().size() == 2, "ffn_kernels must hold 2 kernel sizes, got ",
              o.ffn_kernels().size());
  self_att = register_module("self_att", SbSelfAttention(o.d_model(), o.heads(), o.dropout()));
  pos_ffn = register_module(
      "pos_ffn",
      torch::nn::ModuleList(SbConv1d(o.d_model(), o.ffn_dim(), o.ffn_kernels()[0]), torch::nn::ReLU(),
                            SbConv1d(o.ffn_dim(), o.d_model(), o.ffn_kernels()[1])));
  norm1 = register_module("norm1", SbLayerNorm(o.d_model(), o.norm_eps()));
  norm2 = register_module("norm2", SbLayerNorm(o.d_model(), o.norm_eps()));
}
torch::Tensor FftBlockImpl::forward(const torch::Tensor& x, const torch::Tensor& lengths,
                                    const torch::Tensor& key_padding) {
  const double p = options.dropout();
  const bool tr = is_training();
  torch::Tensor h = self_att(norm1(x), key_padding);
  torch::Tensor y = x + phonemenet::dropout(h, p, tr);
  auto& ffn_in = *pos_ffn->ptr<SbConv1dImpl>(0);
  auto& ffn_out = *pos_ffn->ptr<SbConv1dImpl>(2);
  h = ffn_out.forward(torch::relu(ffn_in.forward(norm2(y), lengths)), lengths);
  return y + phonemenet::dropout(h, p, tr);
}

TransformerStackImpl::TransformerStackImpl(const TextEncoderOptions& o) : options(o) {
  reset();
}
void TransformerStackImpl::reset() {
  TORCH_CHECK(options.layers() >= 1, "layers must be positive, got ", options.layers());
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < options.layers(); ++i) layers->push_back(FftBlock(options));
  norm = register_module("norm", SbLayerNorm(options.d_model(), options.norm_eps()));
}
torch::Tensor TransformerStackImpl::forward(const torch::Tensor& x, const torch::Tensor& lengths,
                                            const torch::Tensor& key_padding) {
  torch::Tensor y = x;
  for (const auto& layer : *layers) y = layer->as<FftBlockImpl>()->forward(y, lengths, key_padding);
  return norm(y);
}

}  // namespace text_encoder_detail

torch::Tensor log_durations_to_mel_frames(const torch::Tensor& log_durations) {
  return torch::clamp_min(torch::expm1(log_durations), 0.0);
}

torch::Tensor mel_frames_to_video_frames(const torch::Tensor& mel_frames, double fps, double sample_rate,
                                         double hop_length) {
  TORCH_CHECK(mel_frames.dim() == 1, "mel_frames must be [S], got ", mel_frames.sizes());
  TORCH_CHECK(fps > 0 && sample_rate > 0 && hop_length > 0,
              "fps, sample_rate and hop_length must be positive");
  torch::Tensor m = mel_frames.to(torch::kCPU, torch::kDouble).contiguous();
  const double* d = m.data_ptr<double>();
  for (int64_t k = 0; k < m.size(0); ++k)
    TORCH_CHECK(std::isfinite(d[k]) && d[k] >= 0, "mel_frames[", k, "] = ", d[k],
                " is not a finite value >= 0");
  const std::vector<int64_t> counts =
      round_cumulative(std::vector<double>(d, d + m.size(0)), fps * hop_length / sample_rate, "mel_frames");
  torch::Tensor out = torch::tensor(counts, torch::kLong);
  return out;
}

// ---- DurationPredictor ----
DurationPredictorImpl::DurationPredictorImpl(DurationPredictorOptions o) : options(std::move(o)) {
  reset();
}
void DurationPredictorImpl::reset() {
  const auto& o = options;
  conv1 = register_module("conv1", text_encoder_detail::SbConv1d(o.channels(), o.channels(), o.kernel()));
  conv2 = register_module("conv2", text_encoder_detail::SbConv1d(o.channels(), o.channels(), o.kernel()));
  ln1 = register_module("ln1", text_encoder_detail::SbLayerNorm(o.channels(), o.norm_eps()));
  ln2 = register_module("ln2", text_encoder_detail::SbLayerNorm(o.channels(), o.norm_eps()));
  linear = register_module("linear", text_encoder_detail::SbLinear(o.channels(), 1));
}
torch::Tensor DurationPredictorImpl::forward(const torch::Tensor& hidden, const torch::Tensor& mask) {
  TORCH_CHECK(hidden.dim() == 3 && hidden.size(2) == options.channels(), "duration predictor expects [B, S, ",
              options.channels(), "], got ", hidden.sizes());
  TORCH_CHECK(mask.dim() == 2 && mask.size(0) == hidden.size(0) && mask.size(1) == hidden.size(1) &&
                  mask.scalar_type() == torch::kBool,
              "mask must be bool [B, S] = ", hidden.sizes().slice(0, 2), ", got ", mask.scalar_type(), " ",
              mask.sizes());
  const torch::Tensor lengths = mask.sum(1);
  const torch::Tensor m = mask.unsqueeze(-1).to(hidden.dtype());
  namespace F = torch::nn::functional;
  const double p = options.dropout();
  const bool tr = is_training();
  torch::Tensor x = phonemenet::dropout(ln1(torch::relu(conv1(hidden * m, lengths))), p, tr);
  x = phonemenet::dropout(ln2(torch::relu(conv2(x * m, lengths))), p, tr);
  return linear(x * m).squeeze(-1) * mask.to(hidden.dtype());
}
void DurationPredictorImpl::pretty_print(std::ostream& s) const {
  s << "phonemenet::DurationPredictor(channels=" << options.channels() << ", kernel=" << options.kernel()
    << ", dropout=" << options.dropout() << ")";
}

// ---- TextEncoder ----
TextEncoderImpl::TextEncoderImpl(TextEncoderOptions o) : options(std::move(o)) {
  reset();
}

void TextEncoderImpl::reset() {
  const auto& o = options;
  TORCH_CHECK(o.d_model() >= 2 && o.d_model() % 2 == 0, "d_model must be even and >= 2, got ", o.d_model());
  TORCH_CHECK(o.ffn_dim() >= 1, "ffn_dim must be positive, got ", o.ffn_dim());
  TORCH_CHECK(o.dropout() >= 0 && o.dropout() < 1, "dropout must be in [0, 1), got ", o.dropout());
  TORCH_CHECK(o.duration_dropout() >= 0 && o.duration_dropout() < 1,
              "duration_dropout must be in [0, 1), got ", o.duration_dropout());
  pre_net = register_module("encPreNet",
                            text_encoder_detail::EncoderPreNet(o.vocab_size(), o.d_model(), o.padding_idx()));
  encoder = register_module("encoder", text_encoder_detail::TransformerStack(o));
  duration_predictor = register_module("durPred", DurationPredictor(DurationPredictorOptions(o.d_model())
                                                                        .kernel(o.duration_kernel())
                                                                        .dropout(o.duration_dropout())
                                                                        .norm_eps(o.duration_norm_eps())));
  if (frozen_) set_frozen(true);
}

TextEncoderOutput TextEncoderImpl::encode(const torch::Tensor& tokens, const torch::Tensor& lengths) {
  TORCH_CHECK(tokens.dim() == 2 && tokens.scalar_type() == torch::kLong, "tokens must be int64 [B, S], got ",
              tokens.scalar_type(), " ", tokens.sizes());
  const int64_t batch = tokens.size(0), len = tokens.size(1);
  TORCH_CHECK(batch >= 1 && len >= 1, "tokens must be non-empty, got ", tokens.sizes());
  host_lengths(lengths, batch, len);  // validates
  const int64_t lo = tokens.min().item<int64_t>(), hi = tokens.max().item<int64_t>();
  TORCH_CHECK(lo >= 0 && hi < options.vocab_size(), "token ids must lie in 0..", options.vocab_size() - 1,
              ", got min ", lo, " max ", hi);
  const torch::Tensor dev_lengths = lengths.to(tokens.device(), torch::kLong);
  TextEncoderOutput out;
  out.mask = torch::arange(len, tokens.options()).unsqueeze(0) < dev_lengths.unsqueeze(1);  // [B, S]
  const torch::Tensor m = out.mask.unsqueeze(-1).to(torch::kFloat);
  torch::Tensor x = pre_net(tokens);
  x = (x + sinusoidal_positions(len, options.d_model(), x.device()).unsqueeze(0)) * m;
  x = encoder(x, dev_lengths, out.mask.logical_not());
  out.hidden = x * m;
  return out;
}

TextEncoderOutput TextEncoderImpl::forward(const torch::Tensor& tokens, const torch::Tensor& lengths) {
  TextEncoderOutput out = encode(tokens, lengths);
  out.log_durations = duration_predictor(out.hidden, out.mask);
  return out;
}

void TextEncoderImpl::set_frozen(bool frozen) {
  frozen_ = frozen;
  for (auto& p : parameters()) p.set_requires_grad(!frozen);
  if (frozen) Module::train(false);
}

void TextEncoderImpl::train(bool on) {
  Module::train(on && !frozen_);
}

void TextEncoderImpl::pretty_print(std::ostream& s) const {
  const auto& o = options;
  s << "phonemenet::TextEncoder(vocab=" << o.vocab_size() << ", d_model=" << o.d_model()
    << ", layers=" << o.layers() << ", heads=" << o.heads() << ", ffn=" << o.ffn_dim() << ", kernels=["
    << o.ffn_kernels()[0] << ", " << o.ffn_kernels()[1] << "], dropout=" << o.dropout()
    << (frozen_ ? ", frozen" : "") << ")";
}

std::vector<std::string> speechbrain_encoder_keys(int64_t layers) {
  std::vector<std::string> keys{"encPreNet.token_embedding.Embedding.weight"};
  for (int64_t i = 0; i < layers; ++i) {
    const std::string p = "encoder.layers." + std::to_string(i) + ".";
    for (const char* k :
         {"self_att.att.in_proj_weight", "self_att.att.in_proj_bias", "self_att.att.out_proj.weight",
          "self_att.att.out_proj.bias", "pos_ffn.0.conv.weight", "pos_ffn.0.conv.bias",
          "pos_ffn.2.conv.weight", "pos_ffn.2.conv.bias", "norm1.norm.weight", "norm1.norm.bias",
          "norm2.norm.weight", "norm2.norm.bias"})
      keys.push_back(p + k);
  }
  for (const char* k : {"encoder.norm.norm.weight", "encoder.norm.norm.bias", "durPred.conv1.conv.weight",
                        "durPred.conv1.conv.bias", "durPred.conv2.conv.weight", "durPred.conv2.conv.bias",
                        "durPred.ln1.norm.weight", "durPred.ln1.norm.bias", "durPred.ln2.norm.weight",
                        "durPred.ln2.norm.bias", "durPred.linear.w.weight", "durPred.linear.w.bias"})
    keys.emplace_back(k);
  return keys;
}

}  // namespace phonemenet
