#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_text_commands(CLI::App& app, Context& ctx) {
  CLI::App* g2p = app.add_subcommand("g2p", "Text to ARPAbet phones with stress and durations");
  g2p->add_option("text", "Text to convert")->required();
  g2p->add_flag("--json", "Print JSON instead of a table");
  g2p->callback([&ctx] { ctx.action = not_implemented("g2p"); });
}

}  // namespace phonemenet::cli
