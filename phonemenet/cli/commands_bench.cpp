// `phonemenet bench ceiling|inference|train`: timings of the model's hot paths beside the machine's
// GEMM rate and memory bandwidth measured in the same run, and the floors they imply. JSON on
// stdout, a short table on stderr. docs/performance.md explains every number.
//
//   phonemenet bench ceiling
//   phonemenet bench inference --config experiments/single_subject.yaml [--vertices 7474] [--frames 150]
//                              [--modes exact,fast,reference] [--samples K] [--sweeps N] [--run DIR]
//   phonemenet bench train --config experiments/single_subject.yaml [--stage vqvae|phonemenet|both]
//   phonemenet bench align [--sentences N] [--test-voices kal,awb,rms,slt] [--aligner-voices ...]
//   (both take --profile N: the top N ops of one more run by self time, LibTorch's profiler)
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <iostream>
#include <memory>
#include <string>

#include "phonemenet/bench/bench.h"
#include "phonemenet/cli/cli.h"
#include "phonemenet/core/runtime.h"

namespace phonemenet::cli {

namespace commands_bench_detail {

using namespace phonemenet::bench;  // NOLINT: the bench module is this file's library

int run_ceiling(int threads) {
  set_threads(threads);
  nlohmann::json j = ceiling_json(measure_ceiling());
  std::cerr << "GEMM " << j["gemm_gflops"].get<double>() << " GFLOP/s, GEMV "
            << j["gemv_bandwidth_gbs"].get<double>() << " GB/s on " << threads << " threads\n";
  std::cout << j.dump(2) << "\n";
  return 0;
}

int print_json(const nlohmann::json& j) {
  std::cout << j.dump(2) << "\n";
  return 0;
}

void add_common(CLI::App* c, BenchOptions& a) {
  c->add_option("--config", a.config, "Experiment config (YAML); model sizes from model.*");
  c->add_option("--set", a.overrides, "Override a config key (key.path=value)");
  c->add_option("--vertices", a.vertices, "V when model.vqvae.vertices is 0")->capture_default_str();
  c->add_option("--frames", a.frames, "Frames of the clip / training sequence")->capture_default_str();
  c->add_option("--repeats", a.repeats, "Timed repetitions (min reported)")->capture_default_str();
  c->add_option("--seed", a.seed, "Seed of the random weights and inputs")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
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
  auto args = std::make_shared<BenchOptions>();
  CLI::App* ceiling = bench->add_subcommand("ceiling", "GEMM GFLOP/s and GEMV bandwidth");
  ceiling->callback([&ctx, args] {
    ctx.action = [&ctx, args] {
      args->threads = ctx.threads > 0 ? ctx.threads : 2;
      return run_ceiling(args->threads);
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
      return print_json(bench_inference(*args));
    };
  });

  auto al = std::make_shared<AlignBenchOptions>();
  CLI::App* align =
      bench->add_subcommand("align", "Forced-alignment accuracy on warped flite speech (cross-voice)");
  align->add_option("--sentences", al->sentences, "Sentences per test voice")->capture_default_str();
  align->add_option("--seed", al->seed, "Seed of the sentences, rates, warps and noise")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  align->add_option("--test-voices", al->test_voices, "Voices that speak the recordings")
      ->delimiter(',')
      ->capture_default_str();
  align
      ->add_option("--aligner-voices", al->aligner_voices,
                   "Reference voices (default: the aligner's, less the test voice's speaker)")
      ->delimiter(',');
  align->add_option("--max-speed", al->max_speed, "Time warp: the largest speed-up (and slow-down)")
      ->capture_default_str();
  align->add_option("--stretch", al->stretch, "Speaking rate drawn in [1/S, S]")->capture_default_str();
  align->add_option("--snr", al->snr_db, "White noise at this SNR in dB (0 = none)")->capture_default_str();
  align->callback([&ctx, al] {
    ctx.action = [&ctx, al] {
      al->threads = ctx.threads > 0 ? ctx.threads : 2;
      return print_json(bench_align(*al));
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
      return print_json(bench_train(*args));
    };
  });
}

}  // namespace phonemenet::cli
