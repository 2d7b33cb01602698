#pragma once
/// The `phonemenet` command line (CLI11). `run_cli` is the whole program: it parses,
/// runs one command, catches every exception, prints one `error: ...` line and
/// returns the exit code (0 ok, 1 error, 2 bad usage). Tests call it in-process.
#include <functional>
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace phonemenet::cli {

/// Options shared by all subcommands and the action chosen by the parser.
struct Context {
  int verbosity = 0;            ///< -v count (negative with --quiet)
  int threads = 0;              ///< --threads; 0 = from config / all cores
  std::function<int()> action;  ///< set by the chosen subcommand's callback
};

/// Registers `data synth|inspect|prepare` (commands_data.cpp).
void add_data_commands(CLI::App& app, Context& ctx);
/// The three `data` subcommands, each in its own file.
void add_data_synth_command(CLI::App& data, Context& ctx);
void add_data_inspect_command(CLI::App& data, Context& ctx);
void add_data_prepare_command(CLI::App& data, Context& ctx);
/// Registers `g2p` and `align` (commands_text.cpp).
void add_text_commands(CLI::App& app, Context& ctx);
/// Registers `model summary` (commands_model.cpp).
void add_model_commands(CLI::App& app, Context& ctx);
/// Registers `bench ceiling|inference|align|train` (commands_bench.cpp).
void add_bench_command(CLI::App& app, Context& ctx);
/// Registers `train` and `plot` (commands_train.cpp).
void add_train_command(CLI::App& app, Context& ctx);
void add_plot_command(CLI::App& app, Context& ctx);
/// Registers `pretrain encoder|probe` (commands_train.cpp).
void add_pretrain_command(CLI::App& app, Context& ctx);
/// Registers `evaluate` (commands_evaluate.cpp).
void add_evaluate_command(CLI::App& app, Context& ctx);
/// Registers `experiment run` (commands_experiment.cpp).
void add_experiment_command(CLI::App& app, Context& ctx);
/// Registers `synthesize` and `render` (commands_synthesize.cpp).
void add_synthesize_command(CLI::App& app, Context& ctx);
void add_render_command(CLI::App& app, Context& ctx);

/// Registers `stream` and `listen` (commands_stream.cpp).
void add_stream_commands(CLI::App& app, Context& ctx);
/// Registers `view` (commands_view.cpp).
void add_view_commands(CLI::App& app, Context& ctx);

/// Text of `phonemenet --version`: version + git describe, libtorch, BLAS in use.
std::string version_text();

int run_cli(int argc, const char* const* argv);
int run_cli(const std::vector<std::string>& args);  ///< args without argv[0]

}  // namespace phonemenet::cli
