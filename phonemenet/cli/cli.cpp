#include "phonemenet/cli/cli.h"

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>
#include <thread>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/core/version_stamp.h"

namespace phonemenet::cli {

std::string version_text() {
  BlasInfo blas = detect_blas(true);
  std::string s = std::string("phonemenet ") + PHONEMENET_VERSION + " (" + PHONEMENET_GIT_DESCRIBE + ")\n";
  s += "libtorch " + torch_version() + "\n";
  s += "BLAS " + blas.str() + "\n";
  const char* policy = std::getenv("OMP_WAIT_POLICY");
  const char* spin = std::getenv("GOMP_SPINCOUNT");
  s += std::string("OpenMP wait: ") + (policy ? std::string("OMP_WAIT_POLICY=") + policy + " " : "") +
       (spin     ? std::string("GOMP_SPINCOUNT=") + spin
        : policy ? ""
                 : "libgomp default (long spin)") +
       "\n";
  if (blas.reference) {
    std::fprintf(
        stderr,
        "warning: the reference BLAS is loaded (%s); GEMMs run ~50x slower. Install "
        "libopenblas0-openmp and select it: update-alternatives --config libblas.so.3-x86_64-linux-gnu\n",
        blas.library.c_str());
  }
  return s;
}

int run_cli(int argc, const char* const* argv) {
  Context ctx;
  CLI::App app{"PhonemeNet: text-driven 3D facial animation", "phonemenet"};
  app.set_version_flag(
      "--version", [] { return version_text(); }, "Print version, libtorch and BLAS, then exit");
  int verbose = 0;
  bool quiet = false;
  app.add_flag("-v,--verbose", verbose, "More log output (-v debug, -vv trace)");
  app.add_flag("-q,--quiet", quiet, "Only warnings and errors on stderr");
  // More threads than cores only make OpenMP pools spin (g2p went from 0.6 s to 36 s at 999 on 2 cores).
  const unsigned cores = std::max(1U, std::thread::hardware_concurrency());
  const int max_threads = static_cast<int>(std::max(64U, 4 * cores));
  app.add_option("--threads", ctx.threads,
                 "Intra-op threads (overrides run.threads; auto or 0 = the cores other tasks leave free)")
      ->transform(CLI::Validator(
          [max_threads, cores](std::string& v) -> std::string {
            if (v == "auto") v = "0";
            char* end = nullptr;
            const long n = std::strtol(v.c_str(), &end, 10);
            if (end == v.c_str() || *end != '\0' || n < 0 || n > max_threads)
              return "expected auto, 0 (auto) or 1 to " + std::to_string(max_threads) +
                     " (this machine has " + std::to_string(cores) + " cores), got " + v;
            return "";
          },
          "0.." + std::to_string(max_threads)));
  app.require_subcommand(1);
  app.fallthrough();

  add_data_commands(app, ctx);
  add_text_commands(app, ctx);
  add_model_commands(app, ctx);
  add_train_command(app, ctx);
  add_plot_command(app, ctx);
  add_pretrain_command(app, ctx);
  add_evaluate_command(app, ctx);
  add_experiment_command(app, ctx);
  add_synthesize_command(app, ctx);
  add_render_command(app, ctx);
  add_stream_commands(app, ctx);
  add_view_commands(app, ctx);
  add_bench_command(app, ctx);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    std::fprintf(stderr, "Run with --help for usage.\n");
    return 2;
  }
  ctx.verbosity = quiet ? -1 : verbose;
  init_logging(ctx.verbosity);
  if (ctx.threads > 0) set_threads(ctx.threads);
  if (!ctx.action) {
    std::fprintf(stderr, "error: no command given\n%s", app.help().c_str());
    return 2;
  }
  try {
    spdlog::debug("malloc: {} (PHONEMENET_MALLOC)", tune_malloc());
    return ctx.action();
  } catch (const std::exception& e) {
    std::fflush(stdout);
    std::fprintf(stderr, "error: %s\n", describe_exception(e).c_str());
    return 1;
  }
}

int run_cli(const std::vector<std::string>& args) {
  std::vector<const char*> argv{"phonemenet"};
  for (const auto& a : args) argv.push_back(a.c_str());
  return run_cli(static_cast<int>(argv.size()), argv.data());
}

}  // namespace phonemenet::cli
