// `phonemenet bench ceiling|inference|train`: timings of the model's hot paths beside the machine's
// GEMM rate and memory bandwidth measured in the same run, and the floors they imply. JSON on
// stdout, a short table on stderr. docs/performance.md explains every number.
//
//   phonemenet bench ceiling
//   phonemenet bench inference --config experiments/single_subject.yaml [--vertices 7474] [--frames 150]
//                              [--modes exact,fast,reference] [--samples K] [--sweeps N] [--run DIR]
//   phonemenet bench train --config experiments/single_subject.yaml [--stage vqvae|phonemenet|both]
//   (both take --profile N: the top N ops of one more run by self time, LibTorch's profiler)
#include <CLI/CLI.hpp>
#include <c10/core/InferenceMode.h>
#include <nlohmann/json.hpp>
#include <torch/types.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "phonemenet/cli/cli.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/config/model_config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/modules/phonemenet.h"
#include "phonemenet/train/bench.h"
#include "phonemenet/train/optimizer.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/train/stages.h"

namespace phonemenet::cli {

namespace commands_bench_detail {

struct BenchArgs {
  std::string config, run, modes = "exact,fast", stage = "both", optimizer = "fused";
  std::vector<std::string> overrides;
  int64_t vertices = 7474, frames = 150, samples = 1, sweeps = 2, chunk = 50, repeats = 3,
          reference_repeats = 1, profile = 0;
  int threads = 2;
  uint64_t seed = 0;
  bool profile_shapes = false;
};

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

Model build_model(const BenchArgs& a, ExperimentConfig* cfg_out) {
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

int run_ceiling(const BenchArgs& a) {
  set_threads(a.threads);
  nlohmann::json j = ceiling_json(measure_ceiling());
  std::cerr << "GEMM " << j["gemm_gflops"].get<double>() << " GFLOP/s, GEMV "
            << j["gemv_bandwidth_gbs"].get<double>() << " GB/s on " << a.threads << " threads\n";
  std::cout << j.dump(2) << "\n";
  return 0;
}

int run_inference(const BenchArgs& a) {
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
    std::cerr << "bench inference: " << generate_mode_name(mode) << " ...\n";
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
    std::cerr << "  " << generate_mode_name(mode) << ": " << t.min << " s per " << T / 30.0
              << " s clip (min of " << t.all.size() << ")\n";
  }
  j["modes"] = results;
  std::cout << j.dump(2) << "\n";
  return 0;
}

// One optimizer step of a stage as the Trainer runs it: forward, backward, clip, Adam.
int run_train(const BenchArgs& a) {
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
  auto bench_stage = [&](TrainStage& stage, const StageTrainConfig& tc, double gflop) {
    stage.set_training(true);
    std::vector<torch::Tensor> params = stage.trainable_parameters();
    std::unique_ptr<torch::optim::Optimizer> opt = make_optimizer(tc, params, a.optimizer == "fused");
    auto step = [&] {  // the Trainer's step (train/trainer.cpp), without data loading
      const std::vector<bool> had = clear_grads(params);
      LossTerms l = stage.loss(b);
      (void)l.total.item<double>();  // the Trainer's finite check
      l.total.backward();
      fill_missing_grads(params, had);
      clip_grad_norm(params, tc.clip);
      opt->step();
    };
    Timing t = time_it(step, a.repeats, 1);
    nlohmann::json r = timing_json(t);
    if (a.profile > 0) r["profile"] = profile_ops(step, a.profile, stage.name() + " step", a.profile_shapes);
    r["gflop"] = gflop;
    r["optimizer"] = a.optimizer;
    r["fused_parameter_updates"] = fused_updates(*opt);
    r["achieved_gflops"] = gflop / t.min;
    r["gemm_floor_s"] = gflop / ceil.gemm_gflops;
    r["ratio_to_floor"] = t.min / (gflop / ceil.gemm_gflops);
    std::cerr << "  " << stage.name() << " step: " << t.min << " s (" << gflop << " GFLOP, floor "
              << gflop / ceil.gemm_gflops << " s)\n";
    return r;
  };
  if (a.stage == "vqvae" || a.stage == "both") {
    VqVae vq(o.vqvae);
    VqVaeStage stage(vq, cfg.train.vqvae);
    j["stage1"] = bench_stage(stage, cfg.train.vqvae, gf.stage1);
  }
  if (a.stage == "phonemenet" || a.stage == "both") {
    PhonemeNetStage stage(m.net, cfg.train.phonemenet, cfg.model.text_encoder.frozen);
    j["stage2"] = bench_stage(stage, cfg.train.phonemenet, gf.stage2);
  }
  std::cout << j.dump(2) << "\n";
  return 0;
}

void add_common(CLI::App* c, BenchArgs& a) {
  c->add_option("--config", a.config, "Experiment config (YAML); model sizes from model.*");
  c->add_option("--set", a.overrides, "Override a config key (key.path=value)");
  c->add_option("--vertices", a.vertices, "V when model.vqvae.vertices is 0")->capture_default_str();
  c->add_option("--frames", a.frames, "Frames of the clip / training sequence")->capture_default_str();
  c->add_option("--repeats", a.repeats, "Timed repetitions (min reported)")->capture_default_str();
  c->add_option("--seed", a.seed, "Seed of the random weights and inputs")->capture_default_str();
  c->add_option("--profile", a.profile,
                "After timing, profile one more run and print the top N ops (0 = off)")
      ->capture_default_str();
  c->add_flag("--profile-shapes", a.profile_shapes, "With --profile: one row per op and input shapes");
}

}  // namespace commands_bench_detail

void add_bench_command(CLI::App& app, Context& ctx) {
  using namespace commands_bench_detail;
  CLI::App* bench = app.add_subcommand(
      "bench", "Benchmarks with the GEMM/bandwidth ceiling of this machine (threads: --threads, default 2)");
  bench->require_subcommand(1);
  auto args = std::make_shared<BenchArgs>();
  CLI::App* ceiling = bench->add_subcommand("ceiling", "GEMM GFLOP/s and GEMV bandwidth");
  ceiling->callback([&ctx, args] {
    ctx.action = [&ctx, args] {
      args->threads = ctx.threads > 0 ? ctx.threads : 2;
      return run_ceiling(*args);
    };
  });

  CLI::App* inference = bench->add_subcommand("inference", "generate() per mode: time, floor, deviation");
  add_common(inference, *args);
  inference->add_option("--run", args->run, "A trained run (else random weights from --config)");
  inference->add_option("--modes", args->modes, "Comma list of reference,exact,fast")->capture_default_str();
  inference->add_option("--samples", args->samples, "K samples per clip")->capture_default_str();
  inference->add_option("--sweeps", args->sweeps, "Fast mode: sweeps per chunk")->capture_default_str();
  inference->add_option("--chunk", args->chunk, "Fast mode: frames per chunk (0 = all)")
      ->capture_default_str();
  inference
      ->add_option("--reference-repeats", args->reference_repeats, "Timed runs of the slow reference loop")
      ->capture_default_str();
  inference->callback([&ctx, args] {
    ctx.action = [&ctx, args] {
      args->threads = ctx.threads > 0 ? ctx.threads : 2;
      return run_inference(*args);
    };
  });

  CLI::App* train = bench->add_subcommand("train", "One optimizer step per stage: time, GFLOP, floor");
  add_common(train, *args);
  train->add_option("--stage", args->stage, "vqvae | phonemenet | both")
      ->check(CLI::IsMember({"vqvae", "phonemenet", "both"}))
      ->capture_default_str();
  train
      ->add_option("--optimizer", args->optimizer, "fused (the Trainer's) | stock (torch::optim::Adam/AdamW)")
      ->check(CLI::IsMember({"fused", "stock"}))
      ->capture_default_str();
  train->callback([&ctx, args] {
    ctx.action = [&ctx, args] {
      args->threads = ctx.threads > 0 ? ctx.threads : 2;
      return run_train(*args);
    };
  });
}

}  // namespace phonemenet::cli
