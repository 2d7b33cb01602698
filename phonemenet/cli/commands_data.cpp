#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_data_commands(CLI::App& app, Context& ctx) {
  CLI::App* data = app.add_subcommand("data", "Corpus tools: synthesize, inspect, prepare");
  data->require_subcommand(1);

  CLI::App* synth = data->add_subcommand("synth", "Generate a synthetic COMOCAP-style corpus");
  auto* synth_out = synth->add_option("--out", "Output directory")->required();
  (void)synth_out;
  synth->add_option("--kind", "multi | single")->check(CLI::IsMember({"multi", "single"}));
  synth->add_option("--subjects", "Number of subjects");
  synth->add_option("--sentences", "Number of sentences");
  synth->add_option("--rig", "Rig folder or 'procedural'");
  synth->add_option("--seed", "Random seed");
  synth->callback([&ctx] { ctx.action = not_implemented("data synth"); });

  CLI::App* inspect =
      data->add_subcommand("inspect", "Print one JSON object per path (file, rig dir or corpus dir)");
  inspect->add_option("paths", "Files or directories")->required();
  inspect->callback([&ctx] { ctx.action = not_implemented("data inspect"); });

  CLI::App* prepare = data->add_subcommand("prepare", "Index, chunk, split and cache a corpus");
  prepare->add_option("--config", "Experiment config (YAML)")->required();
  prepare->add_option("--set", "Override key.path=value (repeatable)");
  prepare->callback([&ctx] { ctx.action = not_implemented("data prepare"); });
}

}  // namespace phonemenet::cli
