// `phonemenet data inspect PATH...`: one JSON object per path.
#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_data_inspect_command(CLI::App& data, Context& ctx) {
  CLI::App* inspect =
      data.add_subcommand("inspect", "Print one JSON object per path (file, rig dir or corpus dir)");
  inspect->add_option("paths", "Files or directories")->required();
  inspect->callback([&ctx] { ctx.action = not_implemented("data inspect"); });
}

}  // namespace phonemenet::cli
