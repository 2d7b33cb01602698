#include "phonemenet/modules/vqvae.h"

#include <torch/nn/functional/activation.h>
#include <torch/nn/init.h>

#include <cmath>

#include "phonemenet/modules/functional.h"

namespace phonemenet {

namespace vqvae_detail {

namespace F = torch::nn::functional;

LinearEmbeddingImpl::LinearEmbeddingImpl(int64_t in, int64_t out) : in_features(in), out_features(out) {
  reset();
}
void LinearEmbeddingImpl::reset() {
  net = register_module("net", torch::nn::Linear(in_features, out_features));
}

void check_options(const VqVaeOptions& o) {
  TORCH_CHECK(o.vertices() >= 1, "vqvae.vertices must be >= 1, got ", o.vertices());
  TORCH_CHECK(o.hidden() >= 2 && o.heads() >= 1 && o.hidden() % o.heads() == 0, "vqvae: ", o.heads(),
              " heads do not divide hidden ", o.hidden());
  TORCH_CHECK(o.face_quan_num() >= 1 && o.resolved_code_dim() >= 1, "vqvae: face_quan_num ",
              o.face_quan_num(), " and code_dim ", o.resolved_code_dim(), " must be >= 1");
  TORCH_CHECK(o.n_embed() >= 2, "vqvae.n_embed must be >= 2, got ", o.n_embed());
  TORCH_CHECK(o.layers() >= 0 && o.mlp() >= 1, "vqvae: layers ", o.layers(), " / mlp ", o.mlp(),
              " out of range");
  TORCH_CHECK(o.lookback() >= 0, "vqvae.lookback must be >= 0, got ", o.lookback());
}

double attention_scale(const VqVaeOptions& o) {
  return o.codetalker_compat() ? 1.0 / std::sqrt(static_cast<double>(o.hidden()))
                               : 1.0 / std::sqrt(static_cast<double>(o.hidden() / o.heads()));
}

// Conv1d k5 (replicate padding per sequence) → LeakyReLU → InstanceNorm (masked), over x [B, T, C].
// causal: output t sees inputs t − 4 .. t (padded k − 1 on both sides, the first T outputs kept), no norm.
torch::Tensor conv_block(torch::nn::Conv1d conv, const torch::Tensor& x, const torch::Tensor& lengths,
                         const torch::Tensor& mask, const VqVaeOptions& o, bool causal = false) {
  const int64_t k = conv->options.kernel_size()->at(0);
  const int64_t pad = causal ? k - 1 : (k - 1) / 2;
  torch::Tensor xt = replicate_pad_channels_first(x.transpose(1, 2), lengths, pad);
  torch::Tensor y = F::leaky_relu(conv->forward(xt), F::LeakyReLUFuncOptions().negative_slope(o.neg_slope()));
  if (causal) return y.narrow(2, 0, x.size(1)).transpose(1, 2);
  return masked_instance_norm(y, mask, o.norm_eps()).transpose(1, 2);
}

// The positional term: CodeTalker's constant [0, 1, 0, 1, ...] or true sinusoids over time.
torch::Tensor add_position(const torch::Tensor& x, const VqVaeOptions& o, bool training) {
  const int64_t t = x.size(1), c = x.size(2);
  torch::Tensor pe =
      o.codetalker_compat() ? sinusoidal_positions(1, c, x.device()) : sinusoidal_positions(t, c, x.device());
  torch::Tensor y = x + pe.unsqueeze(0).to(x.dtype());
  y = phonemenet::dropout(y, o.dropout(), training);
  return y;
}

torch::Tensor frame_mask_of(const torch::Tensor& lengths, int64_t frames) {
  return lengths.defined() ? lengths_to_mask(lengths, frames) : torch::Tensor();
}

void check_lengths(const torch::Tensor& lengths, int64_t batch, int64_t frames) {
  if (lengths.defined()) host_lengths(lengths, batch, frames);
}

}  // namespace vqvae_detail

// ---- VectorQuantizer ----
VectorQuantizerImpl::VectorQuantizerImpl(int64_t n, int64_t d, double b) : n_embed(n), code_dim(d), beta(b) {
  reset();
}

void VectorQuantizerImpl::reset() {
  embedding = register_module("embedding", torch::nn::Embedding(n_embed, code_dim));
  torch::NoGradGuard no_grad;
  embedding->weight.uniform_(-1.0 / static_cast<double>(n_embed), 1.0 / static_cast<double>(n_embed));
}

QuantizerOutput VectorQuantizerImpl::forward(const torch::Tensor& z, const torch::Tensor& token_mask) {
  TORCH_CHECK(z.dim() == 3 && z.size(2) == code_dim, "quantizer expects z [B, N, ", code_dim, "], got ",
              z.sizes());
  const int64_t batch = z.size(0), tokens = z.size(1);
  const torch::Tensor& e = embedding->weight;
  torch::Tensor flat = z.reshape({-1, code_dim});
  torch::Tensor dist = flat.pow(2).sum(1, true) + e.pow(2).sum(1) - 2 * torch::matmul(flat, e.t());
  torch::Tensor indices = dist.argmin(1);
  torch::Tensor zq = e.index_select(0, indices).view(z.sizes());
  torch::Tensor m = token_mask.defined() ? token_mask.to(z.dtype()).unsqueeze(2)
                                         : torch::ones({batch, tokens, 1}, z.options());
  const torch::Tensor count = (m.sum() * static_cast<double>(code_dim)).clamp_min(1.0);
  QuantizerOutput out;
  out.commit_loss = ((zq.detach() - z).pow(2) * m).sum() / count;
  out.codebook_loss = ((zq - z.detach()).pow(2) * m).sum() / count;
  out.loss = beta * out.commit_loss + out.codebook_loss;
  out.z_q = z + (zq - z).detach();
  out.indices = indices.view({batch, tokens});
  {
    torch::NoGradGuard no_grad;
    torch::Tensor w = m.reshape({-1});
    out.usage =
        torch::zeros({n_embed}, z.options().dtype(torch::kFloat)).index_add_(0, indices, w.to(torch::kFloat));
    torch::Tensor p = out.usage / out.usage.sum().clamp_min(1.0);
    out.perplexity = torch::exp(-(p * torch::log(p + 1e-10)).sum());
  }
  return out;
}

torch::Tensor VectorQuantizerImpl::lookup(const torch::Tensor& indices) {
  TORCH_CHECK(!indices.is_floating_point(), "code indices must be integral, got ", indices.scalar_type());
  if (indices.numel() > 0) {
    const int64_t lo = indices.min().item<int64_t>(), hi = indices.max().item<int64_t>();
    TORCH_CHECK(lo >= 0 && hi < n_embed, "code index ", lo < 0 ? lo : hi, " is outside 0..", n_embed - 1);
  }
  std::vector<int64_t> shape(indices.sizes().begin(), indices.sizes().end());
  shape.push_back(code_dim);
  return embedding->weight.index_select(0, indices.reshape({-1}).to(torch::kLong)).view(shape);
}

// ---- Encoder ----
VqEncoderImpl::VqEncoderImpl(VqVaeOptions o) : options(std::move(o)) {
  reset();
}

void VqEncoderImpl::reset() {
  const VqVaeOptions& o = options;
  vqvae_detail::check_options(o);
  const int64_t h = o.hidden();
  vertice_mapping = register_module("vertice_mapping", torch::nn::ModuleList());
  mapping = torch::nn::Linear(o.vertices() * 3, h);
  vertice_mapping->push_back(mapping);
  squasher = register_module("squasher", torch::nn::ModuleList());
  conv = torch::nn::Conv1d(torch::nn::Conv1dOptions(h, h, 5));
  torch::nn::ModuleList block;
  block->push_back(conv);
  squasher->push_back(block);
  encoder_linear_embedding = register_module("encoder_linear_embedding", vqvae_detail::LinearEmbedding(h, h));
  encoder_transformer =
      register_module("encoder_transformer",
                      CtTransformer(o.layers(), h, o.heads(), o.mlp(), vqvae_detail::attention_scale(o)));
  if (o.has_code_projection())
    encoder_linear_embedding_post =
        register_module("encoder_linear_embedding_post",
                        vqvae_detail::LinearEmbedding(h, o.face_quan_num() * o.resolved_code_dim()));
}

torch::Tensor VqEncoderImpl::forward(const torch::Tensor& deltas, const torch::Tensor& frame_lengths) {
  namespace F = torch::nn::functional;
  const VqVaeOptions& o = options;
  TORCH_CHECK(deltas.dim() == 3 && deltas.size(2) == o.vertices() * 3, "VQ-VAE expects deltas [B, T, ",
              o.vertices() * 3, "] (", o.vertices(), " vertices), got ", deltas.sizes());
  TORCH_CHECK(deltas.size(1) >= 1 && deltas.size(1) <= o.max_frames(), "VQ-VAE: ", deltas.size(1),
              " frames is outside 1..", o.max_frames(), " (vqvae.max_frames)");
  vqvae_detail::check_lengths(frame_lengths, deltas.size(0), deltas.size(1));
  debug_check_finite(deltas, "VQ-VAE input deltas");
  torch::Tensor mask = vqvae_detail::frame_mask_of(frame_lengths, deltas.size(1));
  torch::Tensor padding = mask.defined() ? ~mask : torch::Tensor();
  torch::Tensor x = F::leaky_relu(mapping(deltas), F::LeakyReLUFuncOptions().negative_slope(o.neg_slope()));
  x = vqvae_detail::conv_block(conv, x, frame_lengths, mask, o);
  x = vqvae_detail::add_position(encoder_linear_embedding(x), o, is_training());
  x = encoder_transformer(x, padding);
  if (encoder_linear_embedding_post) x = encoder_linear_embedding_post(x);
  if (mask.defined()) x = x * mask.unsqueeze(2).to(x.dtype());
  return x;
}

// ---- Decoder ----
VqDecoderImpl::VqDecoderImpl(VqVaeOptions o) : options(std::move(o)) {
  reset();
}

void VqDecoderImpl::reset() {
  const VqVaeOptions& o = options;
  vqvae_detail::check_options(o);
  const int64_t h = o.hidden();
  if (o.has_code_projection())
    decoder_linear_embedding_pre =
        register_module("decoder_linear_embedding_pre",
                        vqvae_detail::LinearEmbedding(o.face_quan_num() * o.resolved_code_dim(), h));
  expander = register_module("expander", torch::nn::ModuleList());
  conv = torch::nn::Conv1d(torch::nn::Conv1dOptions(h, h, 5));
  torch::nn::ModuleList block;
  block->push_back(conv);
  expander->push_back(block);
  decoder_linear_embedding = register_module("decoder_linear_embedding", vqvae_detail::LinearEmbedding(h, h));
  decoder_transformer =
      register_module("decoder_transformer",
                      CtTransformer(o.layers(), h, o.heads(), o.mlp(), vqvae_detail::attention_scale(o)));
  decoder_transformer->window = o.causal() ? o.lookback() : -1;
  vertice_map_reverse =
      register_module("vertice_map_reverse",
                      torch::nn::Linear(torch::nn::LinearOptions(h, o.vertices() * 3).bias(o.output_bias())));
}

namespace vqvae_detail {

// The decoder trunk up to the transformer's input: x [B, T, hidden], its padding mask.
struct TrunkInput {
  torch::Tensor x, mask, padding;
};

TrunkInput trunk_input(VqDecoderImpl& d, const torch::Tensor& features, const torch::Tensor& frame_lengths) {
  const VqVaeOptions& o = d.options;
  const int64_t width = o.face_quan_num() * o.resolved_code_dim();
  TORCH_CHECK(features.dim() == 3 && features.size(2) == width, "VQ decoder expects features [B, T, ", width,
              "], got ", features.sizes());
  TORCH_CHECK(features.size(1) >= 1 && features.size(1) <= o.max_frames(), "VQ decoder: ", features.size(1),
              " frames is outside 1..", o.max_frames(), " (vqvae.max_frames)");
  check_lengths(frame_lengths, features.size(0), features.size(1));
  TrunkInput in;
  in.mask = frame_mask_of(frame_lengths, features.size(1));
  in.padding = in.mask.defined() ? ~in.mask : torch::Tensor();
  torch::Tensor x = d.decoder_linear_embedding_pre ? d.decoder_linear_embedding_pre(features) : features;
  x = conv_block(d.conv, x, frame_lengths, in.mask, o, o.causal());
  in.x = add_position(d.decoder_linear_embedding(x), o, d.is_training());
  return in;
}

}  // namespace vqvae_detail

torch::Tensor VqDecoderImpl::trunk(const torch::Tensor& features, const torch::Tensor& frame_lengths) {
  vqvae_detail::TrunkInput in = vqvae_detail::trunk_input(*this, features, frame_lengths);
  return decoder_transformer(in.x, in.padding);
}

torch::Tensor VqDecoderImpl::trunk_at(const torch::Tensor& features, const torch::Tensor& frame_lengths,
                                      int64_t index) {
  vqvae_detail::TrunkInput in = vqvae_detail::trunk_input(*this, features, frame_lengths);
  return decoder_transformer->forward_at(in.x, in.padding, index);
}

torch::Tensor VqDecoderImpl::step_causal(const torch::Tensor& features, CausalState& s) {
  const VqVaeOptions& o = options;
  TORCH_CHECK(o.causal(), "step_causal needs a causal decoder (model.vqvae.causal)");
  const int64_t width = o.face_quan_num() * o.resolved_code_dim();
  TORCH_CHECK(features.dim() == 2 && features.size(1) == width, "step_causal expects features [B, ", width,
              "], got ", features.sizes());
  TORCH_CHECK(s.t < o.max_frames(), "VQ decoder: frame ", s.t, " is past vqvae.max_frames ", o.max_frames());
  torch::Tensor x =
      decoder_linear_embedding_pre ? decoder_linear_embedding_pre(features) : features;  // [B, h]
  const int64_t k = conv->options.kernel_size()->at(0);
  torch::Tensor col = x.unsqueeze(2);  // [B, h, 1]
  // The conv sees frames t − k + 1 .. t; before the start, frame 0 (conv_block's replicate padding).
  s.conv_in = s.t == 0 ? col.expand({col.size(0), col.size(1), k}).contiguous()
                       : torch::cat({s.conv_in.narrow(2, 1, k - 1), col}, 2);
  torch::Tensor y = torch::nn::functional::leaky_relu(
      conv->forward(s.conv_in), torch::nn::functional::LeakyReLUFuncOptions().negative_slope(o.neg_slope()));
  y = decoder_linear_embedding(y.squeeze(2));  // [B, h]
  if (s.t == 0)  // add_position's rows: one constant row (CodeTalker), else one per frame
    s.positions = sinusoidal_positions(o.codetalker_compat() ? 1 : o.max_frames(), y.size(1), y.device());
  y = y + s.positions[o.codetalker_compat() ? 0 : s.t].unsqueeze(0).to(y.dtype());
  ++s.t;
  return decoder_transformer->step(y, s.keys, s.values);
}

torch::Tensor VqDecoderImpl::forward(const torch::Tensor& features, const torch::Tensor& frame_lengths) {
  vqvae_detail::TrunkInput in = vqvae_detail::trunk_input(*this, features, frame_lengths);
  torch::Tensor x = vertice_map_reverse(decoder_transformer(in.x, in.padding));
  if (in.mask.defined()) x = x * in.mask.unsqueeze(2).to(x.dtype());
  return x;
}

// ---- VqVae ----
VqVaeImpl::VqVaeImpl(VqVaeOptions o) : options(std::move(o)) {
  reset();
}

void VqVaeImpl::reset() {
  encoder = register_module("encoder", VqEncoder(options));
  decoder = register_module("decoder", VqDecoder(options));
  quantize_ = register_module("quantize", VectorQuantizer(options.n_embed(), code_dim(), options.beta()));
  if (frozen_) set_frozen(true);
}

torch::Tensor VqVaeImpl::encode(const torch::Tensor& deltas, const torch::Tensor& frame_lengths) {
  torch::Tensor h = encoder(deltas, frame_lengths);  // [B, T, F·d]
  return h.reshape({h.size(0), h.size(1) * options.face_quan_num(), code_dim()});
}

QuantizerOutput VqVaeImpl::quantize(const torch::Tensor& z, const torch::Tensor& frame_lengths) {
  TORCH_CHECK(z.dim() == 3 && z.size(1) % options.face_quan_num() == 0, "quantize expects z [B, T·",
              options.face_quan_num(), ", ", code_dim(), "], got ", z.sizes());
  torch::Tensor token_mask;
  if (frame_lengths.defined()) {
    const int64_t frames = z.size(1) / options.face_quan_num();
    vqvae_detail::check_lengths(frame_lengths, z.size(0), frames);
    token_mask = lengths_to_mask(frame_lengths, frames).repeat_interleave(options.face_quan_num(), 1);
  }
  return quantize_(z, token_mask);
}

torch::Tensor VqVaeImpl::decode(const torch::Tensor& z_q, const torch::Tensor& frame_lengths) {
  const int64_t f = options.face_quan_num();
  TORCH_CHECK(z_q.dim() == 3 && z_q.size(1) % f == 0 && z_q.size(2) == code_dim(),
              "decode expects z_q [B, T·", f, ", ", code_dim(), "], got ", z_q.sizes());
  return decoder(z_q.reshape({z_q.size(0), z_q.size(1) / f, f * code_dim()}), frame_lengths);
}

torch::Tensor VqVaeImpl::decode_trunk(const torch::Tensor& z_q, const torch::Tensor& frame_lengths) {
  const int64_t f = options.face_quan_num();
  TORCH_CHECK(z_q.dim() == 3 && z_q.size(1) % f == 0 && z_q.size(2) == code_dim(),
              "decode expects z_q [B, T·", f, ", ", code_dim(), "], got ", z_q.sizes());
  return decoder->trunk(z_q.reshape({z_q.size(0), z_q.size(1) / f, f * code_dim()}), frame_lengths);
}

torch::Tensor VqVaeImpl::decode_trunk_at(const torch::Tensor& z_q, const torch::Tensor& frame_lengths,
                                         int64_t index) {
  const int64_t f = options.face_quan_num();
  TORCH_CHECK(z_q.dim() == 3 && z_q.size(1) % f == 0 && z_q.size(2) == code_dim(),
              "decode expects z_q [B, T·", f, ", ", code_dim(), "], got ", z_q.sizes());
  return decoder->trunk_at(z_q.reshape({z_q.size(0), z_q.size(1) / f, f * code_dim()}), frame_lengths, index);
}

torch::Tensor VqVaeImpl::decode_indices(const torch::Tensor& indices, const torch::Tensor& frame_lengths) {
  TORCH_CHECK(indices.dim() == 2, "indices must be [B, T·F], got ", indices.sizes());
  return decode(quantize_->lookup(indices), frame_lengths);
}

VqVaeOutput VqVaeImpl::forward(const torch::Tensor& deltas, const torch::Tensor& frame_lengths) {
  VqVaeOutput out;
  out.z_e = encode(deltas, frame_lengths);
  out.quant = quantize(out.z_e, frame_lengths);
  out.recon = decode(out.quant.z_q, frame_lengths);
  return out;
}

void VqVaeImpl::set_frozen(bool frozen) {
  frozen_ = frozen;
  for (auto& p : parameters()) p.set_requires_grad(!frozen);
  if (frozen) torch::nn::Module::train(false);
}

void VqVaeImpl::train(bool on) {
  torch::nn::Module::train(on && !frozen_);
}

void VqVaeImpl::pretty_print(std::ostream& s) const {
  const VqVaeOptions& o = options;
  s << "phonemenet::VqVae(vertices=" << o.vertices() << ", hidden=" << o.hidden() << ", layers=" << o.layers()
    << ", heads=" << o.heads() << ", mlp=" << o.mlp() << ", codes/frame=" << o.face_quan_num()
    << ", code_dim=" << o.resolved_code_dim() << ", n_embed=" << o.n_embed()
    << ", codetalker_compat=" << (o.codetalker_compat() ? "true" : "false") << (frozen_ ? ", frozen" : "")
    << ")";
}

// ---- CodeUsage ----
void CodeUsage::add(const torch::Tensor& usage) {
  torch::Tensor u = usage.detach().to(torch::kCPU, torch::kDouble);
  counts = counts.defined() ? counts + u : u;
}

double CodeUsage::perplexity() const {
  if (!counts.defined()) return 0.0;
  torch::Tensor p = counts / counts.sum().clamp_min(1.0);
  return std::exp(-(p * torch::log(p + 1e-10)).sum().item<double>());
}

int64_t CodeUsage::used_codes() const {
  return counts.defined() ? (counts > 0).sum().item<int64_t>() : 0;
}

double CodeUsage::used_fraction() const {
  return counts.defined() && counts.numel() > 0 ? static_cast<double>(used_codes()) / counts.numel() : 0.0;
}

}  // namespace phonemenet
