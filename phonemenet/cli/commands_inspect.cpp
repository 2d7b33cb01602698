// `phonemenet data inspect PATH... [--strict]`: one JSON object per path (one line each) on stdout;
// what each kind of path reports is documented in datasets/inspect.h. Anything else: exit 1 with one
// `error:` line naming the path.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "datasets/inspect.h"
#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

namespace commands_inspect_detail {

struct InspectArgs {
  std::vector<std::string> paths;
  InspectOptions options;
};

}  // namespace commands_inspect_detail

void add_data_inspect_command(CLI::App& data, Context& ctx) {
  CLI::App* inspect =
      data.add_subcommand("inspect", "Print one JSON object per path (file, rig dir or corpus dir)");
  auto args = std::make_shared<commands_inspect_detail::InspectArgs>();
  inspect->add_option("paths", args->paths, "Files, rig folders/manifests, `procedural`, or corpus folders")
      ->required();
  inspect->add_flag("--strict", args->options.strict,
                    "Read captures without repairs: refuse tracking loss, dropped/duplicated frames and "
                    "out-of-range weights as before");
  inspect->add_option("--timecode-fps", args->options.timecode_fps,
                      "Live Link Face timecode rate (default 60)");
  inspect->callback([&ctx, args] {
    ctx.action = [args] {
      for (const auto& p : args->paths) {
        std::cout << inspect_path(p, args->options).dump() << "\n";
        std::cout.flush();
      }
      return 0;
    };
  });
}

}  // namespace phonemenet::cli
