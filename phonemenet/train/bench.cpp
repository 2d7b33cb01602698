// Cost models and measurements for `phonemenet bench` and `model summary` (train/bench.h).
#include "phonemenet/train/bench.h"

#include <ATen/Parallel.h>
#include <c10/core/InferenceMode.h>
#include <torch/csrc/autograd/profiler_legacy.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>

namespace phonemenet {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

Timing time_it(const std::function<void()>& fn, int64_t repeats, int64_t warmup) {
  for (int64_t i = 0; i < warmup; ++i) fn();
  Timing t;
  for (int64_t i = 0; i < std::max<int64_t>(1, repeats); ++i) {
    const double t0 = now_s();
    fn();
    t.all.push_back(now_s() - t0);
  }
  std::vector<double> s = t.all;
  std::sort(s.begin(), s.end());
  t.min = s.front();
  t.median = s[s.size() / 2];
  return t;
}

nlohmann::json timing_json(const Timing& t) {
  return {{"min_s", t.min}, {"median_s", t.median}, {"all_s", t.all}};
}

// One run of `fn` under LibTorch's (legacy, CPU) autograd profiler: the `top` ops by self time
// (time inside the op minus the ops it called), with calls and inclusive time, as JSON; printed as
// a table on stderr. Backward ops appear as "autograd::engine::evaluate_function: XBackward0".
nlohmann::json profile_ops(const std::function<void()>& fn, int64_t top, const std::string& what,
                           bool shapes) {
  namespace prof = torch::autograd::profiler;
  struct Agg {
    int64_t calls = 0;
    double self_us = 0, total_us = 0;
  };
  std::map<std::string, Agg> agg;
  double wall_us = 0;
  {
    const double t0 = now_s();
    prof::TLSLegacyProfilerGuard guard(
        torch::profiler::impl::ProfilerConfig(torch::profiler::impl::ProfilerState::CPU, shapes),
        [&agg, shapes](const prof::thread_event_lists& lists) {
          for (const auto& events : lists) {
            struct Open {
              const prof::LegacyEvent* push;
              double child_us;
            };
            std::vector<Open> stack;
            for (const prof::LegacyEvent& e : events) {
              if (e.kind() == prof::EventKind::PushRange) {
                stack.push_back({&e, 0.0});
              } else if (e.kind() == prof::EventKind::PopRange && !stack.empty()) {
                const Open o = stack.back();
                stack.pop_back();
                const double us = o.push->cpuElapsedUs(e);
                std::string key = o.push->name();
                if (shapes) {
                  key += " ";
                  for (const auto& shape : o.push->shapes()) {
                    key += "[";
                    for (size_t i = 0; i < shape.size(); ++i)
                      key += (i ? "," : "") + std::to_string(shape[i]);
                    key += "]";
                  }
                }
                Agg& a = agg[key];
                a.calls += 1;
                a.total_us += us;
                a.self_us += us - o.child_us;
                if (!stack.empty()) stack.back().child_us += us;
              }
            }
          }
        });
    fn();
    wall_us = (now_s() - t0) * 1e6;
  }
  std::vector<std::pair<std::string, Agg>> rows(agg.begin(), agg.end());
  std::sort(rows.begin(), rows.end(),
            [](const auto& x, const auto& y) { return x.second.self_us > y.second.self_us; });
  if (static_cast<int64_t>(rows.size()) > top) rows.resize(static_cast<size_t>(top));
  nlohmann::json ops = nlohmann::json::array();
  std::fprintf(stderr, "  profile of one %s (%.3f s with the profiler on), top %zu ops by self time:\n",
               what.c_str(), wall_us * 1e-6, rows.size());
  std::fprintf(stderr, "  %8s %8s %10s %10s  %s\n", "self %", "calls", "self ms", "total ms", "op");
  for (const auto& [name, a] : rows) {
    ops.push_back({{"op", name},
                   {"calls", a.calls},
                   {"self_ms", a.self_us * 1e-3},
                   {"total_ms", a.total_us * 1e-3},
                   {"self_pct", 100.0 * a.self_us / wall_us}});
    std::fprintf(stderr, "  %7.1f%% %8lld %10.2f %10.2f  %s\n", 100.0 * a.self_us / wall_us,
                 static_cast<long long>(a.calls), a.self_us * 1e-3, a.total_us * 1e-3, name.c_str());
  }
  return {{"wall_s", wall_us * 1e-6},
          {"ops", ops},
          {"how", "LibTorch legacy autograd profiler (CPU), one run; self = inclusive minus child ops"}};
}

// GEMM: sgemm 1536³ (the rate big model GEMMs reach); bandwidth: GEMV over a 256 MB matrix (what a
// sequential decoding step does with its weights).
Ceiling measure_ceiling() {
  c10::InferenceMode guard;
  torch::manual_seed(0);
  const int64_t n = 1536;
  torch::Tensor a = torch::randn({n, n}), b = torch::randn({n, n}), c = torch::empty({n, n});
  Timing g = time_it([&] { torch::mm_out(c, a, b); }, 5, 1);
  torch::Tensor w = torch::randn({8192, 8192}), x = torch::randn({8192}), y = torch::empty({8192});
  Timing m = time_it([&] { torch::mv_out(y, w, x); }, 5, 1);
  Ceiling out;
  out.gemm_gflops = 2.0 * n * n * n / g.min * 1e-9;
  out.gemv_gbs = static_cast<double>(w.numel()) * 4.0 / m.min * 1e-9;
  return out;
}

nlohmann::json ceiling_json(const Ceiling& c) {
  return {{"threads", at::get_num_threads()},
          {"gemm_gflops", c.gemm_gflops},
          {"gemv_bandwidth_gbs", c.gemv_gbs},
          {"how", "min of 5: sgemm 1536x1536x1536; sgemv over a 8192x8192 float matrix (256 MB)"}};
}

// ---- model FLOP / byte counts (multiply-add = 2) ----
// VQ decoder trunk over n frames (conv k5, linear, L pre-LN blocks; no output head).
double trunk_flops(const VqVaeOptions& o, double n) {
  const double h = o.hidden(), m = o.mlp(), w = o.face_quan_num() * o.resolved_code_dim();
  double f = 2 * n * h * h * 5 + 2 * n * h * h;
  if (o.has_code_projection()) f += 2 * n * w * h;
  f += o.layers() * (2 * n * h * 3 * h + 4 * n * n * h + 2 * n * h * h + 4 * n * h * m);
  return f;
}

// Aligner teacher-forced over n frames with the cross-attention precomputed (self-attention, FFN, head).
double aligner_diag_flops(const AlignerOptions& o, double n) {
  const double d = o.d_model();
  return o.layers() * (2 * n * d * 3 * d + 4 * n * n * d + 2 * n * d * d + 4 * n * d * o.ffn()) +
         2 * n * d * o.output_dim();
}

// Weights one exact decoding step reads: per layer self-attention in/out, FFN, norms; the head; the
// fused input embedding [d, hidden].
double aligner_step_bytes(PhonemeNetImpl& net) {
  double params = 0;
  for (const auto& p : net.aligner->named_parameters()) {
    const std::string& k = p.key();
    if (k.find("multihead_attn") != std::string::npos || k.rfind("memory_map", 0) == 0 ||
        k.rfind("vertice_map", 0) == 0)
      continue;
    params += static_cast<double>(p.value().numel());
  }
  if (net.vqvae) params += static_cast<double>(net.aligner->options.d_model() * net.options.vqvae.hidden());
  return 4.0 * params;
}

// Forward FLOPs (multiply-add = 2) of each family for T frames and S phones.
double vqvae_half_flops(const VqVaeOptions& o, double t) {
  const double h = o.hidden(), v3 = 3.0 * o.vertices(), m = o.mlp(),
               w = o.face_quan_num() * o.resolved_code_dim();
  double f = 2 * t * v3 * h + 2 * t * h * h * 5 + 2 * t * h * h;
  f += o.layers() * (2 * t * h * 3 * h + 4 * t * t * h + 2 * t * h * h + 4 * t * h * m);
  if (o.has_code_projection()) f += 2 * t * h * w;
  return f;
}
double quantizer_flops(const VqVaeOptions& o, double t) {
  return 2 * t * o.face_quan_num() * o.n_embed() * o.resolved_code_dim();
}
double aligner_flops(const AlignerOptions& o, double t) {
  const double d = o.d_model();
  double f = 2 * t * o.motion_dim() * d + 2 * t * o.memory_dim() * d + 2 * t * d * o.output_dim();
  f += o.layers() * (2 * t * d * 3 * d + 4 * t * t * d + 2 * t * d * d +  // self-attention
                     2 * t * d * 3 * d + 4 * t * t * d + 2 * t * d * d +  // cross-attention
                     4 * t * d * o.ffn());
  return f;
}
double text_flops(const TextEncoderOptions& o, double s) {
  const double c = o.d_model();
  return o.layers() * (2 * s * c * 3 * c + 4 * s * s * c + 2 * s * c * c +
                       2 * s * c * o.ffn_dim() * (o.ffn_kernels()[0] + o.ffn_kernels()[1]));
}
double modulation_flops(const ModulationOptions& o, double t) {
  const double c = o.channels(), n = std::ceil(t / o.chunk());
  double f = 0;
  if (o.global()) f += 4 * c * o.mlp_hidden() + 8 * o.latent_dim() * o.mlp_hidden() + 4 * t * c;
  if (o.local())
    f += 2 * o.local_layers() * (8 * n * c * c + 4 * n * n * c + 4 * n * c * o.local_ffn()) + 4 * n * c * c +
         4 * t * c;
  return f;
}

StepGflop step_gflop(const PhonemeNetOptions& o, bool text_encoder_frozen, double t) {
  const double s = std::max(1.0, std::round(t / 3));  // ~3 frames per phone at 30 fps
  // Stage 1: forward + backward (≈ 2 × forward) of the whole VQ-VAE.
  const double stage1 =
      3 * (vqvae_half_flops(o.vqvae, t) + quantizer_flops(o.vqvae, t) + vqvae_half_flops(o.vqvae, t));
  // Stage 2: trainable parts ×3; frozen VQ decoder + quantizer ×2 (gradient to its input);
  // GT encoding forward only; a frozen text encoder forward only.
  const double text = text_flops(o.text_encoder, s) * (text_encoder_frozen ? 1 : 3);
  const double modulation = o.mode() == SubjectMode::kMulti ? 3 * modulation_flops(o.modulation, t) : 0;
  const double vq_stage2 = o.use_vq_prior()
                               ? 2 * (vqvae_half_flops(o.vqvae, t) + quantizer_flops(o.vqvae, t)) +
                                     vqvae_half_flops(o.vqvae, t) + quantizer_flops(o.vqvae, t)
                               : 0;
  const double stage2 = text + modulation + 3 * aligner_flops(o.aligner, t) + vq_stage2;
  return {stage1 * 1e-9, stage2 * 1e-9};
}

}  // namespace phonemenet
