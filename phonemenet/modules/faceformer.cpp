#include "phonemenet/modules/faceformer.h"

#include <torch/torch.h>

#include <vector>

#include "phonemenet/modules/functional.h"

namespace phonemenet {

torch::Tensor masked_mse(const torch::Tensor& pred, const torch::Tensor& target,
                         const torch::Tensor& frame_lengths) {
  TORCH_CHECK(pred.sizes() == target.sizes() && pred.dim() == 3, "masked_mse: prediction ", pred.sizes(),
              " vs target ", target.sizes());
  if (!frame_lengths.defined()) return (pred - target).pow(2).mean();
  const torch::Tensor mask =
      lengths_to_mask(frame_lengths.to(pred.device()), pred.size(1)).unsqueeze(-1).to(pred.scalar_type());
  return ((pred - target).pow(2) * mask).sum() / (mask.sum() * pred.size(2)).clamp_min(1);
}

FaceFormerImpl::FaceFormerImpl(FaceFormerOptions o) : options(std::move(o)) {
  reset();
}

void FaceFormerImpl::reset() {
  const FaceFormerOptions& o = options;
  TORCH_CHECK(o.motion_dim() >= 1 && o.subjects() >= 1,
              "faceformer: motion_dim and subjects must be >= 1, got ", o.motion_dim(), ", ", o.subjects());
  TORCH_CHECK(o.d_model() >= 2 && o.d_model() % 2 == 0 && o.heads() >= 1 && o.d_model() % o.heads() == 0,
              "faceformer: ", o.heads(), " heads do not divide the even width ", o.d_model());
  TORCH_CHECK(o.layers() >= 1 && o.period() >= 1 && o.max_frames() >= 1,
              "faceformer: bad layers/period/max_frames");
  frontend = register_module("frontend", AudioFrontend(o.frontend));
  audio_feature_map =
      register_module("audio_feature_map", torch::nn::Linear(frontend->out_dim(), o.d_model()));
  vertice_map = register_module("vertice_map", torch::nn::Linear(o.motion_dim(), o.d_model()));
  obj_vector = register_module(
      "obj_vector", torch::nn::Linear(torch::nn::LinearOptions(o.subjects(), o.d_model()).bias(false)));
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.layers(); ++i)
    layers->push_back(TransformerDecoderLayer(o.d_model(), o.heads(), o.resolved_ffn(), o.dropout()));
  vertice_map_r = register_module("vertice_map_r", torch::nn::Linear(o.d_model(), o.motion_dim()));
  torch::NoGradGuard no_grad;
  vertice_map_r->weight.zero_();
  vertice_map_r->bias.zero_();
}

torch::Tensor FaceFormerImpl::memory(const torch::Tensor& wave, int64_t frames) {
  check_motion_frames("faceformer", frames, options.max_frames());
  return audio_feature_map(frontend(wave, frames));
}

torch::Tensor FaceFormerImpl::style(const torch::Tensor& subject) {
  check_subject_ids("faceformer", subject, options.subjects());
  const torch::Tensor one_hot =
      torch::one_hot(subject.to(torch::kLong), options.subjects()).to(obj_vector->weight.scalar_type());
  return obj_vector(one_hot).unsqueeze(1);
}

torch::Tensor FaceFormerImpl::forward(const torch::Tensor& wave, const torch::Tensor& motion,
                                      const torch::Tensor& subject, const torch::Tensor& frame_lengths) {
  namespace F = torch::nn::functional;
  const FaceFormerOptions& o = options;
  TORCH_CHECK(motion.dim() == 3 && motion.size(2) == o.motion_dim() && wave.dim() == 2 &&
                  wave.size(0) == motion.size(0),
              "faceformer expects wave [B, S] and motion [B, T, ", o.motion_dim(), "], got ", wave.sizes(),
              " and ", motion.sizes());
  const int64_t batch = motion.size(0), frames = motion.size(1);
  const torch::Tensor mem = memory(wave, frames);
  const torch::Tensor st = style(subject);
  if (!o.teacher_forcing()) return rollout(mem, st, frames);
  torch::Tensor padding;
  if (frame_lengths.defined()) {
    host_lengths(frame_lengths, batch, frames);
    padding = ~lengths_to_mask(frame_lengths.to(motion.device()), frames);
  }
  const torch::Tensor prev =
      torch::cat({torch::zeros_like(motion.slice(1, 0, 1)), motion.slice(1, 0, frames - 1)}, 1);
  torch::Tensor x = vertice_map(prev) + st +
                    periodic_positions(frames, o.d_model(), o.period(), motion.device()).unsqueeze(0);
  x = phonemenet::dropout(x, o.dropout(), is_training());
  x = decode_layers(layers, x, mem, o.heads(), o.period(), padding, padding);
  return vertice_map_r(x);
}

torch::Tensor FaceFormerImpl::rollout(const torch::Tensor& mem, const torch::Tensor& st, int64_t frames) {
  namespace F = torch::nn::functional;
  const FaceFormerOptions& o = options;
  const int64_t batch = mem.size(0);
  std::vector<DecoderLayerCache> caches = start_layers(layers, mem);
  const torch::Tensor pe = periodic_positions(frames, o.d_model(), o.period(), mem.device());
  const torch::Tensor slopes =
      torch::tensor(alibi_slopes(o.heads()), torch::kDouble).to(mem.device(), torch::kFloat);
  torch::Tensor prev = torch::zeros({batch, o.motion_dim()}, mem.options());
  std::vector<torch::Tensor> outs;
  for (int64_t t = 0; t < frames; ++t) {
    torch::Tensor x = vertice_map(prev).unsqueeze(1) + st + pe.slice(0, t, t + 1).unsqueeze(0);
    x = phonemenet::dropout(x, o.dropout(), is_training());
    x = step_layers(layers, x, caches, slopes, t, frames, o.period(), torch::Tensor());
    const torch::Tensor out = vertice_map_r(x).squeeze(1);  // [B, M]
    outs.push_back(out);
    prev = out;
  }
  return torch::stack(outs, 1);
}

torch::Tensor FaceFormerImpl::generate(const torch::Tensor& wave, int64_t frames,
                                       const torch::Tensor& subject) {
  return rollout(memory(wave, frames), style(subject), frames);
}

void FaceFormerImpl::pretty_print(std::ostream& s) const {
  const FaceFormerOptions& o = options;
  s << "phonemenet::FaceFormer(frontend=" << o.frontend.kind() << ", motion=" << o.motion_dim()
    << ", subjects=" << o.subjects() << ", d=" << o.d_model() << ", layers=" << o.layers()
    << ", heads=" << o.heads() << ", ffn=" << o.resolved_ffn() << ", period=" << o.period()
    << ", teacher_forcing=" << (o.teacher_forcing() ? "true" : "false") << ")";
}

}  // namespace phonemenet
