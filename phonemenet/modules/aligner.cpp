#include "phonemenet/modules/aligner.h"

#include <torch/nn/init.h>

#include <string>

#include "phonemenet/modules/functional.h"

namespace phonemenet {

namespace aligner_detail {

torch::Tensor padding_of(const torch::Tensor& frame_lengths, int64_t batch, int64_t frames) {
  if (!frame_lengths.defined()) return torch::Tensor();
  host_lengths(frame_lengths, batch, frames);
  return ~lengths_to_mask(frame_lengths, frames);
}

}  // namespace aligner_detail

AlignerImpl::AlignerImpl(AlignerOptions o) : options(std::move(o)) {
  reset();
}

void AlignerImpl::reset() {
  const AlignerOptions& o = options;
  TORCH_CHECK(o.motion_dim() >= 1 && o.memory_dim() >= 1 && o.output_dim() >= 1,
              "aligner: motion_dim, memory_dim and output_dim must be >= 1, got ", o.motion_dim(), ", ",
              o.memory_dim(), ", ", o.output_dim());
  TORCH_CHECK(o.d_model() >= 2 && o.d_model() % 2 == 0 && o.heads() >= 1 && o.d_model() % o.heads() == 0,
              "aligner: ", o.heads(), " heads do not divide the even width ", o.d_model());
  TORCH_CHECK(o.period() >= 1 && o.max_frames() >= 1, "aligner: period and max_frames must be >= 1");
  TORCH_CHECK(o.band() >= 0, "aligner: band must be >= 0, got ", o.band());
  vertice_map = register_module("vertice_map", torch::nn::Linear(o.motion_dim(), o.d_model()));
  memory_map = register_module("memory_map", torch::nn::Linear(o.memory_dim(), o.d_model()));
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.layers(); ++i)
    layers->push_back(TransformerDecoderLayer(o.d_model(), o.heads(), o.ffn(), o.dropout()));
  feat_map = register_module(
      "feat_map", torch::nn::Linear(torch::nn::LinearOptions(o.d_model(), o.output_dim()).bias(false)));
  torch::NoGradGuard no_grad;
  feat_map->weight.zero_();
}

torch::Tensor AlignerImpl::shift_right(const torch::Tensor& motion) {
  TORCH_CHECK(motion.dim() == 3, "shift_right expects [B, T, M], got ", motion.sizes());
  return torch::cat({torch::zeros_like(motion.slice(1, 0, 1)), motion.slice(1, 0, motion.size(1) - 1)}, 1);
}

torch::Tensor AlignerImpl::forward(const torch::Tensor& prev_motion, const torch::Tensor& memory,
                                   const torch::Tensor& frame_lengths) {
  namespace F = torch::nn::functional;
  const AlignerOptions& o = options;
  TORCH_CHECK(prev_motion.dim() == 3 && prev_motion.size(2) == o.motion_dim(),
              "aligner expects motion [B, T, ", o.motion_dim(), "], got ", prev_motion.sizes());
  const int64_t batch = prev_motion.size(0), frames = prev_motion.size(1);
  TORCH_CHECK(frames >= 1 && frames <= o.max_frames(), "aligner: ", frames, " frames is outside 1..",
              o.max_frames(), " (aligner.max_frames)");
  TORCH_CHECK(memory.dim() == 3 && memory.size(0) == batch && memory.size(2) == o.memory_dim() &&
                  memory.size(1) >= frames && memory.size(1) % frames == 0,
              "aligner expects memory [", batch, ", k·", frames, ", ", o.memory_dim(), "], got ",
              memory.sizes());
  debug_check_finite(prev_motion, "aligner motion input");
  debug_check_finite(memory, "aligner memory");
  torch::Tensor padding = aligner_detail::padding_of(frame_lengths, batch, frames);
  torch::Tensor memory_padding = padding.defined() && memory.size(1) == frames ? padding : torch::Tensor();
  torch::Tensor x = vertice_map(prev_motion) +
                    periodic_positions(frames, o.d_model(), o.period(), prev_motion.device()).unsqueeze(0);
  x = phonemenet::dropout(x, o.dropout(), is_training());
  x = decode_layers(layers, x, memory_map(memory), o.heads(), o.period(), padding, memory_padding,
                    /*shortcut=*/true, o.band());
  return feat_map(x);
}

namespace aligner_detail {

/// What both caches start from: memory checked (one frame per output frame), its padding, the frame count.
AlignerCache begin_cache(const AlignerOptions& o, const torch::Tensor& memory,
                         const torch::Tensor& frame_lengths) {
  TORCH_CHECK(memory.dim() == 3 && memory.size(2) == o.memory_dim(), "aligner expects memory [B, S, ",
              o.memory_dim(), "], got ", memory.sizes());
  TORCH_CHECK(memory.size(1) >= 1 && memory.size(1) <= o.max_frames(), "aligner: ", memory.size(1),
              " frames is outside 1..", o.max_frames(), " (aligner.max_frames)");
  debug_check_finite(memory, "aligner memory");
  AlignerCache cache;
  cache.frames = memory.size(1);
  cache.memory_padding = padding_of(frame_lengths, memory.size(0), cache.frames);
  return cache;
}

}  // namespace aligner_detail

AlignerCache AlignerImpl::start(const torch::Tensor& memory, const torch::Tensor& frame_lengths) {
  AlignerCache cache = aligner_detail::begin_cache(options, memory, frame_lengths);
  cache.layers = start_layers(layers, memory_map(memory));
  return cache;
}

