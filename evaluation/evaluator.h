#pragma once
/// `phonemenet evaluate`: scores methods on the test split and writes the reports.
///
///   EvaluateOptions o;  o.out = "eval/";  o.methods = {{"mine", "preds/mine"}};
///   EvaluationResult r = evaluate(load_experiment("experiments/quickstart.yaml", {}), o);
///
/// Protocol: the prepared corpus (cached) of the config, its test split grouped into utterances
/// (methods.h), phone durations from the alignments (or TTS with durations_tts), K samples per
/// utterance for stochastic methods (deterministic ones give one), metrics as in metrics.h.
/// Streaming: one utterance at a time: its ground truth is expanded, every method predicts and is
/// scored, and only the per-sequence numbers (plus the curves of the few plotted sequences) are
/// kept, so the test set's vertices are never all in memory.
///
/// Reports in `out`: table.md (Table 2 layout: methods × MVE, LVE, FDD, Div, MEE, CE; N/A for
/// deterministic methods; best value bold; units; then the lip-sync table of lipsync.h with GT as
/// its first row), table.csv, results.json
/// ({"methods": {NAME: {"MVE", "LVE", "FDD", "Div", "MEE", "CE", ..., "per_sequence": {...}}}}),
/// and PNG plots (lve_per_frame.png, lip_opening.png; plots.json holds their data; matplotlib
/// through /usr/bin/python3; skipped with a warning in results.json when unavailable).
#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "evaluation/lipsync.h"
#include "evaluation/methods.h"
#include "evaluation/metrics.h"
#include "evaluation/statistics.h"
#include "phonemenet/config/experiment.h"

namespace phonemenet {

/// Builds the Methods (table rows) of `--run DIR`: the run itself, plus any diagnostic variants the
/// caller asked for. The evaluator does not know how a run is loaded: the caller (CLI) passes the
/// factory; nullptr means runs are not available.
using RunMethodFactory =
    std::function<std::vector<std::unique_ptr<Method>>(const std::string& run_dir, const EvalSpace& space)>;

struct EvaluateOptions {
  std::string out;                                           ///< report folder (created)
  std::vector<std::string> runs;                             ///< trained runs (--run DIR)
  std::vector<std::pair<std::string, std::string>> methods;  ///< external NAME=PRED_DIR (--method)
  bool baselines = true;                                     ///< include zero and phoneme_mean
  /// With the baselines, also phoneme_mean_unstressed (stress ignored; `evaluate --diagnose`).
  bool unstressed_mean = false;
  int64_t samples = 10;        ///< K for stochastic in-repo methods
  std::string export_gt;       ///< write the ground truth here ("" = no)
  bool durations_tts = false;  ///< drive methods with TTS durations
  /// The latent the run factory's PhonemeNet runs draw (GenerateOptions::latent: posterior | prior |
  /// mean); recorded in results.json's protocol and table.md, the factory applies it.
  std::string latent = "posterior";
  int64_t frame_tolerance = -1;  ///< external frames short of GT; -1 = data.frame_tolerance
  MetricOptions metrics;
  /// Also compute the Diversity across subject conditions (FaceDiffuser) for methods that can be
  /// conditioned on other subjects (Method::conditions()).
  bool diversity_styles = false;
  std::string lip_region = "lips", upper_region = "upper_face";
  int64_t plot_sequences = 3;  ///< sequences in the per-frame LVE / lip-opening plots (0 = no plots)
  /// OUT/view/: the first test utterance as GT and every method made it, for `phonemenet view OUT`
  /// (the rig's .glb, each one's ARKit weights, phones, speech and per-utterance MVE / LVE).
  bool view = true;
  std::string python = "/usr/bin/python3";
  RunMethodFactory run_factory;
  /// Lip-sync metrics (lipsync.h): bilabial padding, lag range, τ's fraction (fps: the corpus').
  LipSyncOptions lipsync;
};

struct MethodResult {
  std::string name, source;
  bool deterministic = true;
  MethodMetrics metrics;
  std::vector<SequenceMetrics> sequences;  ///< per test utterance (lve_per_frame kept only for plotted ones)
  /// Diversity across subject conditions: per sequence, and the mean (NaN when not computed).
  std::vector<double> div_styles;
  double DivStyles = std::numeric_limits<double>::quiet_NaN();
  /// Lip-sync per test utterance (sample 0) and over the test set (empty / NaN when the rig has no
  /// usable lip-sync sets: EvaluationResult::lipsync_warning says why).
  std::vector<SequenceLipSync> lipsync_sequences;
  LipSyncMetrics lipsync;
  /// 95 % percentile-bootstrap intervals over the test utterances (statistics.h; 2000 resamples,
  /// seeded by --seed and the method's name), by metric: MVE, LVE, FDD, and MEE, CE for stochastic
  /// methods; closure_rate, gap_mae when lip sync was measured. In the rig's units like the values.
  std::map<std::string, Interval> intervals;
  /// What the method measured beside the metrics (Method::diagnostics: a PhonemeNet run's code
  /// accuracy), null when nothing.
  nlohmann::json diagnostics;
};

struct EvaluationResult {
  std::vector<MethodResult> methods;
  int64_t sequences = 0, frames = 0;
  int64_t masked_frames = 0;  ///< ground-truth frames left out of the metrics (unmeasured, Sample::valid)
  std::string units;          ///< the rig's length unit ("" when unknown)
  double mm_per_unit = 0;     ///< 0 when unknown (reports then stay in rig units)
  double seconds = 0;
  // Protocol, for the reports.
  MetricOptions metrics;
  std::string corpus;                    ///< data.root
  std::string durations = "alignments";  ///< or "TTS (flite G2P)"
  std::string latent = "posterior";      ///< EvaluateOptions::latent
  int fps = 30;
  nlohmann::json summary;  ///< what the CLI prints (paths, methods, key numbers)
  // Lip sync: the protocol and the ground truth scored against itself (the sanity row).
  LipSyncOptions lipsync_options;
  std::string lipsync_source;   ///< which vertex sets (declared by the rig or derived)
  std::string lipsync_warning;  ///< non-empty when the lip-sync metrics were not computed
  std::vector<SequenceLipSync> gt_lipsync_sequences;
  LipSyncMetrics gt_lipsync;
  double median_open_gap = std::numeric_limits<double>::quiet_NaN();  ///< GT, rig units
  double neutral_gap = std::numeric_limits<double>::quiet_NaN();      ///< template, rig units
  double closed_gap = std::numeric_limits<double>::quiet_NaN();       ///< median GT bilabial minimum
};

/// Runs the whole evaluation and writes the reports (see the file comment). Throws DataError /
/// ConfigError (one message naming the file) for bad external predictions, K that does not split
/// into the paired Diversity's halves, an empty test split, or duplicate method names.
EvaluationResult evaluate(const ExperimentConfig& config, const EvaluateOptions& options);

/// Report writers (exposed for tests): table.md text, table.csv text, results.json.
std::string results_table_markdown(const EvaluationResult& r);
std::string results_table_csv(const EvaluationResult& r);
nlohmann::json results_json(const EvaluationResult& r);

}  // namespace phonemenet
