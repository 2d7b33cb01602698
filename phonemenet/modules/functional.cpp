#include "phonemenet/modules/functional.h"

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/Parallel.h>
#include <torch/nn/functional/dropout.h>
#include <torch/nn/functional/linear.h>
#include <torch/nn/functional/padding.h>

#include <cmath>
#include <limits>
#include <mutex>
#include <string>

#include "phonemenet/core/rng.h"

namespace phonemenet {

namespace dropout_detail {

constexpr uint64_t kGolden = 0x9E3779B97F4A7C15ULL;

uint64_t draw_seed() {
  at::Generator gen = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(gen.mutex());
  return gen.get<at::CPUGeneratorImpl>()->random64();
}

struct Keep {
  uint64_t seed, threshold;  // keep element i iff splitmix64(seed + i·φ) >> 40 < threshold (core/rng.h)
  float scale;
  float at(uint64_t i) const { return (splitmix64(seed + i * kGolden) >> 40) < threshold ? scale : 0.0f; }
};

Keep keep_rule(double p) {
  TORCH_CHECK(p >= 0 && p < 1, "dropout probability must be in [0, 1), got ", p);
  Keep k;
  k.seed = draw_seed();
  k.threshold = static_cast<uint64_t>(std::llround((1.0 - p) * 16777216.0));
  k.scale = static_cast<float>(1.0 / (1.0 - p));
  return k;
}

}  // namespace dropout_detail

torch::Tensor dropout(const torch::Tensor& x, double p, bool training) {
  if (!training || p <= 0) return x;
  if (!x.device().is_cpu())
    return torch::nn::functional::dropout(x, torch::nn::functional::DropoutFuncOptions().p(p).training(true));
  const dropout_detail::Keep keep = dropout_detail::keep_rule(p);
  torch::Tensor noise = torch::empty(x.sizes(), x.options().dtype(torch::kFloat));
  float* out = noise.data_ptr<float>();
  at::parallel_for(0, noise.numel(), 1 << 14, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) out[i] = keep.at(static_cast<uint64_t>(i));
  });
  return x * noise.to(x.scalar_type());
}

torch::Tensor dense(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias) {
  const int64_t k = x.dim() >= 1 ? x.size(-1) : 0;
  if (x.dim() < 1 || k == 0 || x.numel() != k || weight.dim() != 2 || weight.size(1) != k)
    return torch::nn::functional::linear(x, weight, bias);
  std::vector<int64_t> shape(x.sizes().begin(), x.sizes().end());
  shape.back() = weight.size(0);
  const torch::Tensor row = x.reshape({k});
  return (bias.defined() ? torch::addmv(bias, weight, row) : torch::mv(weight, row)).view(shape);
}

torch::Tensor dropout_noise_diagonal(int64_t batch, int64_t heads, int64_t frames, double p) {
  const dropout_detail::Keep keep = dropout_detail::keep_rule(p);
  torch::Tensor noise = torch::empty({batch, heads, frames});
  float* out = noise.data_ptr<float>();
  const int64_t rows = batch * heads;
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t t = 0; t < frames; ++t)  // element (r, t, t) of the [rows, T, T] noise
      out[r * frames + t] = keep.at(static_cast<uint64_t>((r * frames + t) * frames + t));
  return noise;
}

namespace functional_detail {

namespace F = torch::nn::functional;

// Index of padded position j (−pad ≤ j < T + pad) for a sequence of valid length L: reflection at
// 0 and L − 1, continued periodically.
int64_t reflect_index(int64_t j, int64_t length) {
  if (length == 1) return 0;
  const int64_t period = 2 * (length - 1);
  int64_t m = j % period;
  if (m < 0) m += period;
  return m <= length - 1 ? m : period - m;
}

}  // namespace functional_detail

