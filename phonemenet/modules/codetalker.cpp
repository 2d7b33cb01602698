#include "phonemenet/modules/codetalker.h"

#include <torch/torch.h>

#include <vector>

#include "phonemenet/modules/faceformer.h"
#include "phonemenet/modules/functional.h"

namespace phonemenet {

CodeTalkerImpl::CodeTalkerImpl(CodeTalkerOptions o) : options(std::move(o)) {
  reset();
}

void CodeTalkerImpl::reset() {
  const CodeTalkerOptions& o = options;
  TORCH_CHECK(o.vqvae.vertices() >= 1 && o.subjects() >= 1, "codetalker: vertices and subjects must be >= 1");
  TORCH_CHECK(o.d_model() >= 2 && o.d_model() % 2 == 0 && o.heads() >= 1 && o.d_model() % o.heads() == 0,
              "codetalker: ", o.heads(), " heads do not divide the even width ", o.d_model());
  TORCH_CHECK(o.layers() >= 1 && o.period() >= 1 && o.max_frames() >= 1,
              "codetalker: bad layers/period/max_frames");
  frontend = register_module("frontend", AudioFrontend(o.frontend));
  audio_feature_map =
      register_module("audio_feature_map", torch::nn::Linear(frontend->out_dim(), o.d_model()));
  vertice_map = register_module("vertice_map", torch::nn::Linear(o.motion_dim(), o.d_model()));
  learnable_style_emb =
      register_module("learnable_style_emb", torch::nn::Embedding(o.subjects(), o.d_model()));
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.layers(); ++i)
    layers->push_back(TransformerDecoderLayer(o.d_model(), o.heads(), o.resolved_ffn(), o.dropout()));
  const int64_t code_width = o.vqvae.face_quan_num() * o.vqvae.resolved_code_dim();
  feat_map = register_module(
      "feat_map", torch::nn::Linear(torch::nn::LinearOptions(o.d_model(), code_width).bias(false)));
  {
    torch::NoGradGuard no_grad;
    feat_map->weight.zero_();
  }
  autoencoder = register_module("autoencoder", VqVae(o.vqvae));
  autoencoder->set_frozen(true);
}

void CodeTalkerImpl::load_vqvae(const VqVae& stage1) {
  TORCH_CHECK(stage1->options.vertices() == options.vqvae.vertices() &&
                  stage1->options.face_quan_num() == options.vqvae.face_quan_num() &&
                  stage1->options.resolved_code_dim() == options.vqvae.resolved_code_dim() &&
                  stage1->options.n_embed() == options.vqvae.n_embed(),
              "codetalker load_vqvae: the stage-1 model's layout (vertices ", stage1->options.vertices(),
              ", F ", stage1->options.face_quan_num(), ", code_dim ", stage1->options.resolved_code_dim(),
              ", n_embed ", stage1->options.n_embed(), ") differs from this model's");
  torch::NoGradGuard no_grad;
  auto mine = autoencoder->named_parameters(true);
  for (const auto& p : stage1->named_parameters(true)) {
    TORCH_CHECK(mine.contains(p.key()) && mine[p.key()].sizes() == p.value().sizes(),
                "codetalker load_vqvae: stage-1 tensor ", p.key(), " does not fit");
    mine[p.key()].copy_(p.value());
  }
  auto mine_b = autoencoder->named_buffers(true);
  for (const auto& b : stage1->named_buffers(true))
    if (mine_b.contains(b.key())) mine_b[b.key()].copy_(b.value());
  autoencoder->set_frozen(true);
}

void CodeTalkerImpl::train(bool on) {
  torch::nn::Module::train(on);
  autoencoder->eval();  // frozen: dropout off (the reference calls autoencoder.eval() every epoch)
}

torch::Tensor CodeTalkerImpl::memory(const torch::Tensor& wave, int64_t frames) {
  check_motion_frames("codetalker", frames, options.max_frames());
  return audio_feature_map(frontend(wave, frames));
}

torch::Tensor CodeTalkerImpl::style(const torch::Tensor& subject) {
  check_subject_ids("codetalker", subject, options.subjects());
  return learnable_style_emb(subject.to(torch::kLong)).unsqueeze(1);
}

