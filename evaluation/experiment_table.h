#pragma once
/// The experiment table (`phonemenet experiment run`, experiment_runner.h): every method's metrics
/// over seeds and test utterances, from the per-seed evaluations' results.json. Numbers in (JSON),
/// numbers and text out; nothing here trains or reads files.
///
/// Per method and metric (the metric table's kMetricExperiment entries, metric_table.h: MVE, LVE,
/// FDD, Div, MEE, CE, closure, opening r):
///   - the value of each seed (results.json's method value, in the rig's units);
///   - mean ± sample std over seeds (statistics.h seed_spread);
///   - a 95 % percentile-bootstrap interval over the test utterances, every seed's measurement of an
///     utterance kept together (RatioSamples [seeds][utterances]);
///   - against the reference method (the full model): the paired bootstrap of method − reference on
///     the same utterances and seeds, its interval, p and whether the interval excludes 0.
///
/// Each metric is rebuilt per utterance as the evaluation reduces it (pooled frames: Σ value·T / Σ T;
/// per-sequence averaging and FDD, Div, opening r: Σ value / count; closure: Σ closed spans / Σ spans,
/// with the seed's τ), and checked against the method value of results.json: a mismatch beyond 1e-6
/// (relative) is a DataError, since the interval would then describe another number.
#include <nlohmann/json.hpp>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "evaluation/metrics.h"
#include "evaluation/statistics.h"

namespace phonemenet {

/// One seed's evaluation: its seed and its results.json (evaluator.h results_json).
struct SeedEvaluation {
  int64_t seed = 0;
  nlohmann::json results;
  std::string file;  ///< where it came from, for messages
};

struct MetricSummary {
  std::vector<double> per_seed;  ///< in table units (mm, mm², %); NaN where undefined
  SeedSpread spread;
  Interval interval;              ///< 95 % bootstrap over utterances, seeds pooled
  bool compared = false;          ///< a paired comparison with the reference was made
  PairedComparison vs_reference;  ///< this − reference, table units
};

struct MethodSummary {
  std::string name;
  bool deterministic = true;
  std::map<std::string, MetricSummary> metrics;  ///< only the metrics this method has
};

struct ExperimentTable {
  std::vector<int64_t> seeds;
  std::string reference;  ///< the method the paired comparisons are made against
  int64_t utterances = 0;
  std::string units;       ///< "mm" when the rig declares its scale, else the rig's unit or ""
  double mm_per_unit = 0;  ///< 0: values stay in rig units
  LipError lip_error = LipError::kMaxSquared;  ///< the seeds' protocol: the lip error's unit
  int64_t resamples = 2000;
  std::vector<MethodSummary> methods;  ///< in the requested order

  const MethodSummary* find(const std::string& name) const;
};

/// Aggregates the seeds (file comment). DataError naming the file when the seeds' methods or test
/// utterances differ, a value is non-finite where the method defines it, or a rebuilt value does not
/// match results.json; ConfigError when the reference method is missing.
/// `order`: the methods' row order (names not listed follow in the first seed's order).
ExperimentTable aggregate_seeds(const std::vector<SeedEvaluation>& seeds, const std::string& reference,
                                const std::vector<std::string>& order = {}, int64_t resamples = 2000,
                                uint64_t seed = 0);

/// table.md body: the Table 2 layout (mean ± std over seeds, † = significantly different from the
/// reference), the bootstrap intervals, the paired comparisons and the per-seed values.
std::string experiment_table_markdown(const ExperimentTable& t);
/// table.csv: one row per method and metric.
std::string experiment_table_csv(const ExperimentTable& t);
/// results.json's "methods" object.
nlohmann::json experiment_table_json(const ExperimentTable& t);

}  // namespace phonemenet