std::vector<int64_t> host_lengths(const torch::Tensor& lengths, int64_t batch, int64_t max_length) {
  TORCH_CHECK(lengths.dim() == 1 && lengths.size(0) == batch, "lengths must be [B] = [", batch, "], got ",
              lengths.sizes());
  TORCH_CHECK(!lengths.is_floating_point() && lengths.scalar_type() != torch::kBool,
              "lengths must be integral, got ", lengths.scalar_type());
  torch::Tensor l = lengths.to(torch::kCPU, torch::kLong).contiguous();
  std::vector<int64_t> out(l.data_ptr<int64_t>(), l.data_ptr<int64_t>() + batch);
  for (int64_t b = 0; b < batch; ++b)
    TORCH_CHECK(out[b] >= 1 && out[b] <= max_length, "lengths[", b, "] = ", out[b], " is outside 1..",
                max_length);
  return out;
}

torch::Tensor reflect_pad_channels_first(const torch::Tensor& xt, const torch::Tensor& lengths, int64_t pad) {
  const int64_t batch = xt.size(0), time = xt.size(2);
  const std::vector<int64_t> len = host_lengths(lengths, batch, time);
  if (pad == 0) return xt;
  bool full = time > pad;
  for (int64_t l : len) full = full && l == time;
  if (full)
    return functional_detail::F::pad(xt,
                                     functional_detail::F::PadFuncOptions({pad, pad}).mode(torch::kReflect));
  torch::Tensor index = torch::empty({batch, time + 2 * pad}, torch::kLong);
  auto acc = index.accessor<int64_t, 2>();
  for (int64_t b = 0; b < batch; ++b)
    for (int64_t j = 0; j < time + 2 * pad; ++j)
      acc[b][j] = functional_detail::reflect_index(j - pad, len[b]);
  index = index.to(xt.device()).unsqueeze(1).expand({batch, xt.size(1), time + 2 * pad});
  return xt.gather(2, index);
}

torch::Tensor sinusoidal_positions(int64_t length, int64_t channels, torch::Device device) {
  TORCH_CHECK(length >= 0 && channels >= 2 && channels % 2 == 0,
              "sinusoidal_positions needs length >= 0 and an even channel count >= 2, got ", length, ", ",
              channels);
  const auto opts = torch::TensorOptions().dtype(torch::kFloat).device(device);
  torch::Tensor position = torch::arange(0, length, opts).unsqueeze(1);  // [L, 1]
  torch::Tensor freq = torch::exp(torch::arange(0, channels, 2, opts) * (-std::log(10000.0) / channels));
  torch::Tensor angle = position * freq;  // [L, C/2]
  // interleave: even channels sin, odd channels cos
  return torch::stack({torch::sin(angle), torch::cos(angle)}, 2).reshape({length, channels});
}

torch::Tensor reflect_pad_time(const torch::Tensor& x, const torch::Tensor& lengths, int64_t pad) {
  TORCH_CHECK(x.dim() == 3, "reflect_pad_time expects x [B, T, C], got ", x.sizes());
  TORCH_CHECK(pad >= 0, "pad must be >= 0, got ", pad);
  return reflect_pad_channels_first(x.transpose(1, 2), lengths, pad).transpose(1, 2);
}

torch::Tensor periodic_positions(int64_t length, int64_t channels, int64_t period, torch::Device device) {
  TORCH_CHECK(period >= 1, "period must be >= 1, got ", period);
  TORCH_CHECK(length >= 0, "length must be >= 0, got ", length);
  torch::Tensor table =
      sinusoidal_positions(std::min(period, std::max<int64_t>(length, 1)), channels, device);
  torch::Tensor index =
      torch::arange(length, torch::TensorOptions().dtype(torch::kLong).device(device)) % period;
  return table.index_select(0, index);
}

