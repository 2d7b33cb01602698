#include "phonemenet/modules/wav2vec2.h"

#include <torch/nn/functional/activation.h>
#include <torch/nn/functional/conv.h>
#include <torch/nn/functional/upsampling.h>
#include <torch/nn/init.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>

#include "phonemenet/core/errors.h"
#include "phonemenet/modules/functional.h"
#include "phonemenet/modules/weights.h"

namespace phonemenet {

namespace F = torch::nn::functional;

std::vector<Wav2Vec2ConvLayer> wav2vec2_base_conv_layers() {
  std::vector<Wav2Vec2ConvLayer> layers{{512, 10, 5}};
  for (int i = 0; i < 4; ++i) layers.push_back({512, 3, 2});
  for (int i = 0; i < 2; ++i) layers.push_back({512, 2, 2});
  return layers;
}

namespace wav2vec2_detail {

namespace {

// Hugging Face's initialisation of linear layers: N(0, 0.02), zero bias.
torch::nn::Linear make_linear(int64_t in, int64_t out) {
  torch::nn::Linear l(in, out);
  torch::NoGradGuard no_grad;
  l->weight.normal_(0.0, 0.02);
  l->bias.zero_();
  return l;
}

torch::nn::LayerNorm make_layer_norm(int64_t channels, double eps) {
  return torch::nn::LayerNorm(torch::nn::LayerNormOptions({channels}).eps(eps));
}

}  // namespace

// ---- ConvLayer ----
ConvLayerImpl::ConvLayerImpl(int64_t in, Wav2Vec2ConvLayer l, bool b, bool gn, double e)
    : in_channels(in), layer(l), bias(b), group_norm(gn), eps(e) {
  reset();
}
void ConvLayerImpl::reset() {
  TORCH_CHECK(layer.channels >= 1 && layer.kernel >= 1 && layer.stride >= 1,
              "wav2vec2 conv layer needs positive channels, kernel and stride, got (", layer.channels, ", ",
              layer.kernel, ", ", layer.stride, ")");
  conv = register_module("conv",
                         torch::nn::Conv1d(torch::nn::Conv1dOptions(in_channels, layer.channels, layer.kernel)
                                               .stride(layer.stride)
                                               .bias(bias)));
  {
    torch::NoGradGuard no_grad;
    torch::nn::init::kaiming_normal_(conv->weight);
  }
  if (group_norm)
    layer_norm = register_module(
        "layer_norm",
        torch::nn::GroupNorm(torch::nn::GroupNormOptions(layer.channels, layer.channels).eps(eps)));
}
torch::Tensor ConvLayerImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = conv(x);
  if (group_norm) y = layer_norm(y);
  return torch::gelu(y);
}

// ---- FeatureExtractor ----
FeatureExtractorImpl::FeatureExtractorImpl(const Wav2Vec2Options& o) : options(o) {
  reset();
}
void FeatureExtractorImpl::reset() {
  TORCH_CHECK(!options.conv_layers().empty(), "wav2vec2 needs at least one conv layer");
  conv_layers = register_module("conv_layers", torch::nn::ModuleList());
  int64_t in = 1;
  for (size_t i = 0; i < options.conv_layers().size(); ++i) {
    const Wav2Vec2ConvLayer& l = options.conv_layers()[i];
    conv_layers->push_back(ConvLayer(in, l, options.conv_bias(), i == 0, options.norm_eps()));
    in = l.channels;
  }
}
torch::Tensor FeatureExtractorImpl::forward(const torch::Tensor& wave) {
  torch::Tensor x = wave.unsqueeze(1);  // [B, 1, S]
  for (const auto& layer : *conv_layers) x = layer->as<ConvLayerImpl>()->forward(x);
  return x.transpose(1, 2);  // [B, T', C]
}

// ---- FeatureProjection ----
FeatureProjectionImpl::FeatureProjectionImpl(const Wav2Vec2Options& o) : options(o) {
  reset();
}
void FeatureProjectionImpl::reset() {
  const int64_t c = options.conv_layers().back().channels;
  layer_norm = register_module("layer_norm", make_layer_norm(c, options.norm_eps()));
  projection = register_module("projection", make_linear(c, options.hidden()));
}
torch::Tensor FeatureProjectionImpl::forward(const torch::Tensor& features) {
  return phonemenet::dropout(projection(layer_norm(features)), options.feat_proj_dropout(), is_training());
}

// ---- WeightNormConv1d / PositionalConv ----
WeightNormConv1dImpl::WeightNormConv1dImpl(int64_t c, int64_t k, int64_t g)
    : channels(c), kernel(k), groups(g) {
  reset();
}
void WeightNormConv1dImpl::reset() {
  TORCH_CHECK(kernel >= 1, "pos_conv_kernel must be positive, got ", kernel);
  TORCH_CHECK(groups >= 1 && channels % groups == 0, "pos_conv_groups (", groups, ") must divide hidden (",
              channels, ")");
  const int64_t per_group = channels / groups;
  weight_v = register_parameter("weight_v", torch::empty({channels, per_group, kernel}));
  weight_g = register_parameter("weight_g", torch::empty({1, 1, kernel}));
  bias = register_parameter("bias", torch::zeros({channels}));
  torch::NoGradGuard no_grad;
  weight_v.normal_(0.0, 2.0 * std::sqrt(1.0 / static_cast<double>(kernel * per_group)));
  weight_g.copy_(weight_v.pow(2)
                     .sum(std::vector<int64_t>{0, 1}, /*keepdim=*/true)
                     .sqrt());  // effective weight = weight_v at start
}
torch::Tensor WeightNormConv1dImpl::weight() const {
  return weight_v * (weight_g / weight_v.pow(2).sum(std::vector<int64_t>{0, 1}, /*keepdim=*/true).sqrt());
}
torch::Tensor WeightNormConv1dImpl::forward(const torch::Tensor& xt) {
  return F::conv1d(xt, weight(), F::Conv1dFuncOptions().bias(bias).padding(kernel / 2).groups(groups));
}

PositionalConvImpl::PositionalConvImpl(const Wav2Vec2Options& o) : options(o) {
  reset();
}
void PositionalConvImpl::reset() {
  conv = register_module(
      "conv", WeightNormConv1d(options.hidden(), options.pos_conv_kernel(), options.pos_conv_groups()));
}
torch::Tensor PositionalConvImpl::forward(const torch::Tensor& x) {
  const int64_t frames = x.size(1);
  torch::Tensor y = conv(x.transpose(1, 2));  // [B, C, T (+1)]
  if (options.pos_conv_kernel() % 2 == 0) y = y.narrow(2, 0, frames);
  return torch::gelu(y).transpose(1, 2);
}

// ---- SelfAttention / FeedForward / EncoderLayer ----
SelfAttentionImpl::SelfAttentionImpl(const Wav2Vec2Options& o) : options(o) {
  reset();
}
void SelfAttentionImpl::reset() {
  const int64_t h = options.hidden();
  TORCH_CHECK(options.heads() >= 1 && h % options.heads() == 0, "wav2vec2 heads (", options.heads(),
              ") must divide hidden (", h, ")");
  k_proj = register_module("k_proj", make_linear(h, h));
  v_proj = register_module("v_proj", make_linear(h, h));
  q_proj = register_module("q_proj", make_linear(h, h));
  out_proj = register_module("out_proj", make_linear(h, h));
}
torch::Tensor SelfAttentionImpl::forward(const torch::Tensor& x) {
  const int64_t batch = x.size(0), len = x.size(1), heads = options.heads();
  const int64_t head_dim = options.hidden() / heads;
  auto split = [&](const torch::Tensor& t) { return t.view({batch, len, heads, head_dim}).transpose(1, 2); };
  torch::Tensor q = split(q_proj(x)) * (1.0 / std::sqrt(static_cast<double>(head_dim)));
  torch::Tensor k = split(k_proj(x)), v = split(v_proj(x));
  torch::Tensor w = torch::softmax(torch::matmul(q, k.transpose(-2, -1)), -1);  // [B, H, T, T]
  w = phonemenet::dropout(w, options.attention_dropout(), is_training());
  torch::Tensor out = torch::matmul(w, v).transpose(1, 2).reshape({batch, len, options.hidden()});
  return out_proj(out);
}

FeedForwardImpl::FeedForwardImpl(const Wav2Vec2Options& o) : options(o) {
  reset();
}
void FeedForwardImpl::reset() {
  TORCH_CHECK(options.ffn_dim() >= 1, "wav2vec2 ffn_dim must be positive, got ", options.ffn_dim());
  intermediate_dense =
      register_module("intermediate_dense", make_linear(options.hidden(), options.ffn_dim()));
  output_dense = register_module("output_dense", make_linear(options.ffn_dim(), options.hidden()));
}
torch::Tensor FeedForwardImpl::forward(const torch::Tensor& x) {
  torch::Tensor h =
      phonemenet::dropout(torch::gelu(intermediate_dense(x)), options.activation_dropout(), is_training());
  return phonemenet::dropout(output_dense(h), options.hidden_dropout(), is_training());
}

EncoderLayerImpl::EncoderLayerImpl(const Wav2Vec2Options& o) : options(o) {
  reset();
}
void EncoderLayerImpl::reset() {
  attention = register_module("attention", SelfAttention(options));
  layer_norm = register_module("layer_norm", make_layer_norm(options.hidden(), options.norm_eps()));
  feed_forward = register_module("feed_forward", FeedForward(options));
  final_layer_norm =
      register_module("final_layer_norm", make_layer_norm(options.hidden(), options.norm_eps()));
}
torch::Tensor EncoderLayerImpl::forward(const torch::Tensor& x) {
  torch::Tensor y =
      layer_norm(x + phonemenet::dropout(attention(x), options.hidden_dropout(), is_training()));
  return final_layer_norm(y + feed_forward(y));
}

// ---- Encoder ----
EncoderImpl::EncoderImpl(const Wav2Vec2Options& o) : options(o) {
  reset();
}
void EncoderImpl::reset() {
  TORCH_CHECK(options.layers() >= 1, "wav2vec2 layers must be positive, got ", options.layers());
  pos_conv_embed = register_module("pos_conv_embed", PositionalConv(options));
  layer_norm = register_module("layer_norm", make_layer_norm(options.hidden(), options.norm_eps()));
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < options.layers(); ++i) layers->push_back(EncoderLayer(options));
}
torch::Tensor EncoderImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = layer_norm(x + pos_conv_embed(x));
  y = phonemenet::dropout(y, options.hidden_dropout(), is_training());
  for (const auto& layer : *layers) {
    if (is_training() && options.layerdrop() > 0 && torch::rand({1}).item<double>() < options.layerdrop())
      continue;  // LayerDrop
    y = layer->as<EncoderLayerImpl>()->forward(y);
  }
  return y;
}

}  // namespace wav2vec2_detail