CodeTalkerOutput CodeTalkerImpl::forward(const torch::Tensor& wave, const torch::Tensor& motion,
                                         const torch::Tensor& subject, const torch::Tensor& frame_lengths) {
  namespace F = torch::nn::functional;
  const CodeTalkerOptions& o = options;
  TORCH_CHECK(motion.dim() == 3 && motion.size(2) == o.motion_dim() && wave.dim() == 2 &&
                  wave.size(0) == motion.size(0),
              "codetalker expects wave [B, S] and motion [B, T, ", o.motion_dim(), "], got ", wave.sizes(),
              " and ", motion.sizes());
  const int64_t batch = motion.size(0), frames = motion.size(1);
  torch::Tensor padding;
  if (frame_lengths.defined()) {
    host_lengths(frame_lengths, batch, frames);
    padding = ~lengths_to_mask(frame_lengths.to(motion.device()), frames);
  }
  CodeTalkerOutput out;
  {
    torch::NoGradGuard no_grad;
    out.feat_gt_q =
        autoencoder->quantize(autoencoder->encode(motion, frame_lengths), frame_lengths).z_q.detach();
  }
  const torch::Tensor mem = memory(wave, frames);
  const torch::Tensor prev =
      torch::cat({torch::zeros_like(motion.slice(1, 0, 1)), motion.slice(1, 0, frames - 1)}, 1);
  torch::Tensor x = vertice_map(prev) + style(subject) +
                    periodic_positions(frames, o.d_model(), o.period(), motion.device()).unsqueeze(0);
  x = phonemenet::dropout(x, o.dropout(), is_training());
  x = decode_layers(layers, x, mem, o.heads(), o.period(), padding, padding);
  const int64_t c = o.vqvae.resolved_code_dim();
  out.feat_pred = feat_map(x).reshape({batch, frames * o.vqvae.face_quan_num(), c});
  const QuantizerOutput q = autoencoder->quantize(out.feat_pred, frame_lengths);
  out.deltas = autoencoder->decode(q.z_q, frame_lengths);
  return out;
}

torch::Tensor CodeTalkerImpl::generate(const torch::Tensor& wave, int64_t frames,
                                       const torch::Tensor& subject) {
  namespace F = torch::nn::functional;
  const CodeTalkerOptions& o = options;
  const torch::Tensor mem = memory(wave, frames);
  const torch::Tensor st = style(subject);
  const int64_t batch = mem.size(0), fq = o.vqvae.face_quan_num(), c = o.vqvae.resolved_code_dim();
  std::vector<DecoderLayerCache> caches = start_layers(layers, mem);
  const torch::Tensor pe = periodic_positions(frames, o.d_model(), o.period(), mem.device());
  const torch::Tensor slopes =
      torch::tensor(alibi_slopes(o.heads()), torch::kDouble).to(mem.device(), torch::kFloat);
  torch::Tensor prev = torch::zeros({batch, o.motion_dim()}, mem.options());
  std::vector<torch::Tensor> feats;
  for (int64_t t = 0; t < frames; ++t) {
    torch::Tensor x = vertice_map(prev).unsqueeze(1) + st + pe.slice(0, t, t + 1).unsqueeze(0);
    x = phonemenet::dropout(x, o.dropout(), is_training());
    x = step_layers(layers, x, caches, slopes, t, frames, o.period(), torch::Tensor());
    feats.push_back(feat_map(x));  // [B, 1, F·c]
    if (t + 1 < frames) {
      const torch::Tensor prefix = torch::cat(feats, 1).reshape({batch, (t + 1) * fq, c});
      const torch::Tensor decoded =
          autoencoder->decode(autoencoder->quantize(prefix, torch::Tensor()).z_q, torch::Tensor());
      prev = decoded.select(1, t);
    }
  }
  const torch::Tensor all = torch::cat(feats, 1).reshape({batch, frames * fq, c});
  return autoencoder->decode(autoencoder->quantize(all, torch::Tensor()).z_q, torch::Tensor());
}

void CodeTalkerImpl::pretty_print(std::ostream& s) const {
  const CodeTalkerOptions& o = options;
  s << "phonemenet::CodeTalker(frontend=" << o.frontend.kind() << ", motion=" << o.motion_dim()
    << ", subjects=" << o.subjects() << ", d=" << o.d_model() << ", layers=" << o.layers()
    << ", heads=" << o.heads() << ", ffn=" << o.resolved_ffn() << ", period=" << o.period()
    << ", codes=" << o.vqvae.face_quan_num() << "x" << o.vqvae.resolved_code_dim() << ")";
}

CodeTalkerLosses codetalker_loss(const CodeTalkerOutput& out, const torch::Tensor& target,
                                 const torch::Tensor& frame_lengths, const CodeTalkerOptions& options) {
  CodeTalkerLosses l;
  l.motion = masked_mse(out.deltas, target, frame_lengths);
  // Token lengths: F codes per real frame.
  torch::Tensor token_lengths;
  if (frame_lengths.defined()) token_lengths = frame_lengths * options.vqvae.face_quan_num();
  l.reg = masked_mse(out.feat_pred, out.feat_gt_q, token_lengths);
  l.total = options.motion_weight() * l.motion + options.reg_weight() * l.reg;
  return l;
}

}  // namespace phonemenet