torch::Tensor replicate_pad_channels_first(const torch::Tensor& x, const torch::Tensor& lengths,
                                           int64_t pad) {
  TORCH_CHECK(x.dim() == 3, "replicate padding expects x [B, C, T], got ", x.sizes());
  TORCH_CHECK(pad >= 0, "pad must be >= 0, got ", pad);
  const int64_t batch = x.size(0), time = x.size(2);
  if (pad == 0) return x;
  const auto lopt = torch::TensorOptions().dtype(torch::kLong).device(x.device());
  torch::Tensor j = torch::arange(-pad, time + pad, lopt).unsqueeze(0).expand({batch, time + 2 * pad});
  torch::Tensor last =
      lengths.defined() ? (lengths.to(lopt) - 1).unsqueeze(1) : torch::full({batch, 1}, time - 1, lopt);
  torch::Tensor index = torch::minimum(torch::clamp_min(j, 0), last);
  return x.gather(2, index.unsqueeze(1).expand({batch, x.size(1), time + 2 * pad}));
}

std::vector<double> alibi_slopes(int64_t heads) {
  TORCH_CHECK(heads >= 1, "heads must be >= 1, got ", heads);
  auto power_of_two = [](int64_t n) {
    std::vector<double> s;
    const double start = std::pow(2.0, -std::pow(2.0, -(std::log2(static_cast<double>(n)) - 3)));
    for (int64_t i = 0; i < n; ++i) s.push_back(start * std::pow(start, static_cast<double>(i)));
    return s;
  };
  const double l2 = std::log2(static_cast<double>(heads));
  if (std::floor(l2) == l2) return power_of_two(heads);
  const int64_t closest = int64_t{1} << static_cast<int64_t>(std::floor(l2));
  std::vector<double> s = power_of_two(closest);
  const std::vector<double> extra = power_of_two(2 * closest);
  for (int64_t i = 0; i < heads - closest; ++i) s.push_back(extra[static_cast<size_t>(2 * i)]);
  return s;
}

torch::Tensor biased_causal_mask(int64_t heads, int64_t length, int64_t period, torch::Device device) {
  TORCH_CHECK(period >= 1, "period must be >= 1, got ", period);
  const auto fopt = torch::TensorOptions().dtype(torch::kFloat).device(device);
  const std::vector<double> slopes = alibi_slopes(heads);
  torch::Tensor slope = torch::tensor(slopes, torch::kDouble).to(fopt).view({heads, 1, 1});
  torch::Tensor i = torch::arange(length, torch::TensorOptions().dtype(torch::kLong).device(device));
  torch::Tensor diff = i.unsqueeze(1) - i.unsqueeze(0);  // i − j
  torch::Tensor steps = torch::div(diff.clamp_min(0), period, "floor").to(torch::kFloat);
  torch::Tensor bias = -slope * steps.unsqueeze(0);
  return bias.masked_fill((diff < 0).unsqueeze(0), -std::numeric_limits<float>::infinity());
}

StepMasks step_masks(const torch::Tensor& slopes, int64_t t, int64_t frames, int64_t period, int64_t band) {
  TORCH_CHECK(band >= 0, "alignment band must be >= 0, got ", band);
  const auto lopt = torch::TensorOptions().dtype(torch::kLong).device(slopes.device());
  const torch::Tensor steps = torch::div(t - torch::arange(t + 1, lopt), period, "floor").to(torch::kFloat);
  StepMasks m;
  m.self_bias = -slopes.view({slopes.size(0), 1, 1}) * steps.view({1, 1, t + 1});
  m.blocked = ((torch::arange(frames, lopt) - t).abs() > band).view({1, frames});
  return m;
}

torch::Tensor alignment_mask(int64_t frames, int64_t memory, torch::Device device, int64_t band) {
  TORCH_CHECK(band >= 0, "alignment band must be >= 0, got ", band);
  TORCH_CHECK(frames >= 1 && memory >= frames && memory % frames == 0,
              "alignment mask needs a memory length (", memory,
              ") that is a positive multiple of the frame count (", frames, ")");
  const int64_t k = memory / frames;
  const auto lopt = torch::TensorOptions().dtype(torch::kLong).device(device);
  torch::Tensor i = torch::arange(frames, lopt).unsqueeze(1);
  torch::Tensor j = torch::arange(memory, lopt).unsqueeze(0);
  return (torch::div(j, k, "floor") - i).abs() > band;
}

