// Cost models and measurements for `phonemenet bench` and `model summary` (bench/bench.h).
#include "phonemenet/bench/bench.h"

#include <ATen/Parallel.h>
#include <c10/core/InferenceMode.h>
#include <spdlog/spdlog.h>
#include <torch/csrc/autograd/profiler_legacy.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>

#include "phonemenet/config/experiment.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/train/optimizer.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/train/stages.h"

namespace phonemenet::bench {

namespace bench_detail {

/// Seconds on a steady clock.
double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace bench_detail

Timing time_it(const std::function<void()>& fn, int64_t repeats, int64_t warmup) {
  for (int64_t i = 0; i < warmup; ++i) fn();
  Timing t;
  for (int64_t i = 0; i < std::max<int64_t>(1, repeats); ++i) {
    const double t0 = bench_detail::now_s();
    fn();
    t.all.push_back(bench_detail::now_s() - t0);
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
    const double t0 = bench_detail::now_s();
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
    wall_us = (bench_detail::now_s() - t0) * 1e6;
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

namespace bench_detail {

// ---- the model ----
struct Model {
  PhonemeNet net{nullptr};
  int64_t vocab = 40;
};

void init_for_bench(PhonemeNet& net) {
  torch::NoGradGuard g;
  // The head is zero-initialised (training starts there); give it the scale a trained one has so
  // codes vary and the fed-back motion matters. Codebook at the aligner output's scale.
  const double d = static_cast<double>(net->aligner->options.d_model());
  net->aligner->feat_map->weight.normal_(0.0, 1.0 / std::sqrt(d));
  if (net->vqvae) net->vqvae->quantize_->embedding->weight.normal_(0.0, 1.0);
}

Model build_model(const BenchOptions& a, ExperimentConfig* cfg_out) {
  Model m;
  if (!a.run.empty()) {
    LoadedRun run = load_run(a.run);
    m.net = run.model;
    m.vocab = m.net->options.text_encoder.vocab_size();
    if (cfg_out) *cfg_out = run.config;
    return m;
  }
  if (a.config.empty()) throw ConfigError("bench: give --config CFG or --run DIR");
  ExperimentConfig cfg = load_experiment(a.config, a.overrides);
  const int64_t vertices =
      cfg.model.vqvae.options.vertices() > 0 ? cfg.model.vqvae.options.vertices() : a.vertices;
  torch::manual_seed(static_cast<uint64_t>(a.seed));
  m.net = PhonemeNet(phonemenet_options(cfg.model, vertices, 8));
  init_for_bench(m.net);
  m.vocab = m.net->options.text_encoder.vocab_size();
  if (cfg_out) *cfg_out = cfg;
  return m;
}

// A clip of `frames` frames: ~3 frames per phone.
struct Clip {
  torch::Tensor ids, phone_lengths, durations, subject;
};
Clip make_clip(int64_t frames, int64_t vocab, uint64_t seed) {
  torch::manual_seed(seed + 1);
  const int64_t s = std::max<int64_t>(1, frames / 3);
  Clip c;
  c.ids = torch::randint(1, std::max<int64_t>(2, vocab - 1), {1, s}, torch::kLong);
  c.durations = torch::full({1, s}, 3, torch::kLong);
  c.durations[0][s - 1] = frames - 3 * (s - 1);
  c.phone_lengths = torch::full({1}, s, torch::kLong);
  c.subject = torch::zeros({1}, torch::kLong);
  return c;
}

// Deviation of `x` from `ref`, both deltas [.., T, V·3]: per-vertex L2 errors against the mean
// per-vertex motion magnitude of `ref` (MVE-style), in percent.
nlohmann::json deviation(const torch::Tensor& x, const torch::Tensor& ref) {
  const int64_t v3 = ref.size(-1);
  torch::Tensor r = ref.reshape({-1, v3 / 3, 3}), e = (x - ref).reshape({-1, v3 / 3, 3});
  const double magnitude = r.norm(2, -1).mean().item<double>();
  torch::Tensor err = e.norm(2, -1);  // [frames, V]
  const double mean_err = err.mean().item<double>();
  const double max_err = std::get<0>(err.max(1)).mean().item<double>();
  return {{"mean_motion_magnitude", magnitude},
          {"mean_vertex_error", mean_err},
          {"mean_vertex_error_pct", 100.0 * mean_err / std::max(magnitude, 1e-12)},
          {"mean_max_vertex_error_pct", 100.0 * max_err / std::max(magnitude, 1e-12)}};
}

}  // namespace bench_detail

nlohmann::json bench_inference(const BenchOptions& a) {
  using namespace bench_detail;  // NOLINT: function scope
  // Every mode is checked before the (long) benchmark starts.
  for (const std::string& name : split(a.modes, ',')) (void)parse_generate_mode(trim(name));
  set_threads(a.threads);
  Model m = build_model(a, nullptr);
  PhonemeNet& net = m.net;
  net->eval();
  const Clip clip = make_clip(a.frames, m.vocab, a.seed);
  const Ceiling ceil = measure_ceiling();
  const PhonemeNetOptions& o = net->options;
  const double T = static_cast<double>(a.frames);
  nlohmann::json j;
  j["ceiling"] = ceiling_json(ceil);
  j["frames"] = a.frames;
  j["clip_seconds"] = T / 30.0;
  j["vertices"] = o.vqvae.vertices();
  j["samples"] = a.samples;
  j["weights"] = a.run.empty() ? "random (bench init: feat_map N(0, 1/d), codebook N(0, 1))" : a.run;
  c10::InferenceMode guard;
  // Floors. exact: every step streams the aligner's per-step weights once (memory-bound GEMV) and
  // re-runs the decoder trunk over its prefix (GEMM-bound); the final V·3 decode once.
  // K samples run as one batch: weights are read once for all of them, FLOP scale with K (a single-
  // subject model's samples are identical and computed once).
  const double k =
      o.mode() == SubjectMode::kMulti ? static_cast<double>(std::max<int64_t>(1, a.samples)) : 1.0;
  double trunk_total = 0;
  for (int64_t n = 1; n < a.frames; ++n) trunk_total += k * trunk_flops(o.vqvae, static_cast<double>(n));
  const double head = 2 * T * o.vqvae.hidden() * 3.0 * o.vqvae.vertices();
  const double final_decode = k * (trunk_flops(o.vqvae, T) + head);
  const double step_bytes = aligner_step_bytes(*net);
  const double exact_floor =
      T * step_bytes / (ceil.gemv_gbs * 1e9) + (trunk_total + final_decode) / (ceil.gemm_gflops * 1e9);
  const double start_flops =
      k * (o.aligner.layers() * 2 * T * (2.0 * o.aligner.d_model() * o.aligner.d_model()) +
           2 * T * o.aligner.memory_dim() * o.aligner.d_model());
  // fast: per chunk and sweep, the aligner over the chunk's frames (weights read once; memory- or
  // GEMM-bound, whichever is slower) and the trunk over the prefix up to the chunk's end.
  const int64_t width = a.chunk > 0 ? std::min(a.chunk, a.frames) : a.frames;
  double fast_flops = start_flops + final_decode, fast_floor = 0;
  for (int64_t c0 = 0; c0 < a.frames; c0 += width) {
    const double n = static_cast<double>(std::min(width, a.frames - c0)), end = static_cast<double>(c0) + n;
    const double flops = k * (aligner_diag_flops(o.aligner, n) + trunk_flops(o.vqvae, end) +
                              2 * n * o.aligner.d_model() * o.vqvae.hidden());
    fast_flops += a.sweeps * flops;
    fast_floor += a.sweeps * std::max(flops / (ceil.gemm_gflops * 1e9), step_bytes / (ceil.gemv_gbs * 1e9));
  }
  fast_floor += (start_flops + final_decode) / (ceil.gemm_gflops * 1e9);
  j["floor"] = {{"exact_aligner_bytes_per_step", step_bytes},
                {"exact_aligner_bytes_per_clip", T * step_bytes},
                {"exact_trunk_gflop_per_clip", trunk_total * 1e-9},
                {"final_decode_gflop", final_decode * 1e-9},
                {"exact_floor_s", exact_floor},
                {"fast_gflop_per_clip", fast_flops * 1e-9},
                {"fast_floor_s", fast_floor}};

  std::vector<std::string> modes = split(a.modes, ',');
  torch::Tensor exact_deltas;
  nlohmann::json results = nlohmann::json::object();
  // exact first: the others are compared to it.
  std::stable_sort(modes.begin(), modes.end(), [](const std::string& x, const std::string& y) {
    return (x == "exact") > (y == "exact");
  });
  for (const std::string& name : modes) {
    const GenerateMode mode = parse_generate_mode(trim(name));
    GenerateOptions g =
        GenerateOptions().mode(mode).samples(a.samples).fast_sweeps(a.sweeps).fast_chunk(a.chunk);
    torch::Tensor deltas;
    auto fn = [&] {
      torch::manual_seed(a.seed);
      deltas = net->generate(clip.ids, clip.phone_lengths, clip.durations, clip.subject, g).deltas;
    };
    const bool slow = mode == GenerateMode::kReference;
    spdlog::info("bench inference: {} ...", generate_mode_name(mode));
    Timing t = time_it(fn, slow ? a.reference_repeats : a.repeats, slow ? 0 : 1);
    nlohmann::json r = timing_json(t);
    if (a.profile > 0)
      r["profile"] = profile_ops(fn, a.profile, generate_mode_name(mode) + " clip", a.profile_shapes);
    r["seconds_per_clip_second"] = t.min / (T / 30.0);
    r["realtime_factor"] = (T / 30.0) / t.min;
    if (mode == GenerateMode::kExact) {
      exact_deltas = deltas;
      r["floor_s"] = exact_floor;
      r["ratio_to_floor"] = t.min / exact_floor;
      r["achieved_gemv_gbs"] = T * step_bytes / t.min * 1e-9;
    } else if (mode == GenerateMode::kFast) {
      r["sweeps"] = a.sweeps;
      r["chunk"] = a.chunk;
      r["floor_s"] = fast_floor;
      r["ratio_to_floor"] = t.min / fast_floor;
      r["achieved_gflops"] = fast_flops / t.min * 1e-9;
    }
    if (exact_deltas.defined() && mode != GenerateMode::kExact)
      r["deviation_from_exact"] = deviation(deltas, exact_deltas);
    if (mode == GenerateMode::kExact && a.samples > 1)
      r["note"] = "samples of a single-subject model are identical and computed once";
    results[generate_mode_name(mode)] = r;
    spdlog::info("  {}: {} s per {} s clip (min of {})", generate_mode_name(mode), t.min, T / 30.0,
                 t.all.size());
  }
  j["modes"] = results;
  return j;
}

// One optimizer step of a stage as the Trainer runs it: forward, backward, clip, Adam; and its phases
// (loss with stage 2's feed inside it, backward, optimizer; the feed alone).
/// No rig in a bench: every 25th vertex stands in for the lips of a lip weight (4 %, about the
/// procedural head's share); the term's cost depends on the count, not on which vertices.
std::vector<int64_t> bench_lips(int64_t vertices) {
  std::vector<int64_t> lips;
  for (int64_t v = 0; v < vertices; v += 25) lips.push_back(v);
  return lips;
}

nlohmann::json bench_train(const BenchOptions& a) {
  using namespace bench_detail;  // NOLINT: function scope
  set_threads(a.threads);
  ExperimentConfig cfg;
  Model m = build_model(a, &cfg);
  const Ceiling ceil = measure_ceiling();
  const PhonemeNetOptions& o = m.net->options;
  const int64_t T = a.frames;
  torch::manual_seed(a.seed);
  CorpusBatch b;
  const Clip clip = make_clip(T, m.vocab, a.seed);
  b.phone_ids = clip.ids;
  b.durations = clip.durations;
  b.phone_mask = torch::ones_like(clip.ids, torch::kBool);
  b.subject = clip.subject;
  b.frame_lengths = torch::full({1}, T, torch::kLong);
  b.frame_mask = torch::ones({1, T}, torch::kBool);
  b.motion = torch::randn({1, T, 3 * o.vqvae.vertices()}) * 0.01;
  const StepGflop gf = step_gflop(o, cfg.model.text_encoder.frozen, static_cast<double>(T));
  nlohmann::json j;
  j["ceiling"] = ceiling_json(ceil);
  j["frames"] = T;
  j["vertices"] = o.vqvae.vertices();
  // The feed of stage 2 alone (what `feedback` / `scheduled_sampling` cost before the forward):
  // set for the phonemenet stage, timed as one more phase.
  std::function<void()> feed_only;
  auto bench_stage = [&](TrainStage& stage, const StageTrainConfig& tc, double gflop) {
    stage.set_training(true);
    std::vector<torch::Tensor> params = stage.trainable_parameters();
    std::unique_ptr<torch::optim::Optimizer> opt = make_optimizer(tc, params, a.optimizer == "fused");
    // Per phase, the minimum over the timed steps: loss (the feed included), backward, optimizer.
    double phase_min[3] = {1e300, 1e300, 1e300};
    bool timing_phases = false;
    auto step = [&] {  // the Trainer's step (train/trainer.cpp), without data loading
      const double t0 = bench_detail::now_s();
      const std::vector<bool> had = clear_grads(params);
      LossTerms l = stage.loss(b);
      (void)l.total.item<double>();  // the Trainer's finite check
      const double t1 = bench_detail::now_s();
      l.total.backward();
      fill_missing_grads(params, had);
      const double t2 = bench_detail::now_s();
      clip_grad_norm(params, tc.clip);
      opt->step();
      const double t3 = bench_detail::now_s();
      if (timing_phases) {
        phase_min[0] = std::min(phase_min[0], t1 - t0);
        phase_min[1] = std::min(phase_min[1], t2 - t1);
        phase_min[2] = std::min(phase_min[2], t3 - t2);
      }
    };
    step();  // warm-up
    timing_phases = true;
    Timing t = time_it(step, a.repeats, 0);
    timing_phases = false;
    nlohmann::json r = timing_json(t);
    nlohmann::json phases = {
        {"loss_s", phase_min[0]}, {"backward_s", phase_min[1]}, {"optimizer_s", phase_min[2]}};
    if (feed_only) {
      const double feed = time_it(feed_only, a.repeats, 1).min;
      phases["feed_s"] = feed;  // inside loss_s
      phases["forward_and_loss_s"] = std::max(0.0, phase_min[0] - feed);
    }
    r["phases"] = phases;
    if (a.profile > 0) r["profile"] = profile_ops(step, a.profile, stage.name() + " step", a.profile_shapes);
    r["gflop"] = gflop;
    r["optimizer"] = a.optimizer;
    r["fused_parameter_updates"] = fused_updates(*opt);
    r["achieved_gflops"] = gflop / t.min;
    r["gemm_floor_s"] = gflop / ceil.gemm_gflops;
    r["ratio_to_floor"] = t.min / (gflop / ceil.gemm_gflops);
    spdlog::info("  {} step: {} s ({} GFLOP, floor {} s)", stage.name(), t.min, gflop,
                 gflop / ceil.gemm_gflops);
    return r;
  };
  if (a.stage == "vqvae" || a.stage == "both") {
    VqVae vq(o.vqvae);
    VqVaeStage stage(vq, cfg.train.stage("vqvae"));
    if (cfg.train.stage("vqvae").lip_weight > 1) stage.set_lip_vertices(bench_lips(o.vqvae.vertices()));
    j["stage1"] = bench_stage(stage, cfg.train.stage("vqvae"), gf.stage1);
  }
  if (a.stage == "phonemenet" || a.stage == "both") {
    PhonemeNetStage stage(m.net, cfg.train.stage("phonemenet"), cfg.model.text_encoder.frozen);
    const StageTrainConfig& tc = cfg.train.stage("phonemenet");
    if (tc.lip_weight > 1) stage.set_lip_vertices(bench_lips(o.vqvae.vertices()));
    feed_only = [&] { (void)stage2_feed(m.net, b, tc.feedback, tc.scheduled_sampling); };
    j["stage2"] = bench_stage(stage, cfg.train.stage("phonemenet"), gf.stage2);
    feed_only = nullptr;
  }
  return j;
}

}  // namespace phonemenet::bench
