#include "phonemenet/modules/duration_adapter.h"

#include <string>

#include "phonemenet/core/enum_names.h"

namespace phonemenet {

namespace duration_adapter_detail {

// Integral tensor → host int64 vector (dtype checked, any device).
std::vector<int64_t> host_integers(const torch::Tensor& t, const char* what) {
  TORCH_CHECK(!t.is_floating_point() && !t.is_complex() && t.scalar_type() != torch::kBool, what,
              " must be an integral tensor, got ", t.scalar_type());
  torch::Tensor c = t.to(torch::kCPU, torch::kLong).contiguous();
  return std::vector<int64_t>(c.data_ptr<int64_t>(), c.data_ptr<int64_t>() + c.numel());
}

// Frame weights of one plan as flat index/weight arrays, appended at `base` phone offset.
void append_plan(const AdapterPlan& plan, int64_t base, std::vector<int64_t>& first,
                 std::vector<int64_t>& second, std::vector<double>& w_first, std::vector<double>& w_second) {
  for (size_t t = 0; t < plan.first.size(); ++t) {
    first.push_back(base + plan.first[t]);
    second.push_back(base + plan.second[t]);
    w_first.push_back(1.0 - plan.alpha[t]);
    w_second.push_back(plan.alpha[t]);
  }
}

// Σ_k w_first[k]·table[first[k]] + w_second[k]·table[second[k]] → [K, C].
torch::Tensor blend(const torch::Tensor& table, const std::vector<int64_t>& first,
                    const std::vector<int64_t>& second, const std::vector<double>& w_first,
                    const std::vector<double>& w_second) {
  const auto n = static_cast<int64_t>(first.size());
  const auto dev = table.device();
  // torch::tensor copies: autograd keeps the index and weights for backward, after the vectors are gone.
  auto longs = [&](const std::vector<int64_t>& v) { return torch::tensor(v, torch::kLong).to(dev); };
  auto weights = [&](const std::vector<double>& v) {
    return torch::tensor(v, torch::kDouble).view({n, 1}).to(dev, table.scalar_type());
  };
  if (n == 0) return table.new_zeros({0, table.size(1)});
  return table.index_select(0, longs(first)) * weights(w_first) +
         table.index_select(0, longs(second)) * weights(w_second);
}

}  // namespace duration_adapter_detail

constexpr NamedValue<AdapterMode> kAdapterModes[] = {{AdapterMode::kInterpolate, "interpolate"},
                                                     {AdapterMode::kInterpolateCenter, "interpolate_center"},
                                                     {AdapterMode::kRepeat, "repeat"}};

std::string adapter_mode_name(AdapterMode mode) {
  return enum_name(kAdapterModes, mode);
}

AdapterMode parse_adapter_mode(const std::string& name) {
  if (auto m = find_enum(kAdapterModes, name)) return *m;
  TORCH_CHECK(false, "unknown adapter mode '", name, "' (expected ", enum_choices(kAdapterModes), ")");
}

AdapterPlan plan_adapter(const std::vector<int64_t>& durations, AdapterMode mode) {
  struct Window {
    int64_t phone, start, length;
  };
  std::vector<Window> windows;  // non-empty windows in order
  int64_t total = 0;
  for (size_t s = 0; s < durations.size(); ++s) {
    TORCH_CHECK(durations[s] >= 0, "durations[", s, "] = ", durations[s], " is negative");
    if (durations[s] > 0) windows.push_back({static_cast<int64_t>(s), total, durations[s]});
    total += durations[s];
  }
  AdapterPlan plan;
  plan.first.reserve(total);
  plan.second.reserve(total);
  plan.alpha.reserve(total);
  auto emit = [&](int64_t a, int64_t b, double alpha) {
    plan.first.push_back(a);
    plan.second.push_back(b);
    plan.alpha.push_back(alpha);
  };
  const size_t n = windows.size();
  if (mode == AdapterMode::kRepeat) {
    for (const Window& w : windows)
      for (int64_t o = 0; o < w.length; ++o) emit(w.phone, w.phone, 0.0);
  } else if (mode == AdapterMode::kInterpolate) {
    for (size_t k = 0; k < n; ++k) {
      const Window& w = windows[k];
      for (int64_t o = 0; o < w.length; ++o) {
        if (k + 1 == n)
          emit(w.phone, w.phone, 0.0);  // the last window holds
        else
          emit(w.phone, windows[k + 1].phone, static_cast<double>(o) / static_cast<double>(w.length));
      }
    }
  } else {
    std::vector<double> centre(n);
    for (size_t k = 0; k < n; ++k)
      centre[k] = static_cast<double>(windows[k].start) + 0.5 * static_cast<double>(windows[k].length - 1);
    size_t k = 0;  // centre[k] <= t < centre[k + 1]
    for (int64_t t = 0; t < total; ++t) {
      const auto tt = static_cast<double>(t);
      while (k + 1 < n && centre[k + 1] <= tt) ++k;
      if (tt <= centre[0]) {
        emit(windows[0].phone, windows[0].phone, 0.0);
      } else if (k + 1 == n) {
        emit(windows[k].phone, windows[k].phone, 0.0);
      } else {
        emit(windows[k].phone, windows[k + 1].phone, (tt - centre[k]) / (centre[k + 1] - centre[k]));
      }
    }
  }
  return plan;
}

DurationAdapterImpl::DurationAdapterImpl(DurationAdapterOptions o) : options(o) {}

torch::Tensor DurationAdapterImpl::forward_single(const torch::Tensor& phones,
                                                  const torch::Tensor& durations) {
  TORCH_CHECK(phones.dim() == 2 && phones.is_floating_point(), "phones must be floating [S, C], got ",
              phones.scalar_type(), " ", phones.sizes());
  TORCH_CHECK(durations.dim() == 1 && durations.size(0) == phones.size(0), "durations must be [S] = [",
              phones.size(0), "], got ", durations.sizes());
  const AdapterPlan plan =
      plan_adapter(duration_adapter_detail::host_integers(durations, "durations"), options.mode());
  std::vector<int64_t> first, second;
  std::vector<double> w1, w2;
  duration_adapter_detail::append_plan(plan, 0, first, second, w1, w2);
  return duration_adapter_detail::blend(phones, first, second, w1, w2);
}

torch::Tensor DurationAdapterImpl::forward_single_checked(const torch::Tensor& phones,
                                                          const torch::Tensor& durations,
                                                          int64_t total_frames) {
  torch::Tensor out = forward_single(phones, durations);
  TORCH_CHECK(out.size(0) == total_frames, "durations sum to ", out.size(0), " frames but ", total_frames,
              " frames were expected");
  return out;
}

AdaptedFrames DurationAdapterImpl::forward(const torch::Tensor& phones, const torch::Tensor& phone_lengths,
                                           const torch::Tensor& durations,
                                           const torch::Tensor& total_frames) {
  TORCH_CHECK(phones.dim() == 3 && phones.is_floating_point(), "phones must be floating [B, S, C], got ",
              phones.scalar_type(), " ", phones.sizes());
  const int64_t batch = phones.size(0), len = phones.size(1), channels = phones.size(2);
  TORCH_CHECK(phone_lengths.dim() == 1 && phone_lengths.size(0) == batch, "phone_lengths must be [B] = [",
              batch, "], got ", phone_lengths.sizes());
  TORCH_CHECK(durations.dim() == 2 && durations.size(0) == batch && durations.size(1) == len,
              "durations must be [B, S] = [", batch, ", ", len, "], got ", durations.sizes());
  const std::vector<int64_t> n = duration_adapter_detail::host_integers(phone_lengths, "phone_lengths");
  const std::vector<int64_t> d = duration_adapter_detail::host_integers(durations, "durations");
  std::vector<int64_t> expected;
  if (total_frames.defined()) {
    TORCH_CHECK(total_frames.dim() == 1 && total_frames.size(0) == batch, "total_frames must be [B] = [",
                batch, "], got ", total_frames.sizes());
    expected = duration_adapter_detail::host_integers(total_frames, "total_frames");
  }
  std::vector<AdapterPlan> plans;
  int64_t t_max = 0;
  std::vector<int64_t> t_len(batch);
  for (int64_t b = 0; b < batch; ++b) {
    TORCH_CHECK(n[b] >= 0 && n[b] <= len, "phone_lengths[", b, "] = ", n[b], " is outside 0..", len);
    for (int64_t s = n[b]; s < len; ++s)
      TORCH_CHECK(d[b * len + s] == 0, "durations[", b, ", ", s, "] = ", d[b * len + s],
                  " lies beyond phone_lengths[", b, "] = ", n[b], " and must be 0");
    for (int64_t s = 0; s < n[b]; ++s)
      TORCH_CHECK(d[b * len + s] >= 0, "durations[", b, ", ", s, "] = ", d[b * len + s], " is negative");
    plans.push_back(
        plan_adapter(std::vector<int64_t>(d.begin() + b * len, d.begin() + b * len + n[b]), options.mode()));
    t_len[b] = static_cast<int64_t>(plans.back().first.size());
    if (!expected.empty())
      TORCH_CHECK(t_len[b] == expected[b], "item ", b, ": durations sum to ", t_len[b],
                  " frames but total_frames[", b, "] = ", expected[b]);
    t_max = std::max(t_max, t_len[b]);
  }
  std::vector<int64_t> first, second;
  std::vector<double> w1, w2;
  for (int64_t b = 0; b < batch; ++b) {
    duration_adapter_detail::append_plan(plans[b], b * len, first, second, w1, w2);
    for (int64_t t = t_len[b]; t < t_max; ++t) {  // padding frames: weight 0
      first.push_back(0);
      second.push_back(0);
      w1.push_back(0.0);
      w2.push_back(0.0);
    }
  }
  AdaptedFrames out;
  torch::Tensor table = phones.reshape({batch * len, channels});
  if (batch * len == 0) table = phones.new_zeros({1, channels});
  out.frames = duration_adapter_detail::blend(table, first, second, w1, w2).view({batch, t_max, channels});
  out.frame_lengths = torch::tensor(t_len, torch::kLong);
  out.mask =
      (torch::arange(t_max, torch::kLong).unsqueeze(0) < out.frame_lengths.unsqueeze(1)).to(phones.device());
  out.frame_lengths = out.frame_lengths.to(phones.device());
  return out;
}

void DurationAdapterImpl::pretty_print(std::ostream& s) const {
  s << "phonemenet::DurationAdapter(mode=" << adapter_mode_name(options.mode()) << ")";
}

}  // namespace phonemenet
