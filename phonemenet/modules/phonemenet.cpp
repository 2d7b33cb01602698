#include "phonemenet/modules/phonemenet.h"

#include <algorithm>

#include "phonemenet/core/enum_names.h"
#include "phonemenet/modules/functional.h"
#include "phonemenet/modules/weights.h"

namespace phonemenet {

constexpr NamedValue<SubjectMode> kSubjectModes[] = {{SubjectMode::kSingle, "single"},
                                                     {SubjectMode::kMulti, "multi"}};
constexpr NamedValue<LossReduction> kLossReductions[] = {{LossReduction::kFrameSum, "frame_sum"},
                                                         {LossReduction::kElementMean, "element_mean"}};
constexpr NamedValue<GenerateMode> kGenerateModes[] = {
    {GenerateMode::kReference, "reference"}, {GenerateMode::kExact, "exact"}, {GenerateMode::kFast, "fast"}};

std::string subject_mode_name(SubjectMode mode) {
  return enum_name(kSubjectModes, mode);
}

SubjectMode parse_subject_mode(const std::string& name) {
  if (auto m = find_enum(kSubjectModes, name)) return *m;
  TORCH_CHECK(false, "unknown model mode '", name, "' (expected ", enum_choices(kSubjectModes), ")");
}

std::string loss_reduction_name(LossReduction r) {
  return enum_name(kLossReductions, r);
}

LossReduction parse_loss_reduction(const std::string& name) {
  if (auto r = find_enum(kLossReductions, name)) return *r;
  TORCH_CHECK(false, "unknown loss reduction '", name, "' (expected ", enum_choices(kLossReductions), ")");
}

namespace phonemenet_detail {

torch::Tensor frame_mask(const torch::Tensor& frame_lengths, int64_t batch, int64_t frames,
                         torch::Device device) {
  if (!frame_lengths.defined())
    return torch::ones({batch, frames}, torch::TensorOptions().dtype(torch::kBool).device(device));
  host_lengths(frame_lengths, batch, frames);
  return lengths_to_mask(frame_lengths, frames).to(device);
}

// mask ∧ loss_mask, both [B, T] bool (TORCH_CHECK on the shape).
torch::Tensor restrict_mask(const torch::Tensor& mask, const torch::Tensor& loss_mask) {
  TORCH_CHECK(loss_mask.sizes() == mask.sizes(), "loss: loss_mask ", loss_mask.sizes(),
              " does not match the frames ", mask.sizes());
  return mask.logical_and(loss_mask.to(mask.device()).to(torch::kBool));
}

// Σ of masked squared errors of x [B, T, W] (mask [B, T]) reduced by `r`.
torch::Tensor reduce_squared(const torch::Tensor& diff2, const torch::Tensor& mask, LossReduction r) {
  torch::Tensor m = mask.to(diff2.dtype()).unsqueeze(2);
  torch::Tensor total = (diff2 * m).sum();
  torch::Tensor frames = m.sum().clamp_min(1.0);
  return r == LossReduction::kFrameSum ? total / frames
                                       : total / (frames * static_cast<double>(diff2.size(2)));
}

void check_same(const char* field, int64_t mine, int64_t theirs) {
  TORCH_CHECK(mine == theirs, "load_vqvae: stage-1 model has ", field, " = ", theirs,
              " but this model expects ", mine);
}

}  // namespace phonemenet_detail

std::vector<std::pair<std::string, torch::Tensor>> PhonemeNetLosses::named() const {
  return {{"total", total},         {"motion", motion},     {"feature", feature},
          {"kl_global", kl_global}, {"kl_local", kl_local}, {"kl", kl}};
}

std::vector<std::pair<std::string, torch::Tensor>> VqVaeLosses::named() const {
  return {{"total", total},   {"recon", recon},       {"vq", vq},
          {"commit", commit}, {"codebook", codebook}, {"perplexity", perplexity}};
}

PhonemeNetLosses phonemenet_loss(const PhonemeNetOutput& out, const torch::Tensor& target,
                                 const torch::Tensor& frame_lengths, const PhonemeNetOptions& options,
                                 const torch::Tensor& loss_mask) {
  TORCH_CHECK(out.deltas_pred.defined() && target.sizes() == out.deltas_pred.sizes(), "loss: target ",
              target.sizes(), " does not match the prediction ",
              out.deltas_pred.defined() ? out.deltas_pred.sizes() : c10::IntArrayRef{});
  const int64_t batch = target.size(0), frames = target.size(1);
  torch::Tensor mask = phonemenet_detail::frame_mask(frame_lengths, batch, frames, target.device());
  if (loss_mask.defined()) mask = phonemenet_detail::restrict_mask(mask, loss_mask);
  PhonemeNetLosses l;
  l.motion = phonemenet_detail::reduce_squared((out.deltas_pred - target).pow(2), mask, options.reduction());
  if (out.feat_pred.defined() && out.feat_gt_q.defined()) {
    const int64_t f = out.feat_pred.size(1) / frames;
    torch::Tensor d2 = (out.feat_pred - out.feat_gt_q.detach()).pow(2).reshape({batch, frames, -1});
    (void)f;
    l.feature = phonemenet_detail::reduce_squared(d2, mask, options.reduction());
  } else {
    l.feature = torch::zeros({}, target.options());
  }
  l.kl_global = out.kl_global.defined() ? out.kl_global : torch::zeros({}, target.options());
  l.kl_local = out.kl_local.defined() ? out.kl_local : torch::zeros({}, target.options());
  l.kl = l.kl_global + l.kl_local;
  l.total = l.motion + options.feature_weight() * l.feature;
  if (options.mode() == SubjectMode::kMulti) l.total = l.total + options.kl_weight() * l.kl;
  return l;
}

VqVaeLosses vqvae_loss(const VqVaeOutput& out, const torch::Tensor& target,
                       const torch::Tensor& frame_lengths, double quant_weight,
                       const torch::Tensor& loss_mask) {
  TORCH_CHECK(out.recon.defined() && target.sizes() == out.recon.sizes(), "vqvae_loss: target ",
              target.sizes(), " does not match the reconstruction");
  const int64_t batch = target.size(0), frames = target.size(1);
  torch::Tensor mask = phonemenet_detail::frame_mask(frame_lengths, batch, frames, target.device());
  if (loss_mask.defined()) mask = phonemenet_detail::restrict_mask(mask, loss_mask);
  mask = mask.to(target.dtype()).unsqueeze(2);
  VqVaeLosses l;
  l.recon = ((out.recon - target).abs() * mask).sum() /
            (mask.sum() * static_cast<double>(target.size(2))).clamp_min(1.0);
  l.vq = out.quant.loss;
  l.commit = out.quant.commit_loss;
  l.codebook = out.quant.codebook_loss;
  l.perplexity = out.quant.perplexity;
  l.total = l.recon + quant_weight * l.vq;
  return l;
}

PhonemeNetImpl::PhonemeNetImpl(PhonemeNetOptions o) : options(std::move(o)) {
  reset();
}

void PhonemeNetImpl::reset() {
  PhonemeNetOptions& o = options;
  const int64_t c = o.text_encoder.d_model();
  const int64_t motion = o.vqvae.vertices() * 3;
  o.modulation.channels(c).motion_dim(motion);
  o.aligner.motion_dim(motion).memory_dim(c).output_dim(
      o.use_vq_prior() ? o.vqvae.face_quan_num() * o.vqvae.resolved_code_dim() : motion);
  text_encoder = register_module("text_encoder", TextEncoder(o.text_encoder));
  // The duration predictor is only used at inference (durations come from the data in training).
  set_requires_grad(*text_encoder->duration_predictor, false);
  adapter = register_module("adapter", DurationAdapter(o.adapter));
  if (o.mode() == SubjectMode::kMulti) modulation = register_module("modulation", Modulation(o.modulation));
  aligner = register_module("aligner", Aligner(o.aligner));
  if (o.use_vq_prior()) {
    vqvae = register_module("vqvae", VqVae(o.vqvae));
    vqvae->set_frozen(true);
  }
}

void PhonemeNetImpl::load_vqvae(const VqVae& stage1) {
  TORCH_CHECK(vqvae, "load_vqvae: this model has no VQ prior (use_vq_prior: false)");
  const VqVaeOptions &mine = options.vqvae, &theirs = stage1->options;
  phonemenet_detail::check_same("vertices", mine.vertices(), theirs.vertices());
  phonemenet_detail::check_same("hidden", mine.hidden(), theirs.hidden());
  phonemenet_detail::check_same("layers", mine.layers(), theirs.layers());
  phonemenet_detail::check_same("heads", mine.heads(), theirs.heads());
  phonemenet_detail::check_same("mlp", mine.mlp(), theirs.mlp());
  phonemenet_detail::check_same("face_quan_num", mine.face_quan_num(), theirs.face_quan_num());
  phonemenet_detail::check_same("code_dim", mine.resolved_code_dim(), theirs.resolved_code_dim());
  phonemenet_detail::check_same("n_embed", mine.n_embed(), theirs.n_embed());
  TORCH_CHECK(mine.codetalker_compat() == theirs.codetalker_compat(),
              "load_vqvae: codetalker_compat differs between the stage-1 model and this model");
  std::vector<std::pair<std::string, torch::Tensor>> tensors;
  for (auto& [name, t] : named_tensors(*stage1)) tensors.emplace_back(name, t.detach());
  load_named_tensors(*vqvae, tensors, "stage-1 VQ-VAE");
  vqvae->set_frozen(true);
}

ModulationOutput PhonemeNetImpl::condition(const torch::Tensor& phone_ids, const torch::Tensor& phone_lengths,
                                           const torch::Tensor& durations, const torch::Tensor& frame_lengths,
                                           const torch::Tensor& subject, LatentMode mode, double temperature,
                                           const torch::Tensor& motion) {
  TextEncoderOutput text = text_encoder->encode(phone_ids, phone_lengths);
  AdaptedFrames frames = adapter(text.hidden, phone_lengths, durations, frame_lengths);
  TORCH_CHECK(frames.frames.size(1) >= 1, "durations give no frames");
  if (modulation) return modulation(frames.frames, frames.frame_lengths, subject, mode, temperature, motion);
  ModulationOutput out;
  out.hidden = frames.frames;
  out.kl_global = torch::zeros({}, frames.frames.options());
  out.kl_local = torch::zeros({}, frames.frames.options());
  return out;
}

PhonemeNetOutput PhonemeNetImpl::forward(const torch::Tensor& phone_ids, const torch::Tensor& phone_lengths,
                                         const torch::Tensor& durations, const torch::Tensor& frame_lengths,
                                         const torch::Tensor& target, const torch::Tensor& subject,
                                         const torch::Tensor& feed, bool latent_sees_motion) {
  const int64_t motion = options.vqvae.vertices() * 3;
  TORCH_CHECK(target.dim() == 3 && target.size(2) == motion, "target deltas must be [B, T, ", motion, "] (",
              options.vqvae.vertices(), " vertices), got ", target.sizes());
  TORCH_CHECK(frame_lengths.defined(), "forward needs frame_lengths [B]");
  debug_check_finite(target, "target deltas");
  // The motion posterior sees the target in training (and in eval when asked); else the prior.
  const bool sees_motion =
      options.modulation.posterior() == LatentPosterior::kMotion && (is_training() || latent_sees_motion);
  ModulationOutput cond = condition(phone_ids, phone_lengths, durations, frame_lengths, subject,
                                    LatentMode::kPosterior, 1.0, sees_motion ? target : torch::Tensor());
  const int64_t batch = target.size(0), frames = target.size(1);
  TORCH_CHECK(cond.hidden.size(0) == batch && cond.hidden.size(1) == frames, "durations give ",
              cond.hidden.size(1), " frames (longest item) but target has ", frames);
  PhonemeNetOutput out;
  out.frame_mask = lengths_to_mask(frame_lengths, frames).to(target.device());
  out.kl_global = cond.kl_global;
  out.kl_local = cond.kl_local;
  TORCH_CHECK(!feed.defined() || feed.sizes() == target.sizes(), "feed ", feed.sizes(),
              " does not match the target ", target.sizes());
  const torch::Tensor& fed = feed.defined() ? feed : target;
  torch::Tensor feat = aligner(AlignerImpl::shift_right(fed), cond.hidden, frame_lengths);  // [B, T, out]
  torch::Tensor maskf = out.frame_mask.to(target.dtype()).unsqueeze(2);
  if (!vqvae) {
    out.deltas_pred = feat * maskf;
    return out;
  }
  const int64_t f = options.vqvae.face_quan_num(), d = options.vqvae.resolved_code_dim();
  out.feat_pred = feat.reshape({batch, frames * f, d});
  QuantizerOutput q = vqvae->quantize(out.feat_pred, frame_lengths);
  out.indices = q.indices;
  out.deltas_pred = vqvae->decode(q.z_q, frame_lengths);
  out.feat_gt_q = target_codes(target, frame_lengths);
  return out;
}

torch::Tensor PhonemeNetImpl::target_codes(const torch::Tensor& target, const torch::Tensor& frame_lengths) {
  TORCH_CHECK(vqvae, "target_codes needs the VQ prior");
  TORCH_CHECK(frame_lengths.defined(), "target_codes needs frame_lengths [B]");
  // The memo holds the target itself, so its storage cannot be reused by another tensor while the
  // entry lives; the version counters catch in-place changes of it and of the stage-1 weights.
  const torch::Tensor& w = vqvae->encoder->mapping->weight;
  const std::vector<int64_t> key = {target._version(), frame_lengths._version(), w._version()};
  TargetCodes& m = target_codes_;
  if (m.target.defined() && m.target.is_same(target) && m.frame_lengths.is_same(frame_lengths) &&
      m.weight.is_same(w) && m.key == key)
    return m.z_q;
  torch::NoGradGuard no_grad;
  m.z_q = vqvae->quantize(vqvae->encode(target, frame_lengths), frame_lengths).z_q.detach();
  m.target = target;
  m.frame_lengths = frame_lengths;
  m.weight = w;
  m.key = key;
  return m.z_q;
}

torch::Tensor PhonemeNetImpl::prefix_feedback(const torch::Tensor& z_q, const torch::Tensor& frame_lengths) {
  TORCH_CHECK(vqvae, "prefix_feedback needs the VQ prior");
  const int64_t f = options.vqvae.face_quan_num(), d = options.vqvae.resolved_code_dim();
  TORCH_CHECK(z_q.dim() == 3 && z_q.size(1) % f == 0 && z_q.size(2) == d,
              "prefix_feedback expects z_q [B, T·", f, ", ", d, "], got ", z_q.sizes());
  const int64_t batch = z_q.size(0), frames = z_q.size(1) / f;
  const std::vector<int64_t> lengths = host_lengths(frame_lengths, batch, frames);
  torch::Tensor out = torch::zeros({batch, frames, options.vqvae.vertices() * 3}, z_q.options());
  const auto lopt = torch::TensorOptions().dtype(torch::kLong).device(z_q.device());
  // Prefixes a .. c − 1 run as one batch padded to c frames (not to n): padding to the longest
  // prefix of a group of kPrefixGroup, instead of all n, does 0.6 n² frame rows of decoder work
  // instead of n² (and ≈ 0.45 n³ of attention instead of n³) for the same values up to rounding.
  constexpr int64_t kPrefixGroup = 32;
  for (int64_t b = 0; b < batch; ++b) {
    const int64_t n = lengths[static_cast<size_t>(b)];
    for (int64_t a = 0; a < n; a += kPrefixGroup) {
      const int64_t c = std::min(n, a + kPrefixGroup), m = c - a;
      torch::Tensor codes =
          z_q[b].narrow(0, 0, c * f).unsqueeze(0).expand({m, c * f, d});  // prefix a + i: row i
      torch::Tensor rows = torch::arange(m, lopt);
      torch::Tensor h =
          vqvae->decode_trunk(codes, rows + a + 1);  // [m, c, hidden]: prefix p has length p + 1
      out[b].narrow(0, a, m).copy_(vqvae->decoder->vertice_map_reverse(h.index({rows, rows + a})));
    }
  }
  return out;
}

std::string generate_mode_name(GenerateMode mode) {
  return enum_name(kGenerateModes, mode);
}

GenerateMode parse_generate_mode(const std::string& name) {
  if (auto m = find_enum(kGenerateModes, name)) return *m;
  TORCH_CHECK(false, "unknown generate mode '", name, "' (expected ", enum_choices(kGenerateModes), ")");
}

std::pair<torch::Tensor, torch::Tensor> PhonemeNetImpl::fused_input_embedding() {
  TORCH_CHECK(vqvae, "fused_input_embedding needs the VQ prior");
  const torch::nn::Linear& in = aligner->vertice_map;
  const torch::nn::Linear& head = vqvae->decoder->vertice_map_reverse;
  std::vector<std::pair<const void*, int64_t>> key;
  for (const torch::Tensor* t : {&in->weight, &in->bias, &head->weight, &head->bias})
    key.emplace_back(t->defined() ? t->data_ptr() : nullptr, t->defined() ? t->_version() : -1);
  if (!fused_.weight.defined() || key != fused_.key) {
    torch::NoGradGuard no_grad;
    fused_.weight = torch::matmul(in->weight, head->weight).contiguous();  // [d, V·3] · [V·3, h]
    fused_.bias = head->bias.defined() ? torch::addmv(in->bias, in->weight, head->bias) : in->bias.clone();
    fused_.key = key;
  }
  return {fused_.weight, fused_.bias};
}

std::pair<torch::Tensor, torch::Tensor> PhonemeNetImpl::generate_reference(
    const ModulationOutput& cond, const torch::Tensor& frame_lengths) {
  const int64_t batch = cond.hidden.size(0), frames = cond.hidden.size(1);
  const int64_t motion = options.vqvae.vertices() * 3;
  torch::Tensor mask = lengths_to_mask(frame_lengths, frames).to(cond.hidden.device());
  AlignerCache cache = aligner->start(cond.hidden, frame_lengths);
  torch::Tensor prev = torch::zeros({batch, motion}, cond.hidden.options());
  std::vector<torch::Tensor> steps, codes;
  const int64_t f = options.vqvae.face_quan_num(), d = options.vqvae.resolved_code_dim();
  for (int64_t t = 0; t < frames; ++t) {
    torch::Tensor out = aligner->step(prev, cache);  // [B, out]
    if (!vqvae) {
      steps.push_back(out);
      prev = out;
      continue;
    }
    QuantizerOutput q = vqvae->quantize(out.view({batch, f, d}), torch::Tensor());
    codes.push_back(q.z_q);
    if (t + 1 < frames) {  // decode the prefix (non-causal decoder), feed back its last frame
      torch::Tensor prefix_lengths = torch::clamp_max(frame_lengths, t + 1).clamp_min(1);
      torch::Tensor dec = vqvae->decode(torch::cat(codes, 1), prefix_lengths);  // [B, t+1, V·3]
      prev = dec.select(1, t);
    }
  }
  torch::Tensor maskf = mask.to(cond.hidden.dtype()).unsqueeze(2);
  if (!vqvae) return {torch::stack(steps, 1) * maskf, torch::Tensor()};
  torch::Tensor feats = torch::cat(codes, 1);  // [B, T·F, d] (already code vectors)
  QuantizerOutput q = vqvae->quantize(feats, frame_lengths);
  return {vqvae->decode(q.z_q, frame_lengths), q.indices};
}

std::pair<torch::Tensor, torch::Tensor> PhonemeNetImpl::generate_exact(const ModulationOutput& cond,
                                                                       const torch::Tensor& frame_lengths,
                                                                       const FrameCallback& on_frame) {
  const int64_t batch = cond.hidden.size(0), frames = cond.hidden.size(1);
  torch::Tensor mask = lengths_to_mask(frame_lengths, frames).to(cond.hidden.device());
  AlignerCache cache = aligner->start_diagonal(cond.hidden, frame_lengths);
  const torch::Tensor b_in = aligner->vertice_map->bias;  // embedding of zero motion
  torch::Tensor emb = b_in.unsqueeze(0).expand({batch, b_in.size(0)}).contiguous();
  if (!vqvae) {
    std::vector<torch::Tensor> steps;
    for (int64_t t = 0; t < frames; ++t) {
      steps.push_back(aligner->step_embedded(emb, cache));
      if (t + 1 < frames) emb = aligner->vertice_map(steps.back());
    }
    return {torch::stack(steps, 1) * mask.to(cond.hidden.dtype()).unsqueeze(2), torch::Tensor()};
  }
  const auto [w_fused, b_fused] = fused_input_embedding();
  const int64_t f = options.vqvae.face_quan_num(), d = options.vqvae.resolved_code_dim();
  torch::Tensor codes = torch::empty({batch, frames * f, d}, cond.hidden.options());
  // A causal decoder's trunk row t depends on frames <= t only: made one frame at a time, its cost does
  // not grow with t. The paper's decoder re-decodes the prefix for each frame.
  const bool causal = options.vqvae.causal();
  VqDecoderImpl::CausalState state;
  for (int64_t t = 0; t < frames; ++t) {
    torch::Tensor out = aligner->step_embedded(emb, cache);  // [B, F·d]
    codes.narrow(1, t * f, f).copy_(vqvae->quantize(out.view({batch, f, d}), torch::Tensor()).z_q);
    if (causal) {
      // Frame t's trunk row is final (padded frames of shorter items are masked out below); the last
      // frame comes from the whole decode after the loop.
      if (t + 1 < frames) {
        torch::Tensor h =
            vqvae->decoder->step_causal(codes.narrow(1, t * f, f).reshape({batch, f * d}), state);
        torch::Tensor e = dense(h, w_fused, b_fused);
        emb = torch::where(mask.select(1, t).unsqueeze(1), e, b_in);
        if (on_frame)
          on_frame(t, vqvae->decoder->vertice_map_reverse(h) * mask.select(1, t).unsqueeze(1).to(h.dtype()));
      }
      continue;
    }
    if (t + 1 < frames) {  // the prefix's trunk (non-causal), its frame t only, through the fused map
      torch::Tensor prefix_lengths = torch::clamp_max(frame_lengths, t + 1);
      torch::Tensor h = vqvae->decode_trunk_at(codes.narrow(1, 0, (t + 1) * f), prefix_lengths, t);
      torch::Tensor e = dense(h, w_fused, b_fused);                 // [B, d]
      emb = torch::where(mask.select(1, t).unsqueeze(1), e, b_in);  // a padded frame feeds zeros
      if (on_frame)  // causal decoder: frame t is final already
        on_frame(t, vqvae->decoder->vertice_map_reverse(h) * mask.select(1, t).unsqueeze(1).to(h.dtype()));
    }
  }
  QuantizerOutput q = vqvae->quantize(codes, frame_lengths);
  torch::Tensor deltas = vqvae->decode(q.z_q, frame_lengths);
  if (on_frame) on_frame(frames - 1, deltas.select(1, frames - 1));
  return {deltas, q.indices};
}

std::pair<torch::Tensor, torch::Tensor> PhonemeNetImpl::generate_fast(const ModulationOutput& cond,
                                                                      const torch::Tensor& frame_lengths,
                                                                      int64_t sweeps, int64_t chunk) {
  if (!vqvae) return generate_exact(cond, frame_lengths);  // the regression baseline has no trunk
  const int64_t batch = cond.hidden.size(0), frames = cond.hidden.size(1);
  const int64_t f = options.vqvae.face_quan_num(), d = options.vqvae.resolved_code_dim();
  const int64_t width = chunk > 0 ? std::min(chunk, frames) : frames;
  torch::Tensor mask = lengths_to_mask(frame_lengths, frames).to(cond.hidden.device());
  AlignerCache cache = aligner->start_diagonal(cond.hidden, frame_lengths);
  const torch::Tensor b_in = aligner->vertice_map->bias;  // embedding of zero motion
  const auto [w_fused, b_fused] = fused_input_embedding();
  // emb row t: the embedded motion fed to frame t (frame 0: zero motion; unknown rows: a guess).
  torch::Tensor emb = b_in.view({1, 1, -1}).expand({batch, frames, b_in.size(0)}).contiguous();
  torch::Tensor codes = torch::empty({batch, frames * f, d}, cond.hidden.options());
  for (int64_t a = 0; a < frames; a += width) {
    const int64_t b = std::min(a + width, frames), n = b - a;
    if (a > 0 && n > 1)  // guess: the motion holds at the chunk's first (exact) input
      emb.narrow(1, a + 1, n - 1).copy_(emb.narrow(1, a, 1).expand({batch, n - 1, emb.size(2)}));
    torch::Tensor previous;
    for (int64_t s = 0; s < sweeps; ++s) {
      AlignerImpl::rewind(cache, a);
      torch::Tensor feat = aligner->step_embedded_chunk(emb.narrow(1, a, n), cache);  // [B, n, F·d]
      QuantizerOutput q = vqvae->quantize(feat.reshape({batch, n * f, d}), torch::Tensor());
      codes.narrow(1, a * f, n * f).copy_(q.z_q);
      // Same codes as the previous sweep: emb already holds their feedback (fixed point).
      if (previous.defined() && torch::equal(previous, q.indices)) break;
      previous = q.indices;
      const bool last = s + 1 == sweeps;
      if (last && b == frames) break;
      // Feedback: the trunk over the prefix 0..b−1 feeds frames a+1..b (a padded frame feeds zeros).
      torch::Tensor prefix_lengths = torch::clamp_max(frame_lengths, b);
      torch::Tensor h = vqvae->decode_trunk(codes.narrow(1, 0, b * f), prefix_lengths).narrow(1, a, n);
      torch::Tensor e = torch::matmul(h, w_fused.t()) + b_fused;  // [B, n, d]
      e = torch::where(mask.narrow(1, a, n).unsqueeze(2), e, b_in);
      const int64_t fed = std::min(n, frames - a - 1);
      if (fed > 0) emb.narrow(1, a + 1, fed).copy_(e.narrow(1, 0, fed));
    }
  }
  QuantizerOutput q = vqvae->quantize(codes, frame_lengths);
  return {vqvae->decode(q.z_q, frame_lengths), q.indices};
}

GenerateOutput PhonemeNetImpl::generate(const torch::Tensor& phone_ids, const torch::Tensor& phone_lengths,
                                        const torch::Tensor& durations, const torch::Tensor& subject,
                                        const GenerateOptions& g) {
  TORCH_CHECK(g.samples() >= 1, "samples must be >= 1, got ", g.samples());
  TORCH_CHECK(g.fast_sweeps() >= 1, "fast_sweeps must be >= 1, got ", g.fast_sweeps());
  TORCH_CHECK(g.fast_chunk() >= 0, "fast_chunk must be >= 0, got ", g.fast_chunk());
  TORCH_CHECK(durations.dim() == 2, "durations must be [B, S], got ", durations.sizes());
  const torch::Tensor frame_lengths = durations.sum(1).to(torch::kLong);
  const int64_t samples = g.samples();
  GenerateOutput out;
  if (g.mode() == GenerateMode::kReference) {  // one straightforward loop per sample
    std::vector<torch::Tensor> all_deltas, all_indices;
    for (int64_t k = 0; k < samples; ++k) {
      ModulationOutput cond =
          condition(phone_ids, phone_lengths, durations, frame_lengths, subject, g.latent(), g.temperature());
      out.frame_mask = lengths_to_mask(frame_lengths, cond.hidden.size(1)).to(cond.hidden.device());
      auto [deltas, indices] = generate_reference(cond, frame_lengths);
      all_deltas.push_back(deltas);
      if (indices.defined()) all_indices.push_back(indices);
    }
    out.deltas = torch::stack(all_deltas, 0);
    if (!all_indices.empty()) out.indices = torch::stack(all_indices, 0);
    return out;
  }
  // Samples differ only through the modulation's latent; without it they are one computation.
  // The conditions are drawn in the reference's order (same random numbers), then run as one batch.
  const int64_t distinct = modulation ? samples : 1;
  std::vector<torch::Tensor> hidden;
  for (int64_t k = 0; k < distinct; ++k)
    hidden.push_back(
        condition(phone_ids, phone_lengths, durations, frame_lengths, subject, g.latent(), g.temperature())
            .hidden);
  const int64_t batch = hidden[0].size(0), frames = hidden[0].size(1);
  ModulationOutput cond;
  cond.hidden = distinct == 1 ? hidden[0] : torch::cat(hidden, 0);  // [K·B, T, C], sample-major
  const torch::Tensor lengths = distinct == 1 ? frame_lengths : frame_lengths.repeat({distinct});
  TORCH_CHECK(!g.on_frame() || (g.mode() == GenerateMode::kExact && vqvae && options.vqvae.causal()),
              "on_frame needs the exact mode and a causal VQ decoder (model.vqvae.causal): the frames of the "
              "paper's decoder change when later codes arrive");
  auto [deltas, indices] = g.mode() == GenerateMode::kFast
                               ? generate_fast(cond, lengths, g.fast_sweeps(), g.fast_chunk())
                               : generate_exact(cond, lengths, g.on_frame());
  auto per_sample = [&](const torch::Tensor& x) {
    std::vector<int64_t> shape{distinct, batch};
    shape.insert(shape.end(), x.sizes().begin() + 1, x.sizes().end());
    torch::Tensor y = x.view(shape);
    if (distinct == samples) return y;
    shape[0] = samples;
    return y.expand(shape).contiguous();
  };
  out.deltas = per_sample(deltas);
  if (indices.defined()) out.indices = per_sample(indices);
  out.frame_mask = lengths_to_mask(frame_lengths, frames).to(hidden[0].device());
  return out;
}

void PhonemeNetImpl::pretty_print(std::ostream& s) const {
  s << "phonemenet::PhonemeNet(mode=" << subject_mode_name(options.mode())
    << ", use_vq_prior=" << (options.use_vq_prior() ? "true" : "false")
    << ", kl_weight=" << options.kl_weight() << ")";
}

}  // namespace phonemenet
