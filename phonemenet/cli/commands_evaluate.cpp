// `phonemenet evaluate --config CFG [--run DIR]... [--method NAME=PRED_DIR]... --out DIR`.
#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "evaluation/evaluator.h"
#include "evaluation/run_method.h"
#include "phonemenet/cli/cli.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/process.h"
#include "phonemenet/core/runtime.h"

namespace phonemenet::cli {

namespace evaluate_detail {

struct EvaluateArgs {
  std::string config;
  std::vector<std::string> overrides;
  std::vector<std::string> runs;
  bool diagnose = false;
  std::vector<std::string> methods;
  int64_t samples = 10;
  std::string export_gt;
  std::string out;
  std::string durations = "alignment";
  std::string latent = "posterior";
  std::string lve = "max_squared";
  std::string average = "frames";
  int64_t diversity_pairs = 5;
  bool all_pairs = false;
  bool diversity_styles = false;
  bool no_baselines = false;
  uint64_t seed = 0;
  int64_t frame_tolerance = -1;
  int64_t plot_sequences = 3;
  std::string lip_region = "lips", upper_region = "upper_face";
};

int run_evaluate(const EvaluateArgs& a, const Context& ctx) {
  ExperimentConfig cfg = load_experiment(a.config, a.overrides);
  if (ctx.threads > 0) cfg.run.threads = ctx.threads;
  setup_runtime(cfg.run);
  EvaluateOptions o;
  o.out = a.out;
  o.python = scripts_python();  // the plots
  o.runs = a.runs;
  const std::string device = cfg.run.device;
  const DataConfig data = cfg.data;
  const bool diagnose = a.diagnose;
  const std::string latent = a.latent;
  o.latent = latent;
  o.run_factory = [device, data, diagnose, latent](const std::string& dir, const EvalSpace& space) {
    RunMethodOptions r;
    r.device = device;
    r.data = data;
    r.latent = latent;
    return make_run_methods(dir, space, r, diagnose);
  };
  for (const auto& m : a.methods) {
    const size_t eq = m.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == m.size())
      throw ConfigError("--method " + quote(m) + ": expected NAME=PRED_DIR");
    o.methods.emplace_back(m.substr(0, eq), m.substr(eq + 1));
  }
  o.unstressed_mean = diagnose;  // the per-phoneme mean keyed both ways (stress kept and ignored)
  o.samples = a.samples;
  o.export_gt = a.export_gt;
  o.durations_tts = a.durations == "tts";
  o.metrics.lip_error = parse_lip_error(a.lve);
  o.metrics.averaging = parse_averaging(a.average);
  o.metrics.diversity_pairs = a.diversity_pairs;
  o.metrics.diversity_all_pairs = a.all_pairs;
  o.diversity_styles = a.diversity_styles;
  o.metrics.seed = a.seed;
  o.baselines = !a.no_baselines;
  o.frame_tolerance = a.frame_tolerance;
  o.plot_sequences = a.plot_sequences;
  o.lip_region = a.lip_region;
  o.upper_region = a.upper_region;
  spdlog::info("evaluate: {} on the test split of {} -> {}", a.config, cfg.data.root, a.out);
  const EvaluationResult r = evaluate(cfg, o);
  for (const auto& m : r.methods)
    spdlog::info("evaluate: {:<14} MVE {:.4g}  LVE {:.4g}  FDD {:.4g}", m.name, m.metrics.MVE, m.metrics.LVE,
                 m.metrics.FDD);
  spdlog::info("evaluate: {} utterances, {} frames in {:.1f} s; table: {}/table.md", r.sequences, r.frames,
               r.seconds, a.out);
  std::printf("%s\n", r.summary.dump(2).c_str());
  std::fflush(stdout);
  return 0;
}

}  // namespace evaluate_detail

void add_evaluate_command(CLI::App& app, Context& ctx) {
  CLI::App* ev =
      app.add_subcommand("evaluate", "Compute metrics for trained runs, baselines and external predictions");
  auto a = std::make_shared<evaluate_detail::EvaluateArgs>();
  ev->add_option("--config", a->config, "Experiment config (YAML)")->required();
  ev->add_option("--set", a->overrides, "Override key.path=value (repeatable)");
  ev->add_option("--run", a->runs,
                 "Trained run directory (repeatable): PhonemeNet (ablations included) or an audio-driven "
                 "baseline (faceformer / codetalker, by the family in run.json)");
  ev->add_flag("--diagnose", a->diagnose,
               "Per PhonemeNet run also the rows RUN/teacher_forced (aligner fed the true past frames), "
               "RUN/train_fed (fed what training fed it: train.phonemenet.feedback) and RUN/vq_recon "
               "(stage-1 reconstruction of the ground truth): where the error comes from; each row's code "
               "accuracy is in results.json (diagnostics). Also the baseline phoneme_mean_unstressed "
               "(the per-phoneme mean with stress ignored)");
  ev->add_option("--samples", a->samples, "Samples per utterance K for stochastic methods (default 10)");
  ev->add_option("--method", a->methods,
                 "NAME=PRED_DIR external predictions (repeatable; see evaluation/README.md)");
  ev->add_option("--export-gt", a->export_gt, "Write the ground truth in the external contract to DIR");
  ev->add_option("--durations", a->durations, "Phone durations driving the methods")
      ->check(CLI::IsMember({"alignment", "tts"}));
  ev->add_option("--latent", a->latent,
                 "Latent z of multi-subject PhonemeNet runs: posterior (default; a motion-posterior run has "
                 "no motion at test time and draws the N(0, I) prior) | prior | mean (deterministic)")
      ->check(CLI::IsMember({"posterior", "prior", "mean"}));
  ev->add_option("--lve", a->lve, "Lip error: max_squared (literature) | meshtalk")
      ->check(CLI::IsMember({"max_squared", "meshtalk"}));
  ev->add_option("--average", a->average, "Frame metrics over: frames (pooled) | sequences")
      ->check(CLI::IsMember({"frames", "sequences"}));
  ev->add_option("--diversity-pairs", a->diversity_pairs,
                 "Pairs of the paired Diversity (K = 2 x pairs; default 5)");
  ev->add_flag("--diversity-all-pairs", a->all_pairs,
               "Also the all-pairs Diversity (K(K-1)/2 pairs; results.json DivAll)");
  ev->add_flag("--diversity-styles", a->diversity_styles,
               "Also the Diversity across subject conditions (multi-subject runs; results.json DivStyles)");
  ev->add_flag("--no-baselines", a->no_baselines, "Do not score the zero and phoneme_mean baselines");
  ev->add_option("--seed", a->seed, "Seed of the Diversity pairing (default 0)")
      ->check(CLI::NonNegativeNumber);  // unsigned: "-5" would wrap to 2^64 - 5
  ev->add_option("--frame-tolerance", a->frame_tolerance,
                 "Frames an external prediction may be short of GT (default data.frame_tolerance)");
  ev->add_option("--plot-sequences", a->plot_sequences, "Sequences in the plots (0 = no plots; default 3)");
  ev->add_option("--lip-region", a->lip_region, "Rig region of the lip metrics (default lips)");
  ev->add_option("--upper-region", a->upper_region, "Rig region of FDD (default upper_face)");
  ev->add_option("--out", a->out,
                 "Output folder: new, empty, or an earlier evaluate's (its .phonemenet-evaluate marker); "
                 "any other folder is refused, so a table.md or results.json of yours is never replaced")
      ->required();
  ev->callback([&ctx, a] { ctx.action = [&ctx, a] { return evaluate_detail::run_evaluate(*a, ctx); }; });
}

}  // namespace phonemenet::cli