// ---- Wav2Vec2 ----
Wav2Vec2Impl::Wav2Vec2Impl(Wav2Vec2Options o) : options(std::move(o)) {
  reset();
}
void Wav2Vec2Impl::reset() {
  TORCH_CHECK(options.hidden() >= 1, "wav2vec2 hidden must be positive, got ", options.hidden());
  TORCH_CHECK(options.mask_time_prob() >= 0 && options.mask_time_prob() <= 1,
              "wav2vec2 mask_time_prob must lie in [0, 1], got ", options.mask_time_prob());
  TORCH_CHECK(options.mask_time_length() >= 1, "wav2vec2 mask_time_length must be positive, got ",
              options.mask_time_length());
  TORCH_CHECK(options.layerdrop() >= 0 && options.layerdrop() < 1,
              "wav2vec2 layerdrop must lie in [0, 1), got ", options.layerdrop());
  feature_extractor = register_module("feature_extractor", wav2vec2_detail::FeatureExtractor(options));
  feature_projection = register_module("feature_projection", wav2vec2_detail::FeatureProjection(options));
  encoder = register_module("encoder", wav2vec2_detail::Encoder(options));
  masked_spec_embed = register_parameter("masked_spec_embed", torch::rand({options.hidden()}));
}

int64_t Wav2Vec2Impl::feature_frames(int64_t samples) const {
  int64_t n = samples;
  for (const auto& l : options.conv_layers()) {
    if (n < l.kernel) return 0;
    n = (n - l.kernel) / l.stride + 1;
  }
  return n;
}

