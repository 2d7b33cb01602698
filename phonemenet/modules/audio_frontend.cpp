#include "phonemenet/modules/audio_frontend.h"

#include <torch/nn/functional/activation.h>
#include <torch/nn/functional/padding.h>
#include <torch/nn/functional/upsampling.h>
#include <torch/nn/modules/conv.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "phonemenet/core/errors.h"
#include "phonemenet/modules/functional.h"

namespace phonemenet {

const std::vector<std::string>& audio_frontend_kinds() {
  static const std::vector<std::string> kinds = {"logmel", "wav2vec2"};
  return kinds;
}

torch::Tensor mel_filterbank(int64_t n_freqs, double f_min, double f_max, int64_t n_mels,
                             int64_t sample_rate) {
  TORCH_CHECK(n_freqs >= 2 && n_mels >= 1 && f_max > f_min && f_min >= 0, "mel_filterbank: bad sizes");
  auto hz_to_mel = [](double f) { return 2595.0 * std::log10(1.0 + f / 700.0); };
  const auto dopt = torch::TensorOptions().dtype(torch::kFloat64);
  const torch::Tensor freqs = torch::linspace(0, static_cast<double>(sample_rate) / 2, n_freqs, dopt);
  const torch::Tensor mels = torch::linspace(hz_to_mel(f_min), hz_to_mel(f_max), n_mels + 2, dopt);
  const torch::Tensor pts = 700.0 * (torch::pow(10.0, mels / 2595.0) - 1.0);  // [n_mels + 2] Hz
  const torch::Tensor diff = pts.slice(0, 1) - pts.slice(0, 0, n_mels + 1);   // [n_mels + 1]
  const torch::Tensor slopes = pts.unsqueeze(0) - freqs.unsqueeze(1);         // [n_freqs, n_mels + 2]
  const torch::Tensor down = -slopes.slice(1, 0, n_mels) / diff.slice(0, 0, n_mels);
  const torch::Tensor up = slopes.slice(1, 2) / diff.slice(0, 1);
  return torch::clamp_min(torch::min(down, up), 0.0).to(torch::kFloat32);
}

LogMelImpl::LogMelImpl(AudioFrontendOptions o) : options(std::move(o)) {
  reset();
}

void LogMelImpl::reset() {
  const AudioFrontendOptions& o = options;
  TORCH_CHECK(o.n_fft() >= 2 && o.hop() >= 1 && o.n_mels() >= 1 && o.sample_rate() >= 1000,
              "logmel: bad sizes n_fft ", o.n_fft(), ", hop ", o.hop(), ", n_mels ", o.n_mels());
  const int64_t n = o.n_fft(), bins = n / 2 + 1;
  const auto dopt = torch::TensorOptions().dtype(torch::kFloat64);
  // Periodic Hann window (torch.hann_window default).
  const torch::Tensor k = torch::arange(n, dopt);
  const torch::Tensor window = 0.5 - 0.5 * torch::cos(2.0 * M_PI * k / static_cast<double>(n));
  const torch::Tensor f = torch::arange(bins, dopt);
  const torch::Tensor angle = 2.0 * M_PI * k.unsqueeze(1) * f.unsqueeze(0) / static_cast<double>(n);
  dft_real = register_buffer("dft_real", (window.unsqueeze(1) * torch::cos(angle)).to(torch::kFloat32));
  dft_imag = register_buffer("dft_imag", (-window.unsqueeze(1) * torch::sin(angle)).to(torch::kFloat32));
  const double f_max = o.f_max() > 0 ? o.f_max() : static_cast<double>(o.sample_rate()) / 2;
  filterbank =
      register_buffer("filterbank", mel_filterbank(bins, o.f_min(), f_max, o.n_mels(), o.sample_rate()));
}

torch::Tensor LogMelImpl::forward(const torch::Tensor& wave) {
  namespace F = torch::nn::functional;
  TORCH_CHECK(wave.dim() == 2 && wave.size(1) >= 1, "logmel expects wave [B, S], got ", wave.sizes());
  const int64_t n = options.n_fft(), pad = n / 2;
  const torch::Tensor x = wave.to(torch::kFloat32).unsqueeze(1);  // [B, 1, S]
  const bool reflect = wave.size(1) > pad;
  const torch::Tensor padded = (reflect ? F::pad(x, F::PadFuncOptions({pad, pad}).mode(torch::kReflect))
                                        : F::pad(x, F::PadFuncOptions({pad, pad}).mode(torch::kConstant)))
                                   .squeeze(1);
  const torch::Tensor frames = padded.unfold(1, n, options.hop());  // [B, 1 + S / hop, n_fft]
  const torch::Tensor re = torch::matmul(frames, dft_real), im = torch::matmul(frames, dft_imag);
  const torch::Tensor power = re * re + im * im;  // [B, F, bins]
  return torch::log(torch::matmul(power, filterbank) + 1e-6);
}

AudioFrontendImpl::AudioFrontendImpl(AudioFrontendOptions o) : options(std::move(o)) {
  const auto& kinds = audio_frontend_kinds();
  if (std::find(kinds.begin(), kinds.end(), options.kind()) == kinds.end()) {
    std::string known;
    for (const auto& k : kinds) known += (known.empty() ? "" : ", ") + k;
    throw ConfigError("model.frontend.kind: unknown audio front end " + quote(options.kind()) +
                      " (known: " + known + ")");
  }
  reset();
}

void AudioFrontendImpl::reset() {
  const AudioFrontendOptions& o = options;
  if (o.kind() == "wav2vec2") {
    wav2vec2 = register_module("wav2vec2", Wav2Vec2(o.wav2vec2()));
    wav2vec2->freeze_feature_extractor();
    return;
  }
  TORCH_CHECK(o.channels() >= 1 && o.conv_layers() >= 1 && o.kernel() >= 1 && o.kernel() % 2 == 1,
              "audio front end: channels and conv_layers must be >= 1 and the kernel odd, got ", o.channels(),
              ", ", o.conv_layers(), ", ", o.kernel());
  logmel = register_module("logmel", LogMel(o));
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({o.n_mels()})));
  convs = register_module("convs", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.conv_layers(); ++i)
    convs->push_back(torch::nn::Conv1d(
        torch::nn::Conv1dOptions(i == 0 ? o.n_mels() : o.channels(), o.channels(), o.kernel())
            .padding(o.kernel() / 2)));
}

