#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_model_commands(CLI::App& app, Context& ctx) {
  CLI::App* train = app.add_subcommand("train", "Train stage 1 (VQ-VAE) or stage 2 (PhonemeNet)");
  train->add_option("--config", "Experiment config (YAML)")->required();
  train->add_option("--stage", "vqvae | phonemenet")
      ->required()
      ->check(CLI::IsMember({"vqvae", "phonemenet"}));
  train->add_option("--set", "Override key.path=value (repeatable)");
  train->add_flag("--resume", "Resume from the run directory's last checkpoint");
  train->callback([&ctx] { ctx.action = not_implemented("train"); });

  CLI::App* evaluate = app.add_subcommand("evaluate", "Compute metrics for a run and baselines");
  evaluate->add_option("--config", "Experiment config (YAML)")->required();
  evaluate->add_option("--run", "Run directory");
  evaluate->add_option("--samples", "Samples per utterance (K)");
  evaluate->add_option("--method", "NAME=PRED_DIR of another method (repeatable)");
  evaluate->add_option("--out", "Output directory")->required();
  evaluate->callback([&ctx] { ctx.action = not_implemented("evaluate"); });

  CLI::App* synthesize = app.add_subcommand("synthesize", "Text to facial animation with a trained run");
  synthesize->add_option("--run", "Run directory")->required();
  synthesize->add_option("--text", "Text to animate")->required();
  synthesize->add_option("--subject", "Subject id (multi-subject models)");
  synthesize->add_option("--samples", "Number of stochastic samples (K)");
  synthesize->add_option("--out", "Output directory")->required();
  synthesize->add_option("--formats", "Comma list: npy,obj,ply,csv,wav,mp4,gltf");
  synthesize->callback([&ctx] { ctx.action = not_implemented("synthesize"); });

  CLI::App* render = app.add_subcommand("render", "Render a mesh sequence to MP4");
  render->add_option("input", "Input directory")->required();
  render->add_option("--out", "Output .mp4")->required();
  render->add_option("--audio", "WAV to mux");
  render->callback([&ctx] { ctx.action = not_implemented("render"); });
}

}  // namespace phonemenet::cli