int64_t Wav2Vec2Impl::receptive_field() const {
  int64_t field = 1;
  const auto& layers = options.conv_layers();
  for (auto it = layers.rbegin(); it != layers.rend(); ++it) field = (field - 1) * it->stride + it->kernel;
  return field;
}

torch::Tensor Wav2Vec2Impl::extract_features(const torch::Tensor& wave) {
  TORCH_CHECK(wave.dim() == 2, "wav2vec2 expects wave [B, S], got ", wave.sizes());
  TORCH_CHECK(wave.is_floating_point(), "wav2vec2 expects a floating-point wave, got ", wave.scalar_type());
  TORCH_CHECK(wave.size(1) >= receptive_field(), "wav2vec2 needs at least ", receptive_field(),
              " samples (one CNN frame), got ", wave.size(1));
  return feature_extractor(wave);
}

torch::Tensor Wav2Vec2Impl::mask_time(const torch::Tensor& x) {
  // SpecAugment time masking (Hugging Face's rule): per utterance, n = floor(p·T/L + u), u ~ U[0, 1),
  // at least min_masks, at most what fits; span starts drawn without replacement from 0..T−L.
  TORCH_CHECK(x.dim() == 3 && x.size(2) == options.hidden() && x.size(1) >= 1,
              "wav2vec2 mask_time expects [B, T >= 1, ", options.hidden(), "], got ", x.sizes());
  const int64_t batch = x.size(0), frames = x.size(1);
  const int64_t span = std::min(options.mask_time_length(), frames);
  const int64_t starts_available = frames - span + 1;
  torch::Tensor mask = torch::zeros({batch, frames}, torch::kBool);
  for (int64_t b = 0; b < batch; ++b) {
    const double u = torch::rand({1}).item<double>();
    int64_t n = static_cast<int64_t>(
        options.mask_time_prob() * static_cast<double>(frames) / static_cast<double>(span) + u);
    n = std::max(n, options.mask_time_min_masks());
    n = std::min({n, frames / span, starts_available});
    if (n <= 0) continue;
    torch::Tensor starts = torch::randperm(starts_available, torch::kLong).narrow(0, 0, n);
    for (int64_t i = 0; i < n; ++i) {
      const int64_t s = starts[i].item<int64_t>();
      mask[b].narrow(0, s, span).fill_(true);
    }
  }
  mask = mask.to(x.device()).unsqueeze(-1);
  return torch::where(mask, masked_spec_embed.to(x.dtype()).view({1, 1, -1}), x);
}