torch::Tensor AlignerImpl::step(const torch::Tensor& prev, AlignerCache& cache) {
  namespace F = torch::nn::functional;
  const AlignerOptions& o = options;
  TORCH_CHECK(prev.dim() == 2 && prev.size(1) == o.motion_dim(), "aligner step expects prev [B, ",
              o.motion_dim(), "], got ", prev.sizes());
  TORCH_CHECK(cache.position < cache.frames, "aligner step: all ", cache.frames, " frames are done");
  TORCH_CHECK(static_cast<int64_t>(cache.layers.size()) == o.layers(), "aligner step: cache was not started");
  const int64_t t = cache.position;
  torch::Tensor x =
      vertice_map(prev).unsqueeze(1) +
      periodic_positions(t + 1, o.d_model(), o.period(), prev.device()).slice(0, t, t + 1).unsqueeze(0);
  x = phonemenet::dropout(x, o.dropout(), is_training());
  // Row t of the biased mask over keys 0..t (all allowed: causal).
  torch::Tensor slopes = torch::tensor(alibi_slopes(o.heads()), torch::kDouble).to(x.device(), torch::kFloat);
  x = step_layers(layers, x, cache.layers, slopes, t, cache.frames, o.period(), cache.memory_padding,
                  o.band());
  ++cache.position;
  return feat_map(x).squeeze(1);
}

AlignerCache AlignerImpl::start_diagonal(const torch::Tensor& memory, const torch::Tensor& frame_lengths) {
  const AlignerOptions& o = options;
  TORCH_CHECK(!is_training(), "aligner start_diagonal is for eval mode (no dropout)");
  AlignerCache cache = aligner_detail::begin_cache(o, memory, frame_lengths);
  torch::Tensor mem = memory_map(memory);
  for (size_t i = 0; i < layers->size(); ++i)
    cache.layers.push_back(
        layers[i]->as<TransformerDecoderLayerImpl>()->start_diagonal(mem, cache.memory_padding, o.band()));
  cache.positions =
      periodic_positions(cache.frames, o.d_model(), o.period(), memory.device()).to(memory.dtype());
  cache.self_bias =
      biased_causal_mask(o.heads(), cache.frames, o.period(), memory.device()).to(memory.dtype());
  return cache;
}

torch::Tensor AlignerImpl::step_embedded(const torch::Tensor& emb, AlignerCache& cache) {
  const AlignerOptions& o = options;
  TORCH_CHECK(emb.dim() == 2 && emb.size(1) == o.d_model(), "aligner step expects emb [B, ", o.d_model(),
              "], got ", emb.sizes());
  return step_embedded_chunk(emb.unsqueeze(1), cache).squeeze(1);
}

torch::Tensor AlignerImpl::step_embedded_chunk(const torch::Tensor& emb, AlignerCache& cache) {
  const AlignerOptions& o = options;
  TORCH_CHECK(emb.dim() == 3 && emb.size(1) >= 1 && emb.size(2) == o.d_model(),
              "aligner step expects emb [B, n, ", o.d_model(), "], got ", emb.sizes());
  TORCH_CHECK(cache.positions.defined(), "aligner step_embedded: cache was not started with start_diagonal");
  const int64_t t = cache.position, n = emb.size(1);
  TORCH_CHECK(t + n <= cache.frames, "aligner step: ", t, " + ", n, " frames exceed the ", cache.frames,
              " frames of the cache (all frames are done)");
  torch::Tensor x = emb + cache.positions.narrow(0, t, n).unsqueeze(0);
  torch::Tensor bias = cache.self_bias.narrow(1, t, n).narrow(2, 0, t + n);  // [H, n, t+n]
  for (size_t i = 0; i < layers->size(); ++i)
    x = layers[i]->as<TransformerDecoderLayerImpl>()->step_diagonal(x, cache.layers[i], bias);
  cache.position = t + n;
  return dense(x, feat_map->weight, feat_map->bias);
}

void AlignerImpl::rewind(AlignerCache& cache, int64_t position) {
  TORCH_CHECK(position >= 0 && position <= cache.position, "aligner rewind to ", position, " outside 0..",
              cache.position);
  cache.position = position;
  for (DecoderLayerCache& l : cache.layers) l.filled = position;
}

torch::Tensor AlignerImpl::forward_embedded(const torch::Tensor& emb, const AlignerCache& cache) {
  const AlignerOptions& o = options;
  TORCH_CHECK(cache.positions.defined(),
              "aligner forward_embedded: cache was not started with start_diagonal");
  TORCH_CHECK(emb.dim() == 3 && emb.size(1) == cache.frames && emb.size(2) == o.d_model(),
              "aligner forward_embedded expects emb [B, ", cache.frames, ", ", o.d_model(), "], got ",
              emb.sizes());
  torch::Tensor x = emb + cache.positions.unsqueeze(0);
  for (size_t i = 0; i < layers->size(); ++i)
    x = layers[i]->as<TransformerDecoderLayerImpl>()->forward_diagonal(x, cache.layers[i], cache.self_bias,
                                                                       cache.memory_padding);
  return feat_map(x);
}

void AlignerImpl::pretty_print(std::ostream& s) const {
  const AlignerOptions& o = options;
  s << "phonemenet::Aligner(motion=" << o.motion_dim() << ", memory=" << o.memory_dim()
    << ", out=" << o.output_dim() << ", d=" << o.d_model() << ", layers=" << o.layers()
    << ", heads=" << o.heads() << ", ffn=" << o.ffn() << ", dropout=" << o.dropout()
    << ", period=" << o.period() << (o.band() > 0 ? ", band=" + std::to_string(o.band()) : "") << ")";
}

}  // namespace phonemenet
