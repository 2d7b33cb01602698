#pragma once
/// `phonemenet experiment run SPEC.yaml --out DIR`: a whole comparison (the paper's Table 2) in one
/// command. The spec (experiments/table2.yaml documents every key) names the corpus, the scales and
/// the methods; each method is a stage (phonemenet | faceformer | codetalker) plus an overlay config
/// of overrides, layered on the scale's config:
///
///   scale config (scales/small.yaml) ← method overlay (ablations/wo_mlp.yaml) ← the runner's keys
///   (data.root, data.cache_dir, run.dir, run.seed, model.vqvae_run) ← the user's --set
///
/// zero and phoneme_mean are always scored (evaluate's baselines). Layout of DIR:
///
///   corpus/                  the synthetic corpus (spec corpus.synth) unless data.root is given
///   cache/                   the prepared corpus, shared by every run
///   seed_S/stage1/vqvae/     stage 1 of seed S, shared by every method of that seed (as the paper)
///   seed_S/NAME/<stage>/     method NAME of seed S (its run folder: config.yaml, run.json, checkpoints)
///   seed_S/NAME/vqvae/       NAME's own stage 1, when its model.vqvae or train.vqvae differ from the
///                            shared one's (experiments/causal.yaml: model.vqvae.causal: true)
///   seed_S/eval/             `evaluate` of every method of seed S (table.md, results.json, plots)
///   table.md, table.csv, results.json   the seeds together (experiment_table.h)
///   figures/                 bars.png (a panel per metric, error bars = std over seeds),
///                            lip_opening.png (every method, seed 0), timing.png
///   experiment.json          the plan: scale, seeds, methods, estimates, measured times, commands
///
/// DIR must be new, empty or an earlier experiment's (its .phonemenet-experiment marker, or an
/// experiment.json from before the markers): any other folder is refused before anything is written.
/// A seed's evaluation is reused while the inputs recorded in its results.json ("inputs": the spec's
/// evaluate settings, the evaluation config, each method's stage and resolved config, the checkpoints'
/// content checksums, and their fingerprint) equal what it would evaluate now; otherwise, or when
/// that file does not parse or lacks them, it is evaluated again and the log says why.
/// A finished run (metrics.jsonl ends with its `end` line) is skipped after its config.yaml is
/// compared with the one the spec gives now (ConfigError naming the first differing line when they
/// differ: the folder belongs to another experiment); an interrupted one is resumed. Before training,
/// each method (and stage 1) trains a few steps in DIR/.calibrate to measure its step time; the
/// estimate per method (epochs × samples ÷ measured rate) is printed and kept in experiment.json (a
/// later invocation with the same configs reuses it). --dry-run stops there: every model is built,
/// parameter counts and estimates are printed, no run is kept (the corpus and its cache are, for the
/// real run).
#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace phonemenet {

struct ExperimentRunOptions {
  std::string spec;             ///< the spec YAML
  std::string out;              ///< DIR
  std::string scale = "small";  ///< a key of the spec's scales
  int64_t seeds = 3;            ///< seeds 0 … N−1 (run.seed = first_seed + s)
  bool dry_run = false;
  std::vector<std::string> overrides;  ///< --set key=value, applied to every config
  int threads = 0;                     ///< 0 = run.threads of the config
  bool quiet_training = true;          ///< only warnings from the trainers on stderr (train.log keeps all)
  std::string git_revision;            ///< recorded in the runs
  std::string python = "/usr/bin/python3";  ///< for the figures (skipped with a warning without matplotlib)
  std::string command_line;                 ///< the invoking command, for experiment.json and resume hints
};

struct ExperimentRunResult {
  nlohmann::json summary;    ///< what the CLI prints
  bool interrupted = false;  ///< a trainer was stopped by a signal: rerun the same command to resume
};

/// Runs the experiment (file comment). ConfigError / DataError name the spec's file:line:key or the
/// run folder for bad specs, unknown scales or methods, overrides of the runner's keys, a DIR made by
/// another spec, and everything the trainers and the evaluator refuse.
ExperimentRunResult run_experiment(const ExperimentRunOptions& options);

}  // namespace phonemenet
