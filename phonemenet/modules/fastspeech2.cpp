#include "phonemenet/modules/fastspeech2.h"

#include <torch/nn/init.h>

#include <algorithm>
#include <vector>

#include "phonemenet/modules/functional.h"

namespace phonemenet {

torch::Tensor regulate_length(const torch::Tensor& x, const torch::Tensor& frames) {
  TORCH_CHECK(x.dim() == 3, "regulate_length: x must be [B, S, C], got ", x.sizes());
  TORCH_CHECK(frames.dim() == 2 && frames.size(0) == x.size(0) && frames.size(1) == x.size(1) &&
                  frames.scalar_type() == torch::kLong,
              "regulate_length: frames must be int64 [B, S] = ", x.sizes().slice(0, 2), ", got ",
              frames.scalar_type(), " ", frames.sizes());
  const torch::Tensor f = frames.to(torch::kCPU).contiguous();
  TORCH_CHECK(f.min().item<int64_t>() >= 0, "regulate_length: frames must be >= 0");
  const int64_t batch = x.size(0), phones = x.size(1);
  const torch::Tensor totals = f.sum(1);
  const int64_t t_max = std::max<int64_t>(1, totals.max().item<int64_t>());
  // Index of the phone behind every frame (phones = the zero row appended at the end, for padding).
  std::vector<int64_t> index(static_cast<size_t>(batch * t_max), phones);
  const int64_t* fp = f.data_ptr<int64_t>();
  for (int64_t b = 0; b < batch; ++b) {
    int64_t t = 0;
    for (int64_t s = 0; s < phones; ++s)
      for (int64_t k = 0; k < fp[b * phones + s]; ++k) index[static_cast<size_t>(b * t_max + t++)] = s;
  }
  const torch::Tensor idx =
      torch::from_blob(index.data(), {batch, t_max}, torch::kLong).clone().to(x.device());
  const torch::Tensor padded = torch::cat({x, torch::zeros({batch, 1, x.size(2)}, x.options())}, 1);
  return padded.gather(1, idx.unsqueeze(-1).expand({batch, t_max, x.size(2)}));
}

FastSpeech2Impl::FastSpeech2Impl(FastSpeech2Options o) : options(std::move(o)) {
  reset();
}

void FastSpeech2Impl::reset() {
  const auto& o = options;
  TORCH_CHECK(o.voices() >= 1, "FastSpeech2: voices must be >= 1, got ", o.voices());
  TORCH_CHECK(o.n_mels() >= 1, "FastSpeech2: n_mels must be >= 1, got ", o.n_mels());
  TORCH_CHECK(o.decoder_layers() >= 1, "FastSpeech2: decoder_layers must be >= 1, got ", o.decoder_layers());
  TORCH_CHECK(o.variance_dropout() >= 0 && o.variance_dropout() < 1,
              "FastSpeech2: variance_dropout must be in [0, 1), got ", o.variance_dropout());
  const int64_t c = o.encoder().d_model();
  text_encoder = register_module("text_encoder", TextEncoder(o.encoder()));
  spk_embed = register_module("spkEmbed", torch::nn::Embedding(o.voices(), c));
  torch::nn::init::normal_(spk_embed->weight, 0.0, 0.1);
  const auto variance = DurationPredictorOptions(c).kernel(o.variance_kernel()).dropout(o.variance_dropout());
  pitch_pred = register_module("pitchPred", DurationPredictor(variance));
  energy_pred = register_module("energyPred", DurationPredictor(variance));
  pitch_embed = register_module("pitchEmbed", text_encoder_detail::SbConv1d(1, c, 3));
  energy_embed = register_module("energyEmbed", text_encoder_detail::SbConv1d(1, c, 3));
  TextEncoderOptions dec = o.encoder();
  dec.layers(o.decoder_layers());
  decoder = register_module("decoder", text_encoder_detail::TransformerStack(dec));
  linear = register_module("linear", text_encoder_detail::SbLinear(c, o.n_mels()));
}

FastSpeech2Output FastSpeech2Impl::forward(const torch::Tensor& tokens, const torch::Tensor& phone_lengths,
                                           const torch::Tensor& frames, const torch::Tensor& voice,
                                           const torch::Tensor& pitch, const torch::Tensor& energy) {
  TORCH_CHECK(voice.dim() == 1 && voice.size(0) == tokens.size(0) && voice.scalar_type() == torch::kLong,
              "FastSpeech2: voice must be int64 [B], got ", voice.scalar_type(), " ", voice.sizes());
  const int64_t vmin = voice.min().item<int64_t>(), vmax = voice.max().item<int64_t>();
  TORCH_CHECK(vmin >= 0 && vmax < options.voices(), "FastSpeech2: voice ids must lie in 0..",
              options.voices() - 1, ", got ", vmin, "..", vmax);
  FastSpeech2Output out;
  const TextEncoderOutput enc = text_encoder->forward(tokens, phone_lengths);
  out.phone_mask = enc.mask;
  out.log_durations = enc.log_durations;
  const torch::Tensor pm = enc.mask.unsqueeze(-1).to(torch::kFloat);
  const torch::Tensor lengths = enc.mask.sum(1);
  torch::Tensor h = (enc.hidden + spk_embed(voice.to(enc.hidden.device())).unsqueeze(1)) * pm;
  out.pitch = pitch_pred(h, enc.mask);
  out.energy = energy_pred(h, enc.mask);
  const torch::Tensor p = pitch.defined() ? pitch.to(h.device(), torch::kFloat) : out.pitch;
  const torch::Tensor e = energy.defined() ? energy.to(h.device(), torch::kFloat) : out.energy;
  TORCH_CHECK(p.sizes() == enc.mask.sizes() && e.sizes() == enc.mask.sizes(),
              "FastSpeech2: pitch and energy must be [B, S] = ", enc.mask.sizes(), ", got ", p.sizes(),
              " and ", e.sizes());
  h = h + (pitch_embed(p.unsqueeze(-1) * pm, lengths) + energy_embed(e.unsqueeze(-1) * pm, lengths)) * pm;
  torch::Tensor x = regulate_length(h, frames.to(torch::kLong));
  const int64_t t = x.size(1);
  const torch::Tensor frame_lengths = frames.to(torch::kCPU, torch::kLong).sum(1).clamp_min(1).to(x.device());
  out.frame_mask = torch::arange(t, frame_lengths.options()).unsqueeze(0) < frame_lengths.unsqueeze(1);
  const torch::Tensor fm = out.frame_mask.unsqueeze(-1).to(torch::kFloat);
  x = (x + sinusoidal_positions(t, options.encoder().d_model(), x.device()).unsqueeze(0)) * fm;
  x = decoder(x, frame_lengths, out.frame_mask.logical_not());
  out.mel = linear(x) * fm;
  return out;
}

void FastSpeech2Impl::pretty_print(std::ostream& s) const {
  const auto& o = options;
  s << "phonemenet::FastSpeech2(d_model=" << o.encoder().d_model()
    << ", encoder_layers=" << o.encoder().layers() << ", decoder_layers=" << o.decoder_layers()
    << ", voices=" << o.voices() << ", n_mels=" << o.n_mels() << ")";
}

}  // namespace phonemenet