torch::Tensor Wav2Vec2Impl::encode(const torch::Tensor& features) {
  const int64_t c = options.conv_layers().back().channels;
  TORCH_CHECK(features.dim() == 3 && features.size(2) == c && features.size(1) >= 1,
              "wav2vec2 encode expects CNN features [B, T >= 1, ", c, "], got ", features.sizes());
  torch::Tensor h = feature_projection(features);
  if (is_training() && options.mask_time_prob() > 0) h = mask_time(h);
  return encoder(h);
}

torch::Tensor Wav2Vec2Impl::forward(const torch::Tensor& wave) {
  return encode(extract_features(wave));
}

torch::Tensor Wav2Vec2Impl::forward(const torch::Tensor& wave, int64_t frames) {
  TORCH_CHECK(frames >= 1, "wav2vec2 re-timing needs frames >= 1, got ", frames);
  return encode(retime_linear(extract_features(wave), frames));
}

void Wav2Vec2Impl::freeze_feature_extractor() {
  set_requires_grad(*feature_extractor, false);
}

void Wav2Vec2Impl::pretty_print(std::ostream& stream) const {
  stream << "phonemenet::Wav2Vec2(conv_layers=" << options.conv_layers().size()
         << ", hidden=" << options.hidden() << ", layers=" << options.layers()
         << ", heads=" << options.heads() << ", ffn_dim=" << options.ffn_dim()
         << ", pos_conv=" << options.pos_conv_kernel() << "/" << options.pos_conv_groups() << ")";
}