int64_t AudioFrontendImpl::out_dim() const {
  if (wav2vec2) return options.wav2vec2().hidden();
  return options.channels();
}

torch::Tensor AudioFrontendImpl::forward(const torch::Tensor& wave, int64_t frames) {
  namespace F = torch::nn::functional;
  TORCH_CHECK(frames >= 1, "audio front end: frames must be >= 1, got ", frames);
  if (wav2vec2) return wav2vec2->forward(wave.to(torch::kFloat32), frames);
  torch::Tensor x = norm(logmel(wave)).transpose(1, 2);  // [B, n_mels, F]
  for (size_t i = 0; i < convs->size(); ++i) {
    x = F::gelu(convs[i]->as<torch::nn::Conv1dImpl>()->forward(x));
    x = phonemenet::dropout(x, options.dropout(), is_training());
  }
  // Linear re-timing to the motion frames (align_corners, as the references re-time wav2vec 2.0).
  if (x.size(2) == 1) {
    x = x.expand({x.size(0), x.size(1), frames});
  } else {
    x = F::interpolate(x, F::InterpolateFuncOptions()
                              .size(std::vector<int64_t>{frames})
                              .mode(torch::kLinear)
                              .align_corners(true));
  }
  return x.transpose(1, 2).contiguous();  // [B, frames, channels]
}

}  // namespace phonemenet
