// `phonemenet train --config CFG --stage STAGE [--set k=v]... [--resume] [--nproc N]` (a model family's
// stage: vqvae | phonemenet | faceformer | codetalker, train/family.h) and
// `phonemenet plot RUN_DIR... [--out FILE.png]` and
// `phonemenet pretrain encoder --config CFG --out DIR [--scale S] [--set k=v]... [--resume]`
// (FastSpeech 2 on flite speech, train/pretrain_encoder.h).
#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "phonemenet/cli/cli.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/process.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/core/version_stamp.h"
#include "phonemenet/train/distributed.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/pretrain_encoder.h"
#include "phonemenet/train/train_run.h"

namespace phonemenet::cli {

namespace train_detail {

struct TrainArgs {
  std::string config, stage;
  std::vector<std::string> overrides;
  bool resume = false;
  int nproc = 1;
};

/// `--nproc N`: the same command N times, as workers of one data-parallel run (train/distributed.h).
int launch_train_workers(const TrainArgs& args, const Context& ctx, const ExperimentConfig& cfg) {
  if (ctx.threads == 0 && cfg.run.threads == 0)
    spdlog::warn(
        "--nproc {}: run.threads is 0 (auto) in every worker: each takes the cores free when it "
        "starts, which the others are about to use; set --threads or run.threads to cores / workers",
        args.nproc);
  // The worker's command line: this command's global flags, then `train` with its own arguments.
  std::vector<std::string> argv;
  if (ctx.verbosity < 0) argv.emplace_back("-q");
  for (int i = 0; i < ctx.verbosity; ++i) argv.emplace_back("-v");
  if (ctx.threads > 0) {
    argv.emplace_back("--threads");
    argv.push_back(std::to_string(ctx.threads));
  }
  for (const char* a : {"train", "--config"}) argv.emplace_back(a);
  argv.push_back(args.config);
  argv.emplace_back("--stage");
  argv.push_back(args.stage);
  for (const auto& kv : args.overrides) {
    argv.emplace_back("--set");
    argv.push_back(kv);
  }
  if (args.resume) argv.emplace_back("--resume");
  return relaunch_as_local_workers(argv, args.nproc);
}

/// A stopped run is not a finished one (`train ... && touch stage.done` must not mark it done): prints
/// where the checkpoint is and the command that resumes it (`command` + the overrides + --resume), 130.
int interrupted_exit(std::string command, const std::vector<std::string>& overrides, const std::string& dir) {
  for (const auto& kv : overrides) command += " --set " + shell_quote(kv);
  std::fprintf(stderr, "error: interrupted; the checkpoint is in %s; resume with: %s --resume\n", dir.c_str(),
               command.c_str());
  return 130;
}

int run_train(const TrainArgs& args, const Context& ctx) {
  ExperimentConfig cfg = load_experiment(args.config, args.overrides);
  if (args.nproc > 1) return launch_train_workers(args, ctx, cfg);
  if (ctx.threads > 0) cfg.run.threads = ctx.threads;
  setup_runtime(cfg.run);
  TrainRunOptions o;
  o.stage = args.stage;
  o.resume = args.resume;
  o.git_revision = PHONEMENET_GIT_DESCRIBE;
  const TrainResult r = train_experiment(cfg, o);
  nlohmann::json j = r.json();
  j["stage"] = args.stage;
  const char* rank = std::getenv("RANK");
  if (rank == nullptr || std::string(rank) == "0" || *rank == '\0') {  // data parallel: rank 0 reports
    std::printf("%s\n", j.dump(2).c_str());
    std::fflush(stdout);
  }
  if (r.interrupted)
    return interrupted_exit(
        "phonemenet train --config " + shell_quote(args.config) + " --stage " + shell_quote(args.stage),
        args.overrides, r.dir);
  return 0;
}

struct PlotArgs {
  std::vector<std::string> runs;
  std::string out;
};

int run_plot(const PlotArgs& args) {
  std::string out = args.out;
  if (out.empty()) out = (std::filesystem::path(args.runs.front()) / "loss_curves.png").string();
  const std::string python = scripts_python();
  check_output_path(out, "plot --out");
  // The figure is written beside --out and moved into place complete (a device node is written into).
  write_output_with(out, [&](const std::string& partial) {
    std::vector<std::string> argv_s = args.runs;
    argv_s.push_back("--out");
    argv_s.push_back(partial);
    argv_s.push_back("--name");
    argv_s.push_back(out);
    // The format from --out's name (the temporary file's name may have none: a device, /dev/stdout).
    std::string ext = std::filesystem::path(out).extension().string();
    if (ext.size() > 1) ext = ext.substr(1);
    argv_s.push_back("--format");
    argv_s.push_back(ext.size() > 1 && ext != "partial" ? ext : "png");
    const int rc = run_bundled_script_in_temp(python, "scripts/plot_runs.py", argv_s);
    if (rc != 0)
      throw DataError("plot: " + python + " " + "plot_runs.py failed (exit " + std::to_string(rc) +
                      "; needs python3-matplotlib, see scripts/setup.sh)");
  });
  return 0;
}

struct PretrainArgs {
  std::string config, out, scale;
  std::vector<std::string> overrides;
  bool resume = false, no_progress = false;
};

int run_pretrain(const PretrainArgs& args, const Context& ctx) {
  PretrainConfig cfg = load_pretrain_config(args.config, args.scale, args.overrides);
  if (ctx.threads > 0) cfg.run.threads = ctx.threads;
  cfg.run.dir = args.out;
  setup_runtime(cfg.run);
  PretrainOptions o;
  o.out = args.out;
  o.resume = args.resume;
  o.progress = !args.no_progress;
  o.git_revision = PHONEMENET_GIT_DESCRIBE;
  o.python = scripts_python();
  const nlohmann::json r = pretrain_encoder(cfg, o);
  nlohmann::json shown = r;
  shown.erase("data");
  std::printf("%s\n", shown.dump(2).c_str());
  std::fflush(stdout);
  if (r.value("interrupted", false))
    return interrupted_exit("phonemenet pretrain encoder --config " + shell_quote(args.config) + " --out " +
                                shell_quote(args.out) +
                                (args.scale.empty() ? "" : " --scale " + shell_quote(args.scale)),
                            args.overrides, args.out);
  return 0;
}

struct ProbeArgs {
  std::string config, scale, encoder, out;
  std::vector<std::string> overrides;
};

int run_probe(const ProbeArgs& args, const Context& ctx) {
  PretrainConfig cfg = load_pretrain_config(args.config, args.scale, args.overrides);
  if (ctx.threads > 0) cfg.run.threads = ctx.threads;
  cfg.run.dir = args.out;
  setup_runtime(cfg.run);
  if (!std::filesystem::is_regular_file(args.encoder))
    throw ConfigError("pretrain probe: --encoder: file not found: " + quote(args.encoder));
  const nlohmann::json probe = probe_encoder_file(cfg, args.encoder);
  write_probe_report(probe, args.out, scripts_python());
  std::printf("%s\n", probe.dump(2).c_str());
  return 0;
}

}  // namespace train_detail

void add_pretrain_command(CLI::App& app, Context& ctx) {
  CLI::App* pre = app.add_subcommand("pretrain", "Pretrain a part of the model");
  pre->require_subcommand(1);
  CLI::App* enc = pre->add_subcommand(
      "encoder",
      "FastSpeech 2 as TTS on flite speech; writes encoder.safetensors for model.text_encoder.weights");
  auto args = std::make_shared<train_detail::PretrainArgs>();
  enc->add_option("--config", args->config, "Pretraining config (experiments/pretrain_encoder.yaml)")
      ->required();
  enc->add_option("--out", args->out, "Output folder (run files, encoder.safetensors, probe.json, figures/)")
      ->required();
  enc->add_option("--scale", args->scale, "A key of the config's scales: (tiny | small | paper)");
  enc->add_option("--set", args->overrides, "Override key.path=value (repeatable)");
  enc->add_flag("--resume", args->resume, "Resume from DIR/checkpoints/last.pt");
  enc->add_flag("--no-progress", args->no_progress, "No progress bars");
  enc->callback(
      [&ctx, args] { ctx.action = [&ctx, args] { return train_detail::run_pretrain(*args, ctx); }; });
  CLI::App* probe = pre->add_subcommand(
      "probe", "Phone probes of an encoder file against the random initialisation (held-out sentences)");
  auto pa = std::make_shared<train_detail::ProbeArgs>();
  probe->add_option("--config", pa->config, "Pretraining config (sentences, voices, encoder sizes, seed)")
      ->required();
  probe->add_option("--encoder", pa->encoder, "encoder.safetensors (pretrain encoder, or a converted one)")
      ->required();
  probe->add_option("--out", pa->out, "Folder for probe.json and figures/probe.png")->required();
  probe->add_option("--scale", pa->scale, "A key of the config's scales: (tiny | small | paper)");
  probe->add_option("--set", pa->overrides, "Override key.path=value (repeatable)");
  probe->callback([&ctx, pa] { ctx.action = [&ctx, pa] { return train_detail::run_probe(*pa, ctx); }; });
}

void add_train_command(CLI::App& app, Context& ctx) {
  CLI::App* train = app.add_subcommand(
      "train", "Train one stage: stage 1 (VQ-VAE), stage 2 (PhonemeNet) or an audio-driven baseline");
  auto args = std::make_shared<train_detail::TrainArgs>();
  train->add_option("--config", args->config, "Experiment config (YAML)")->required();
  train
      ->add_option("--stage", args->stage,
                   join(training_stages(), " | ") + " (a model family's stages: train/family.h)")
      ->required()
      ->check(CLI::IsMember(training_stages()));
  train->add_option("--set", args->overrides, "Override key.path=value (repeatable)");
  train->add_flag("--resume", args->resume, "Resume from the run directory's last checkpoint");
  train
      ->add_option("--nproc", args->nproc,
                   "Data-parallel: launch N local worker processes (port: MASTER_PORT or a free one)")
      ->check(CLI::Range(1, 1024));
  train->callback(
      [&ctx, args] { ctx.action = [&ctx, args] { return train_detail::run_train(*args, ctx); }; });
}

void add_plot_command(CLI::App& app, Context& ctx) {
  CLI::App* plot = app.add_subcommand("plot", "Loss curves of one or more runs to PNG");
  auto args = std::make_shared<train_detail::PlotArgs>();
  plot->add_option("runs", args->runs, "Run directories (or stage folders)")->required();
  plot->add_option("--out", args->out, "Output .png (default: <first run>/loss_curves.png)");
  plot->callback([&ctx, args] { ctx.action = [args] { return train_detail::run_plot(*args); }; });
}

}  // namespace phonemenet::cli
