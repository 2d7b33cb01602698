#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_data_commands(CLI::App& app, Context& ctx) {
  CLI::App* data = app.add_subcommand("data", "Corpus tools: synthesize, inspect, prepare");
  data->require_subcommand(1);
  add_data_synth_command(*data, ctx);
  add_data_inspect_command(*data, ctx);
  add_data_prepare_command(*data, ctx);
}

}  // namespace phonemenet::cli
