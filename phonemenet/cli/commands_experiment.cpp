// `phonemenet experiment run SPEC.yaml --out DIR [--scale tiny|small|paper] [--seeds N] [--dry-run]
// [--set key=value]...`: the whole comparison of a spec (evaluation/experiment_runner.h). JSON on
// stdout; a line of progress per method on stderr.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "evaluation/experiment_runner.h"
#include "phonemenet/cli/cli.h"
#include "phonemenet/core/process.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/core/version_stamp.h"

namespace phonemenet::cli {

namespace experiment_detail {

int run_experiment_command(ExperimentRunOptions o, const Context& ctx) {
  o.threads = ctx.threads;
  o.quiet_training = ctx.verbosity <= 0;
  o.git_revision = PHONEMENET_GIT_DESCRIBE;
  o.python = scripts_python();  // the figures
  std::string cmd = "phonemenet experiment run " + shell_quote(o.spec) + " --out " + shell_quote(o.out) +
                    " --scale " + shell_quote(o.scale) + " --seeds " + std::to_string(o.seeds);
  for (const auto& kv : o.overrides) cmd += " --set " + shell_quote(kv);
  o.command_line = cmd;
  const ExperimentRunResult r = run_experiment(o);
  std::printf("%s\n", r.summary.dump(2).c_str());
  std::fflush(stdout);
  if (r.interrupted) {
    std::fprintf(stderr, "error: interrupted; finished runs are kept; resume with: %s\n", cmd.c_str());
    return 130;
  }
  return 0;
}

}  // namespace experiment_detail

void add_experiment_command(CLI::App& app, Context& ctx) {
  CLI::App* exp =
      app.add_subcommand("experiment", "Train and evaluate a whole comparison (Table 2) with seeds");
  exp->require_subcommand(1);
  CLI::App* run = exp->add_subcommand(
      "run", "Every method of SPEC (stage 1 shared per seed), evaluated per seed, one table with statistics");
  auto o = std::make_shared<ExperimentRunOptions>();
  run->add_option("spec", o->spec, "Experiment spec (YAML; e.g. experiments/table2.yaml)")->required();
  run->add_option("--out", o->out,
                  "Output folder (runs, per-seed evaluations, table, figures): new, empty, or an earlier "
                  "experiment run's (its .phonemenet-experiment marker); any other folder is refused")
      ->required();
  run->add_option("--scale", o->scale, "A scale of the spec (table2.yaml: tiny | small | paper)")
      ->capture_default_str();
  run->add_option("--seeds", o->seeds, "Seeds (stage 1 and every method trained once per seed)")
      ->check(CLI::Range(1, 100))
      ->capture_default_str();
  run->add_flag(
      "--dry-run", o->dry_run,
      "Build every model, measure its step time, print parameter counts and the estimate; keep no run");
  run->add_option("--set", o->overrides, "Override key.path=value in every config (repeatable)");
  run->callback(
      [&ctx, o] { ctx.action = [&ctx, o] { return experiment_detail::run_experiment_command(*o, ctx); }; });
}

}  // namespace phonemenet::cli
