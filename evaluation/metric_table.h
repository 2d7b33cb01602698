#pragma once
/// The metric table: every number `evaluate` and `experiment run` report, described once.
///
/// An entry names a metric (its results.json key), how it is shown (title, unit kind, which way is
/// better), whether it needs K > 1 samples, how the test set pools it, where its per-utterance value
/// lives in results.json, and in which reports it appears. The evaluator's table.md / table.csv /
/// results.json / summary, its bootstrap intervals, the experiment table over seeds and the bar
/// plots (through the `metrics` list of the experiment's results.json) all read this table; none
/// lists metrics of its own.
///
/// Adding a metric is one entry and its function (`compute`, the utterance's value from the ground
/// truth and the predictions):
///
///   MetricDef d;
///   d.key = d.title = d.csv = d.experiment = "MaxVE";
///   d.unit = MetricUnit::kLength;  d.pooling = MetricPooling::kSequences;  d.per_sequence = "MaxVE";
///   d.shown = kMetricEvalTable | kMetricCsv | kMetricJson | kMetricInterval | kMetricExperiment;
///   d.compute = [](const torch::Tensor& gt, const torch::Tensor& preds, const MetricRegions&) { ... };
///   add_metric(d);
///
/// An added metric's per-utterance value is kept in SequenceMetrics::extra[key] (the frame sum for
/// kFrames, the value for kSequences) and reduced like the built-ins. The built-in metrics
/// (metrics.h, lipsync.h) are computed in one pass by sequence_metrics() / sequence_lipsync(); their
/// entries read those results through `value`, `sum` and `lip_piece`.
#include <nlohmann/json.hpp>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "evaluation/lipsync.h"
#include "evaluation/metrics.h"
#include "evaluation/statistics.h"

namespace phonemenet {

struct MethodResult;

/// The unit a metric is reported in, scaled from the rig's unit (mm when the rig declares its scale).
enum class MetricUnit {
  kLength,        ///< a length (mm)
  kArea,          ///< a squared length (mm²)
  kLipError,      ///< the per-frame lip error: squared (mm²) with LipError::kMaxSquared, else a length
  kShare,         ///< a share 0–1 (results.json, table.csv), shown as % in the markdown tables
  kRatio,         ///< dimensionless
  kMilliseconds,  ///< a time in ms
};

enum class MetricBetter { kLower, kHigher, kClosestToZero, kNone };

/// How the test set reduces the per-utterance values.
enum class MetricPooling {
  kFrames,     ///< frame metric: Σ frame sums / Σ frames (or the mean of per-utterance means, Averaging)
  kSequences,  ///< the mean of the utterances' values (those that are finite)
  kSpans,      ///< lip sync: Σ over utterances of the span numerators / Σ spans (lip_piece)
  kSummary,    ///< a statistic of the utterances' values that is no ratio (a percentile): no interval
};

/// Where a metric appears (MetricDef::shown, a bit set).
enum MetricShown : unsigned {
  kMetricEvalTable = 1u << 0,      ///< a column of evaluate's main table.md table
  kMetricLipTable = 1u << 1,       ///< a column of evaluate's lip-sync table
  kMetricCsv = 1u << 2,            ///< a column of evaluate's table.csv
  kMetricJson = 1u << 3,           ///< a value in evaluate's results.json
  kMetricInterval = 1u << 4,       ///< a 95 % bootstrap interval (results.json intervals_95)
  kMetricIntervalTable = 1u << 5,  ///< a column of table.md's interval table
  kMetricSummary = 1u << 6,        ///< a key number the CLI prints
  kMetricExperiment = 1u << 7,     ///< a column of the experiment table over seeds (and its bar plot)
  kMetricView = 1u << 8,           ///< a number on view/'s panels (per utterance)
};

struct MetricDef {
  std::string key;         ///< results.json: methods.NAME.KEY (or methods.NAME.lipsync.KEY)
  std::string title;       ///< column title ("MVE", "Closure", "Width (× GT)")
  std::string csv;         ///< table.csv column stem; the unit suffix (_mm, _mm2) is added
  std::string experiment;  ///< the experiment table's key ("" = not there unless shown says so: then key)
  MetricUnit unit = MetricUnit::kLength;
  MetricBetter better = MetricBetter::kLower;
  bool stochastic = false;  ///< needs K > 1 samples: null / N/A for deterministic methods
  bool lipsync = false;     ///< lives under "lipsync" (needs the rig's lip-sync vertex sets)
  MetricPooling pooling = MetricPooling::kFrames;
  /// The utterance's value below per_sequence.ID (or per_sequence.ID.lipsync): a frame mean for
  /// kFrames, the value for kSequences, the span list for kSpans. "" = no per-utterance value.
  std::string per_sequence;
  std::string note;   ///< what the reader must know (FDD's sign), for the table's legend
  std::string range;  ///< lip table: shown as "KEY – RANGE" (the lag's 25th–75th percentile)
  unsigned shown = 0;

