// `phonemenet data synth`: the synthetic corpus generator.
#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_data_synth_command(CLI::App& data, Context& ctx) {
  CLI::App* synth = data.add_subcommand("synth", "Generate a synthetic COMOCAP-style corpus");
  auto* synth_out = synth->add_option("--out", "Output directory")->required();
  (void)synth_out;
  synth->add_option("--kind", "multi | single")->check(CLI::IsMember({"multi", "single"}));
  synth->add_option("--subjects", "Number of subjects");
  synth->add_option("--sentences", "Number of sentences");
  synth->add_option("--rig", "Rig folder or 'procedural'");
  synth->add_option("--seed", "Random seed");
  synth->callback([&ctx] { ctx.action = not_implemented("data synth"); });
}

}  // namespace phonemenet::cli
