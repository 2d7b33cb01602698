#include <CLI/CLI.hpp>

#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

void add_synthesize_command(CLI::App& app, Context& ctx) {
  CLI::App* synthesize = app.add_subcommand("synthesize", "Text to facial animation with a trained run");
  synthesize->add_option("--run", "Run directory")->required();
  synthesize->add_option("--text", "Text to animate")->required();
  synthesize->add_option("--subject", "Subject id (multi-subject models)");
  synthesize->add_option("--samples", "Number of stochastic samples (K)");
  synthesize->add_option("--out", "Output directory")->required();
  synthesize->add_option("--formats", "Comma list: npy,obj,ply,csv,wav,mp4,glb");
  synthesize->callback([&ctx] { ctx.action = not_implemented("synthesize"); });
}

void add_render_command(CLI::App& app, Context& ctx) {
  CLI::App* render = app.add_subcommand("render", "Render a mesh sequence to MP4");
  render->add_option("input", "Input directory")->required();
  render->add_option("--out", "Output .mp4")->required();
  render->add_option("--audio", "WAV to mux");
  render->callback([&ctx] { ctx.action = not_implemented("render"); });
}

}  // namespace phonemenet::cli