torch::Tensor retime_linear(const torch::Tensor& features, int64_t frames) {
  TORCH_CHECK(features.dim() == 3 && features.size(1) >= 1,
              "retime_linear expects features [B, T >= 1, C], got ", features.sizes());
  TORCH_CHECK(frames >= 1, "retime_linear needs frames >= 1, got ", frames);
  if (features.size(1) == frames) return features;
  torch::Tensor xt = features.transpose(1, 2);  // [B, C, T]
  torch::Tensor y = F::interpolate(xt, F::InterpolateFuncOptions()
                                           .size(std::vector<int64_t>{frames})
                                           .mode(torch::kLinear)
                                           .align_corners(true));
  return y.transpose(1, 2);
}

namespace {

std::string layout_hint(const std::vector<std::pair<std::string, torch::Tensor>>& tensors) {
  bool torchaudio = false, hf_prefixed = false, large = false, ours = false, parametrized = false;
  for (const auto& [name, t] : tensors) {
    (void)t;
    if (name.rfind("encoder.transformer.", 0) == 0 || name.rfind("encoder.feature_projection.", 0) == 0)
      torchaudio = true;
    if (name.rfind("wav2vec2.", 0) == 0) hf_prefixed = true;
    if (name.rfind("feature_extractor.conv_layers.1.layer_norm.", 0) == 0) large = true;
    if (name.find("pos_conv_embed.conv.parametrizations.") != std::string::npos) parametrized = true;
    if (name.rfind("feature_extractor.conv_layers.", 0) == 0 || name.rfind("feature_projection.", 0) == 0)
      ours = true;
  }
  if (torchaudio) return "this is the torchaudio layout (encoder.transformer.*)";
  if (hf_prefixed) return "this is a Hugging Face Wav2Vec2For* checkpoint (wav2vec2.* prefix)";
  if (parametrized) return "the positional convolution uses torch parametrizations (weight.original0/1)";
  if (large) return "this is a \"layer\"-norm feature extractor (wav2vec2-large-lv60 style), not supported";
  if (!ours)
    return "no feature_extractor.conv_layers.* or feature_projection.* key: not a wav2vec 2.0 checkpoint";
  return "";
}

}  // namespace

void load_wav2vec2_weights(Wav2Vec2Impl& model,
                           const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                           const std::string& source_name) {
  const std::string hint = layout_hint(tensors);
  if (!hint.empty()) {
    std::ostringstream keys;
    for (size_t i = 0; i < tensors.size(); ++i) keys << (i ? ", " : "") << tensors[i].first;
    throw DataError(
        source_name + ": not a converted wav2vec 2.0 (Hugging Face Wav2Vec2Model) checkpoint: " + hint +
        "; convert it with /usr/bin/python3 scripts/convert_wav2vec2.py IN OUT.safetensors; its " +
        std::to_string(tensors.size()) + " keys: " + keys.str());
  }
  load_named_tensors(model, tensors, source_name);
}

}  // namespace phonemenet