torch::Tensor lengths_to_mask(const torch::Tensor& lengths, int64_t max_length) {
  torch::Tensor t =
      torch::arange(max_length, torch::TensorOptions().dtype(torch::kLong).device(lengths.device()));
  return t.unsqueeze(0) < lengths.to(torch::kLong).unsqueeze(1);
}

torch::Tensor gelu_tanh(const torch::Tensor& x) {
  return torch::gelu(x, "tanh");  // one fused kernel (the composite formula is 9 passes)
}

torch::Tensor masked_instance_norm(const torch::Tensor& x, const torch::Tensor& mask, double eps) {
  TORCH_CHECK(x.dim() == 3, "instance norm expects x [B, C, T], got ", x.sizes());
  if (!mask.defined()) {
    torch::Tensor mean = x.mean(2, true);
    torch::Tensor var = (x - mean).pow(2).mean(2, true);
    return (x - mean) / torch::sqrt(var + eps);
  }
  TORCH_CHECK(mask.dim() == 2 && mask.size(0) == x.size(0) && mask.size(1) == x.size(2),
              "mask must be [B, T] = [", x.size(0), ", ", x.size(2), "], got ", mask.sizes());
  torch::Tensor m = mask.to(x.dtype()).unsqueeze(1);  // [B, 1, T]
  torch::Tensor count = m.sum(2, true).clamp_min(1.0);
  torch::Tensor mean = (x * m).sum(2, true) / count;
  torch::Tensor var = ((x - mean).pow(2) * m).sum(2, true) / count;
  return (x - mean) / torch::sqrt(var + eps) * m;
}

torch::Tensor masked_mean_time(const torch::Tensor& x, const torch::Tensor& mask) {
  TORCH_CHECK(x.dim() == 3, "masked_mean_time expects x [B, T, C], got ", x.sizes());
  if (!mask.defined()) return x.mean(1);
  torch::Tensor m = mask.to(x.dtype()).unsqueeze(2);
  return (x * m).sum(1) / m.sum(1).clamp_min(1.0);
}

void debug_check_finite(const torch::Tensor& x, const char* what) {
#ifndef NDEBUG
  if (!x.defined() || !x.is_floating_point()) return;
  torch::Tensor flat = x.detach().reshape({-1});
  torch::Tensor bad = (~torch::isfinite(flat)).nonzero();
  if (bad.size(0) == 0) return;
  int64_t index = bad[0][0].item<int64_t>();
  const double value = flat[index].item<double>();
  std::string where;
  for (int64_t d = x.dim() - 1; d >= 0; --d) {
    where = std::to_string(index % x.size(d)) + (where.empty() ? "" : ", ") + where;
    index /= x.size(d);
  }
  TORCH_CHECK(false, what, " holds a non-finite value (", value, ") at [", where, "] of shape ", x.sizes());
#else
  (void)x;
  (void)what;
#endif
}

void check_motion_frames(const char* who, int64_t frames, int64_t max_frames) {
  TORCH_CHECK(frames >= 1 && frames <= max_frames, who, ": ", frames, " frames is outside 1..", max_frames,
              " (max_frames)");
}

void check_subject_ids(const char* who, const torch::Tensor& subject, int64_t subjects) {
  TORCH_CHECK(subject.dim() == 1, who, ": subject must be [B], got ", subject.sizes());
  TORCH_CHECK(subject.numel() == 0 ||
                  (subject.min().item<int64_t>() >= 0 && subject.max().item<int64_t>() < subjects),
              who, ": subject ids must lie in 0..", subjects - 1);
}

}  // namespace phonemenet
