#include "phonemenet/modules/modulation.h"

#include <torch/nn/modules/activation.h>

#include <cmath>

#include "phonemenet/core/enum_names.h"
#include "phonemenet/modules/functional.h"

namespace phonemenet {

constexpr NamedValue<LatentMode> kLatentModes[] = {
    {LatentMode::kPosterior, "posterior"}, {LatentMode::kPrior, "prior"}, {LatentMode::kMean, "mean"}};
constexpr NamedValue<LatentPosterior> kLatentPosteriors[] = {{LatentPosterior::kText, "text"},
                                                             {LatentPosterior::kMotion, "motion"}};
constexpr NamedValue<LocalKl> kLocalKls[] = {{LocalKl::kMean, "mean"}, {LocalKl::kSum, "sum"}};

std::string latent_mode_name(LatentMode mode) {
  return enum_name(kLatentModes, mode);
}

LatentMode parse_latent_mode(const std::string& name) {
  if (auto m = find_enum(kLatentModes, name)) return *m;
  TORCH_CHECK(false, "unknown latent mode '", name, "' (expected ", enum_choices(kLatentModes), ")");
}

std::string latent_posterior_name(LatentPosterior p) {
  return enum_name(kLatentPosteriors, p);
}

LatentPosterior parse_latent_posterior(const std::string& name) {
  if (auto p = find_enum(kLatentPosteriors, name)) return *p;
  TORCH_CHECK(false, "unknown latent posterior '", name, "' (expected ", enum_choices(kLatentPosteriors),
              ")");
}

std::string local_kl_name(LocalKl k) {
  return enum_name(kLocalKls, k);
}

LocalKl parse_local_kl(const std::string& name) {
  if (auto k = find_enum(kLocalKls, name)) return *k;
  TORCH_CHECK(false, "unknown local KL reduction '", name, "' (expected ", enum_choices(kLocalKls), ")");
}

namespace modulation_detail {

// z from (μ, log σ²): reparameterised in training; by mode in eval.
torch::Tensor sample(const torch::Tensor& mu, const torch::Tensor& logvar, bool training, LatentMode mode,
                     double temperature) {
  if (training) return mu + torch::exp(0.5 * logvar) * torch::randn_like(mu);
  switch (mode) {
    case LatentMode::kMean:
      return mu;
    case LatentMode::kPrior:
      return temperature * torch::randn_like(mu);
    case LatentMode::kPosterior:
      break;
  }
  return mu + temperature * torch::exp(0.5 * logvar) * torch::randn_like(mu);
}

// z from the N(0, I) prior alone (the motion posterior without motion): the mean 0 or temperature·ε.
torch::Tensor prior_sample(c10::IntArrayRef shape, const torch::TensorOptions& options, LatentMode mode,
                           double temperature) {
  if (mode == LatentMode::kMean) return torch::zeros(shape, options);
  return temperature * torch::randn(shape, options);
}

// Means of x [B, T, D] over chunks of k frames, padded frames (maskf [B, T, 1] = 0) left out:
// [B, N, D] (0 for a chunk without valid frames), N = ceil(T / k).
torch::Tensor chunk_means(const torch::Tensor& x, const torch::Tensor& maskf, int64_t k) {
  const int64_t batch = x.size(0), frames = x.size(1), d = x.size(2);
  const int64_t n = (frames + k - 1) / k, padded = n * k;
  torch::Tensor xp = torch::constant_pad_nd(x * maskf, {0, 0, 0, padded - frames});
  torch::Tensor mp = torch::constant_pad_nd(maskf, {0, 0, 0, padded - frames});
  torch::Tensor count = mp.view({batch, n, k, 1}).sum(2);  // [B, N, 1]
  return xp.view({batch, n, k, d}).sum(2) / count.clamp_min(1.0);
}

// KL(N(μ, σ²) ‖ N(0, 1)) summed over the last dim → [...].
torch::Tensor kl_terms(const torch::Tensor& mu, const torch::Tensor& logvar) {
  return -0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(-1);
}

void zero_linear(torch::nn::Linear& l) {
  torch::NoGradGuard no_grad;
  l->weight.zero_();
  if (l->bias.defined()) l->bias.zero_();
}

// Linear → ReLU → Linear (the last one zero-initialised when asked).
torch::nn::Sequential mlp(int64_t in, int64_t hidden, int64_t out, bool zero_last) {
  torch::nn::Linear last(hidden, out);
  if (zero_last) zero_linear(last);
  return torch::nn::Sequential(torch::nn::Linear(in, hidden), torch::nn::ReLU(), last);
}

}  // namespace modulation_detail

ModulationImpl::ModulationImpl(ModulationOptions o) : options(std::move(o)) {
  reset();
}

void ModulationImpl::reset() {
  const ModulationOptions& o = options;
  TORCH_CHECK(
      o.channels() >= 1 && o.subjects() >= 1 && o.latent_dim() >= 1 && o.chunk() >= 1 && o.mlp_hidden() >= 1,
      "modulation: channels, subjects, latent_dim, chunk and mlp_hidden must be >= 1");
  TORCH_CHECK(o.local_heads() >= 1 && o.channels() % o.local_heads() == 0, "modulation: ", o.local_heads(),
              " local heads do not divide channels ", o.channels());
  const int64_t c = o.channels(), z = o.latent_dim();
  subject_embedding = register_module("subject_embedding", torch::nn::Embedding(o.subjects(), c));
  if (o.global()) {
    global_encoder =
        register_module("global_encoder", modulation_detail::mlp(c, o.mlp_hidden(), 2 * z, false));
    global_decoder =
        register_module("global_decoder", modulation_detail::mlp(z, o.mlp_hidden(), 2 * c, true));
  }
  if (o.local()) {
    local_encoder = register_module("local_encoder", TransformerEncoder(o.local_layers(), c, o.local_heads(),
                                                                        o.local_ffn(), o.dropout()));
    local_stats = register_module("local_stats", torch::nn::Linear(c, 2 * z));
    local_in = register_module("local_in", torch::nn::Linear(z, c));
    local_decoder = register_module("local_decoder", TransformerEncoder(o.local_layers(), c, o.local_heads(),
                                                                        o.local_ffn(), o.dropout()));
    local_out = register_module("local_out", torch::nn::Linear(c, 2 * c));
    modulation_detail::zero_linear(local_out);
  }
  if (o.posterior() == LatentPosterior::kMotion && (o.global() || o.local())) {
    TORCH_CHECK(o.motion_dim() >= 1, "modulation: the motion posterior needs motion_dim >= 1, got ",
                o.motion_dim());
    motion_proj = register_module("motion_proj", torch::nn::Linear(o.motion_dim(), c));
  }
}

ModulationOutput ModulationImpl::forward(const torch::Tensor& hidden, const torch::Tensor& frame_lengths,
                                         const torch::Tensor& subject, LatentMode mode, double temperature,
                                         const torch::Tensor& motion) {
  const ModulationOptions& o = options;
  TORCH_CHECK(hidden.dim() == 3 && hidden.size(2) == o.channels(), "modulation expects hidden [B, T, ",
              o.channels(), "], got ", hidden.sizes());
  const int64_t batch = hidden.size(0), frames = hidden.size(1);
  TORCH_CHECK(frames >= 1, "modulation needs at least one frame");
  TORCH_CHECK(
      subject.defined() && subject.dim() == 1 && subject.size(0) == batch && !subject.is_floating_point(),
      "subject must be integral [B] = [", batch, "], got ",
      subject.defined() ? subject.sizes() : c10::IntArrayRef{});
  {
    torch::Tensor s = subject.to(torch::kCPU, torch::kLong);
    for (int64_t b = 0; b < batch; ++b) {
      const int64_t id = s[b].item<int64_t>();
      TORCH_CHECK(id >= 0 && id < o.subjects(), "subject[", b, "] = ", id,
                  " is outside the subject table 0..", o.subjects() - 1);
    }
  }
  debug_check_finite(hidden, "modulation input");
  torch::Tensor mask;
  if (frame_lengths.defined()) {
    host_lengths(frame_lengths, batch, frames);
    mask = lengths_to_mask(frame_lengths, frames);
  } else {
    mask = torch::ones({batch, frames}, torch::TensorOptions().dtype(torch::kBool).device(hidden.device()));
  }
  const torch::Tensor maskf = mask.to(hidden.dtype()).unsqueeze(2);
  // The motion posterior sees V′ when given; without it (generation) z comes from the prior.
  const bool sees_motion = motion_proj && motion.defined();
  const bool from_prior = motion_proj && !motion.defined();
  TORCH_CHECK(!(from_prior && is_training()),
              "modulation: posterior 'motion' needs the ground-truth motion [B, T, ", o.motion_dim(),
              "] in training");
  if (sees_motion) {
    TORCH_CHECK(motion.dim() == 3 && motion.size(0) == batch && motion.size(1) == frames &&
                    motion.size(2) == o.motion_dim(),
                "modulation: motion must be [B, T, V·3] = [", batch, ", ", frames, ", ", o.motion_dim(),
                "], got ", motion.sizes());
    debug_check_finite(motion, "modulation motion");
  }
  torch::Tensor f_id = subject_embedding(subject.to(torch::kLong));  // [B, C]
  ModulationOutput out;
  out.kl_global = torch::zeros({}, hidden.options());
  out.kl_local = torch::zeros({}, hidden.options());
  const torch::TensorOptions zopt = hidden.options();
  torch::Tensor h = hidden;
  if (o.global()) {
    if (from_prior) {
      out.z_global = modulation_detail::prior_sample({batch, o.latent_dim()}, zopt, mode, temperature);
    } else {
      torch::Tensor in = masked_mean_time(hidden, mask) + f_id;  // [B, C]
      if (sees_motion) in = in + motion_proj(masked_mean_time(motion.to(hidden.dtype()), mask));
      std::vector<torch::Tensor> ml = global_encoder->forward(in).chunk(2, -1);  // [B, Z] each
      out.z_global = modulation_detail::sample(ml[0], ml[1], is_training(), mode, temperature);
      out.kl_global = modulation_detail::kl_terms(ml[0], ml[1]).mean();
    }
    std::vector<torch::Tensor> sb = global_decoder->forward(out.z_global).chunk(2, -1);  // [B, C] each
    h = h * (1 + sb[0].unsqueeze(1)) + sb[1].unsqueeze(1);
  }
  if (o.local()) {
    const int64_t k = o.chunk(), n = (frames + k - 1) / k;
    const int64_t padded = n * k;
    torch::Tensor mp = torch::constant_pad_nd(maskf, {0, 0, 0, padded - frames});
    torch::Tensor count = mp.view({batch, n, k, 1}).sum(2);  // [B, N, 1]
    torch::Tensor chunk_padding = count.squeeze(2) <= 0;     // [B, N]
    if (from_prior) {
      out.z_local = modulation_detail::prior_sample({batch, n, o.latent_dim()}, zopt, mode, temperature);
    } else {
      torch::Tensor in = modulation_detail::chunk_means(hidden, maskf, k) + f_id.unsqueeze(1);  // [B, N, C]
      if (sees_motion)
        in = in + motion_proj(modulation_detail::chunk_means(motion.to(hidden.dtype()), maskf, k));
      torch::Tensor enc = local_encoder(in, chunk_padding);
      std::vector<torch::Tensor> ml = local_stats(enc).chunk(2, -1);  // [B, N, Z]
      out.z_local = modulation_detail::sample(ml[0], ml[1], is_training(), mode, temperature);
      torch::Tensor valid = (~chunk_padding).to(hidden.dtype());
      torch::Tensor kl_sum = (modulation_detail::kl_terms(ml[0], ml[1]) * valid).sum();
      out.kl_local = o.local_kl() == LocalKl::kSum ? kl_sum / static_cast<double>(batch)
                                                   : kl_sum / valid.sum().clamp_min(1.0);
    }
    torch::Tensor dec = local_decoder(local_in(out.z_local), chunk_padding);
    std::vector<torch::Tensor> sb = local_out(dec).chunk(2, -1);  // [B, N, C]
    torch::Tensor scale = sb[0].repeat_interleave(k, 1).slice(1, 0, frames);
    torch::Tensor shift = sb[1].repeat_interleave(k, 1).slice(1, 0, frames);
    h = h * (1 + scale) + shift;
  }
  out.hidden = h * maskf;
  return out;
}

void ModulationImpl::pretty_print(std::ostream& s) const {
  const ModulationOptions& o = options;
  s << "phonemenet::Modulation(channels=" << o.channels() << ", subjects=" << o.subjects()
    << ", global=" << (o.global() ? "true" : "false") << ", local=" << (o.local() ? "true" : "false")
    << ", latent=" << o.latent_dim() << ", chunk=" << o.chunk();
  if (o.posterior() != LatentPosterior::kText) s << ", posterior=" << latent_posterior_name(o.posterior());
  if (o.local_kl() != LocalKl::kMean) s << ", local_kl=" << local_kl_name(o.local_kl());
  s << ")";
}

}  // namespace phonemenet
