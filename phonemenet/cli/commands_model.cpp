#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_model_commands(CLI::App& app, Context& ctx) {
  CLI::App* model = app.add_subcommand("model", "Inspect model configurations");
  model->require_subcommand(1);
  CLI::App* summary = model->add_subcommand("summary", "Module tree, parameter counts, GFLOP per step");
  summary->add_option("--config", "Experiment config (YAML)")->required();
  summary->callback([&ctx] { ctx.action = not_implemented("model summary"); });
}

}  // namespace phonemenet::cli
