#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_evaluate_command(CLI::App& app, Context& ctx) {
  CLI::App* evaluate = app.add_subcommand("evaluate", "Compute metrics for a run and baselines");
  evaluate->add_option("--config", "Experiment config (YAML)")->required();
  evaluate->add_option("--run", "Run directory");
  evaluate->add_option("--samples", "Samples per utterance (K)");
  evaluate->add_option("--method", "NAME=PRED_DIR of another method (repeatable)");
  evaluate->add_option("--out", "Output directory")->required();
  evaluate->callback([&ctx] { ctx.action = not_implemented("evaluate"); });
}

}  // namespace phonemenet::cli