  /// The method's test-set value in rig units (NaN = undefined). nullptr: reduced from the
  /// utterances' `sum` (or extra[key]) by `pooling`.
  double (*value)(const MethodResult&) = nullptr;
  /// The utterance's frame sum (kFrames) or value (kSequences), in rig units. nullptr: extra[key].
  double (*sum)(const SequenceMetrics&) = nullptr;
  /// kSpans: the utterance's numerator and denominator (spans) under the threshold τ.
  void (*lip_piece)(const SequenceLipSync&, double tau, double& num, double& den) = nullptr;
  /// kSpans in results.json (the experiment's rebuild): the same from per_sequence.ID.lipsync.
  void (*json_piece)(const nlohmann::json& lipsync, double tau, double& num, double& den) = nullptr;
  /// An added metric's function: the utterance's frame sum (kFrames) or value (kSequences) from the
  /// ground truth [T, V*3] and the K predictions [K, T, V*3] (both truncated to the same T, float32,
  /// unmeasured frames left out). nullptr for the built-ins (sequence_metrics computes them).
  double (*compute)(const torch::Tensor& gt, const torch::Tensor& preds,
                    const MetricRegions& regions) = nullptr;
};

/// Every metric, in report order (the built-ins, then those add_metric added).
const std::vector<MetricDef>& metric_table();
/// The entry of `key`; nullptr when there is none.
const MetricDef* find_metric(const std::string& key);
/// Adds a metric at the end of the table. ConfigError when its key (or experiment key) is taken, it
/// has neither `compute` nor `value`, or a kFrames / kSequences metric has neither `sum` nor `compute`.
void add_metric(const MetricDef& def);
/// Removes a metric add_metric added (built-ins cannot be removed: ConfigError).
void remove_metric(const std::string& key);
/// The metrics shown in `where`, in table order.
std::vector<const MetricDef*> metrics_shown(unsigned where);

/// The experiment table's key of a metric (MetricDef::experiment, else key).
std::string experiment_key(const MetricDef& def);
/// "length" | "area" | "lip_error" | "share" | "ratio" | "ms"; "lower" | "higher" | "closest_to_zero" |
/// "none".
std::string metric_unit_name(MetricUnit u);
std::string metric_better_name(MetricBetter b);

/// The utterance's per_sequence value (frame mean for kFrames, value for kSequences; NaN otherwise).
double metric_sequence_value(const MetricDef& def, const SequenceMetrics& s);
/// The method's test-set value in rig units (def.value, else the reduction of the utterances).
double metric_value(const MetricDef& def, const MethodResult& m, Averaging averaging);
/// Whether the method has the metric at all (stochastic metrics need K > 1; lip sync needs its sets).
bool metric_applies(const MetricDef& def, const MethodResult& m);

/// The report scale of a metric unit: the factor from rig units and the unit's name.
struct MetricScale {
  double factor = 1;
  std::string name;  ///< "mm", "mm²", "%", "ms", "" (dimensionless)
};
/// `length_name`: the report's length unit ("mm", the rig's unit, "rig units"); `mm_per_unit` 0 keeps
/// rig units. `percent`: shares as % (markdown) or as 0–1 (csv, json).
MetricScale metric_scale(MetricUnit u, LipError lip, double mm_per_unit, const std::string& length_name,
                         bool percent);

/// The 95 % percentile-bootstrap intervals (2000 resamples, seeded by options.seed and the method's
/// name) of every kMetricInterval metric the method has, over its utterances, in rig units, keyed by
/// MetricDef::key: each metric as the ratio of per-utterance pieces, reduced as the table reduces it.
std::map<std::string, Interval> metric_intervals(const MethodResult& m, const MetricOptions& options);

/// The experiment's results.json `metrics`: [{key, title, unit, unit_kind, better, stochastic}] of the
/// experiment table's metrics, in table order (the bar plots read it).
nlohmann::json experiment_metrics_json(const std::string& length_name, LipError lip);

}  // namespace phonemenet
