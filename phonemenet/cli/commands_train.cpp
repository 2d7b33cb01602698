#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_train_command(CLI::App& app, Context& ctx) {
  CLI::App* train = app.add_subcommand("train", "Train stage 1 (VQ-VAE) or stage 2 (PhonemeNet)");
  train->add_option("--config", "Experiment config (YAML)")->required();
  train->add_option("--stage", "vqvae | phonemenet")
      ->required()
      ->check(CLI::IsMember({"vqvae", "phonemenet"}));
  train->add_option("--set", "Override key.path=value (repeatable)");
  train->add_flag("--resume", "Resume from the run directory's last checkpoint");
  train->callback([&ctx] { ctx.action = not_implemented("train"); });
}

void add_plot_command(CLI::App& app, Context& ctx) {
  CLI::App* plot = app.add_subcommand("plot", "Loss curves of one or more runs to PNG");
  plot->add_option("runs", "Run directories")->required();
  plot->add_option("--out", "Output .png");
  plot->callback([&ctx] { ctx.action = not_implemented("plot"); });
}

}  // namespace phonemenet::cli
