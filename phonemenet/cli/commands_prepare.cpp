// `phonemenet data prepare --config CFG`: index, chunk, split, cache.
#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_data_prepare_command(CLI::App& data, Context& ctx) {
  CLI::App* prepare = data.add_subcommand("prepare", "Index, chunk, split and cache a corpus");
  prepare->add_option("--config", "Experiment config (YAML)")->required();
  prepare->add_option("--set", "Override key.path=value (repeatable)");
  prepare->callback([&ctx] { ctx.action = not_implemented("data prepare"); });
}

}  // namespace phonemenet::cli
