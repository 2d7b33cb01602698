// The metric table (metric_table.h): the built-in entries, the registry, the generic reductions.
#include "evaluation/metric_table.h"

#include <cmath>
#include <limits>

#include "evaluation/evaluator.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/registry.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

namespace metric_table_detail {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr unsigned kMain = kMetricEvalTable | kMetricCsv | kMetricJson | kMetricSummary;

/// A closure span counts when its minimum gap is at most τ.
void closure_piece(const SequenceLipSync& q, double tau, double& num, double& den) {
  double c = 0;
  for (double g : q.min_gap) c += g <= tau ? 1 : 0;
  num = c;
  den = static_cast<double>(q.min_gap.size());
}

void gap_piece(const SequenceLipSync& q, double tau, double& num, double& den) {
  (void)tau;
  double e = 0;
  for (size_t b = 0; b < q.min_gap.size(); ++b) e += std::abs(q.min_gap[b] - q.min_gap_gt[b]);
  num = e;
  den = static_cast<double>(q.min_gap.size());
}

void closure_json_piece(const nlohmann::json& l, double tau, double& num, double& den) {
  num = den = 0;
  for (const auto& g : l.value("min_gap", nlohmann::json::array())) {
    num += g.get<double>() <= tau ? 1.0 : 0.0;
    den += 1;
  }
}

MetricDef frame_metric(const char* key, MetricUnit unit, bool stochastic, unsigned shown,
                       double (*value)(const MethodResult&), double (*sum)(const SequenceMetrics&)) {
  MetricDef d;
  d.key = d.title = d.csv = key;
  d.unit = unit;
  d.stochastic = stochastic;
  d.pooling = MetricPooling::kFrames;
  d.per_sequence = key;
  d.shown = shown;
  d.value = value;
  d.sum = sum;
  return d;
}

MetricDef lip_metric(const char* key, const char* title, const char* csv, MetricUnit unit,
                     MetricBetter better, MetricPooling pooling, unsigned shown,
                     double (*value)(const MethodResult&)) {
  MetricDef d;
  d.key = key;
  d.title = title;
  d.csv = csv;
  d.unit = unit;
  d.better = better;
  d.lipsync = true;
  d.pooling = pooling;
  d.shown = shown | kMetricJson;
  d.value = value;
  return d;
}

std::vector<MetricDef> builtin_metrics() {
  using U = MetricUnit;
  using B = MetricBetter;
  using P = MetricPooling;
  std::vector<MetricDef> t;
  const unsigned framed = kMain | kMetricInterval | kMetricExperiment;
  t.push_back(frame_metric(
      "MVE", U::kLength, false, framed | kMetricIntervalTable | kMetricView,
      [](const MethodResult& m) { return m.metrics.MVE; },
      [](const SequenceMetrics& s) { return s.mve_sum; }));
  t.push_back(frame_metric(
      "LVE", U::kLipError, false, framed | kMetricIntervalTable | kMetricView,
      [](const MethodResult& m) { return m.metrics.LVE; },
      [](const SequenceMetrics& s) { return s.lve_sum; }));
  {
    MetricDef d = frame_metric(
        "FDD", U::kArea, false, framed, [](const MethodResult& m) { return m.metrics.FDD; },
        [](const SequenceMetrics& s) { return s.fdd; });
    d.pooling = P::kSequences;
    d.better = B::kClosestToZero;
    d.note = "signed (GT − prediction; positive = less upper-face motion than GT)";
    t.push_back(d);
  }
  {
    MetricDef d = frame_metric(
        "Div", U::kLength, true, kMain | kMetricExperiment,
        [](const MethodResult& m) { return m.metrics.Div; }, [](const SequenceMetrics& s) { return s.div; });
    d.pooling = P::kSequences;
    d.better = B::kHigher;
    t.push_back(d);
  }
  t.push_back(frame_metric(
      "MEE", U::kLipError, true, framed, [](const MethodResult& m) { return m.metrics.MEE; },
      [](const SequenceMetrics& s) { return s.mee_sum; }));
  t.push_back(frame_metric(
      "CE", U::kLipError, true, framed, [](const MethodResult& m) { return m.metrics.CE; },
      [](const SequenceMetrics& s) { return s.ce_sum; }));
  {
    MetricDef d = frame_metric(
        "FDD_abs", U::kArea, false, kMetricCsv | kMetricJson,
        [](const MethodResult& m) { return m.metrics.FDD_abs; }, nullptr);
    d.pooling = P::kSequences;
    d.per_sequence.clear();  // |FDD| of an utterance is |per_sequence.FDD|
    d.better = B::kLower;
    t.push_back(d);
  }
  {
    MetricDef d = frame_metric(
        "DivAll", U::kLength, true, kMetricCsv | kMetricJson,
        [](const MethodResult& m) { return m.metrics.DivAll; },
        [](const SequenceMetrics& s) { return s.div_all; });
    d.pooling = P::kSequences;
    d.better = B::kHigher;
    t.push_back(d);
  }
  {
    MetricDef d = frame_metric(
        "DivStyles", U::kLength, false, kMetricJson, [](const MethodResult& m) { return m.DivStyles; },
        nullptr);
    d.pooling = P::kSequences;
    d.per_sequence.clear();
    d.better = B::kHigher;
    t.push_back(d);
  }
  {
    MetricDef d = lip_metric("closure_rate", "Closure", "closure_rate", U::kShare, B::kHigher, P::kSpans,
                             kMetricLipTable | kMetricCsv | kMetricInterval | kMetricIntervalTable |
                                 kMetricSummary | kMetricExperiment,
                             [](const MethodResult& m) { return m.lipsync.closure_rate; });
    d.experiment = "closure";
    d.per_sequence = "min_gap";
    d.lip_piece = closure_piece;
    d.json_piece = closure_json_piece;
    t.push_back(d);
  }
  {
    MetricDef d = lip_metric("gap_mae", "Gap err", "gap_err", U::kLength, B::kLower, P::kSpans,
                             kMetricLipTable | kMetricCsv | kMetricInterval,
                             [](const MethodResult& m) { return m.lipsync.gap_mae; });
    d.lip_piece = gap_piece;
    t.push_back(d);
  }
  {
    MetricDef d = lip_metric("correlation", "Opening r", "opening_r", U::kRatio, B::kHigher, P::kSequences,
                             kMetricLipTable | kMetricCsv | kMetricExperiment,
                             [](const MethodResult& m) { return m.lipsync.correlation; });
    d.experiment = "opening_r";
    d.per_sequence = "correlation";
    t.push_back(d);
  }
  t.push_back(lip_metric("lag_median_ms", "Lag median", "lag_median_ms", U::kMilliseconds, B::kClosestToZero,
                         P::kSummary, kMetricLipTable | kMetricCsv | kMetricSummary,
                         [](const MethodResult& m) { return m.lipsync.lag_median_ms; }));
  {
    MetricDef d =
        lip_metric("lag_p25_ms", "Lag 25–75 %", "lag_p25_ms", U::kMilliseconds, B::kNone, P::kSummary,
                   kMetricLipTable | kMetricCsv, [](const MethodResult& m) { return m.lipsync.lag_p25_ms; });
    d.range = "lag_p75_ms";
    t.push_back(d);
  }
  t.push_back(lip_metric("lag_p75_ms", "Lag 75th percentile", "lag_p75_ms", U::kMilliseconds, B::kNone,
                         P::kSummary, kMetricCsv,
                         [](const MethodResult& m) { return m.lipsync.lag_p75_ms; }));
  t.push_back(lip_metric("lag_mean_abs_ms", "Lag mean |·|", "lag_mean_abs_ms", U::kMilliseconds, B::kLower,
                         P::kSummary, 0, [](const MethodResult& m) { return m.lipsync.lag_mean_abs_ms; }));
  t.push_back(lip_metric("width_ratio", "Width (× GT)", "width_ratio", U::kRatio, B::kNone, P::kSummary,
                         kMetricLipTable | kMetricCsv,
                         [](const MethodResult& m) { return m.lipsync.width_ratio; }));
  t.push_back(lip_metric("narrowing", "Narrowing", "narrowing", U::kShare, B::kNone, P::kSummary,
                         kMetricLipTable | kMetricCsv,
                         [](const MethodResult& m) { return m.lipsync.narrowing; }));
  t.push_back(lip_metric("pass_through", "Pass-through", "pass_through", U::kShare, B::kLower, P::kSummary,
                         kMetricLipTable | kMetricCsv,
                         [](const MethodResult& m) { return m.lipsync.pass_through; }));
  return t;
}

Registry<MetricDef>& table() {
  static Registry<MetricDef> t(
      builtin_metrics, [](const MetricDef& d) { return d.key; }, "metric");
  return t;
}

}  // namespace metric_table_detail

const std::vector<MetricDef>& metric_table() {
  return metric_table_detail::table().all();
}

const MetricDef* find_metric(const std::string& key) {
  return metric_table_detail::table().find(key);
}

std::string experiment_key(const MetricDef& def) {
  return def.experiment.empty() ? def.key : def.experiment;
}

void add_metric(const MetricDef& def) {
  if (def.key.empty()) throw ConfigError("add_metric: the metric has no key");
  for (const auto& d : metric_table())
    if (experiment_key(d) == experiment_key(def))
      throw ConfigError("add_metric: the experiment table has a metric " + quote(experiment_key(def)) +
                        " already");
  if (!def.compute && !def.value)
    throw ConfigError("add_metric: metric " + quote(def.key) + " has neither a compute nor a value function");
  const bool ratio = def.pooling == MetricPooling::kFrames || def.pooling == MetricPooling::kSequences;
  if (ratio && !def.compute && !def.sum)
    throw ConfigError("add_metric: metric " + quote(def.key) +
                      " pools over frames or utterances but has neither compute nor sum");
  if (def.pooling == MetricPooling::kSpans && !def.lip_piece)
    throw ConfigError("add_metric: metric " + quote(def.key) + " pools over spans but has no lip_piece");
  if (def.lipsync && def.compute)
    throw ConfigError("add_metric: metric " + quote(def.key) +
                      ": a lip-sync metric is computed from the lip curves (lipsync.h), not by compute; "
                      "give it value and lip_piece, or lipsync: false");
  if ((def.shown & (kMetricExperiment | kMetricInterval)) && def.per_sequence.empty() &&
      def.pooling != MetricPooling::kSpans)
    throw ConfigError("add_metric: metric " + quote(def.key) +
                      " is resampled (experiment table or intervals) but names no per_sequence key");
  metric_table_detail::table().add(def);
}

void remove_metric(const std::string& key) {
  metric_table_detail::table().remove(key);
}

std::vector<const MetricDef*> metrics_shown(unsigned where) {
  std::vector<const MetricDef*> out;
  for (const auto& d : metric_table())
    if ((d.shown & where) != 0) out.push_back(&d);
  return out;
}

std::string metric_unit_name(MetricUnit u) {
  switch (u) {
    case MetricUnit::kLength:
      return "length";
    case MetricUnit::kArea:
      return "area";
    case MetricUnit::kLipError:
      return "lip_error";
    case MetricUnit::kShare:
      return "share";
    case MetricUnit::kRatio:
      return "ratio";
    case MetricUnit::kMilliseconds:
      return "ms";
  }
  return "ratio";
}

std::string metric_better_name(MetricBetter b) {
  switch (b) {
    case MetricBetter::kLower:
      return "lower";
    case MetricBetter::kHigher:
      return "higher";
    case MetricBetter::kClosestToZero:
      return "closest_to_zero";
    case MetricBetter::kNone:
      return "none";
  }
  return "none";
}

namespace metric_table_detail {

/// The utterance's frame sum / value: the built-in's accessor or the added metric's extra[key].
double sequence_sum(const MetricDef& def, const SequenceMetrics& s) {
  if (def.sum) return def.sum(s);
  const auto it = s.extra.find(def.key);
  return it == s.extra.end() ? kNaN : it->second;
}

}  // namespace metric_table_detail

double metric_sequence_value(const MetricDef& def, const SequenceMetrics& s) {
  const double v = metric_table_detail::sequence_sum(def, s);
  if (def.pooling == MetricPooling::kFrames) return v / static_cast<double>(s.frames);
  if (def.pooling == MetricPooling::kSequences) return v;
  return metric_table_detail::kNaN;
}

bool metric_applies(const MetricDef& def, const MethodResult& m) {
  return !(def.stochastic && m.deterministic);
}

double metric_value(const MetricDef& def, const MethodResult& m, Averaging averaging) {
  using metric_table_detail::kNaN;
  if (def.value) return def.value(m);
  if (!metric_applies(def, m) || m.sequences.empty()) return kNaN;
  double num = 0, den = 0;
  for (const auto& s : m.sequences) {
    const double v = metric_table_detail::sequence_sum(def, s);
    if (def.pooling == MetricPooling::kFrames) {
      const bool pooled = averaging == Averaging::kPooledFrames;
      num += pooled ? v : v / static_cast<double>(s.frames);
      den += pooled ? static_cast<double>(s.frames) : 1.0;
    } else if (std::isfinite(v)) {
      num += v;
      den += 1;
    }
  }
  return den > 0 ? num / den : kNaN;
}

MetricScale metric_scale(MetricUnit u, LipError lip, double mm_per_unit, const std::string& length_name,
                         bool percent) {
  const double L = mm_per_unit > 0 ? mm_per_unit : 1.0;
  MetricScale s;
  if (u == MetricUnit::kLipError) u = lip == LipError::kMaxSquared ? MetricUnit::kArea : MetricUnit::kLength;
  switch (u) {
    case MetricUnit::kLength:
      s = {L, length_name};
      break;
    case MetricUnit::kArea:
      s = {L * L, length_name + "²"};
      break;
    case MetricUnit::kShare:
      s = percent ? MetricScale{100, "%"} : MetricScale{1, ""};
      break;
    case MetricUnit::kMilliseconds:
      s = {1, "ms"};
      break;
    default:
      s = {1, ""};
      break;
  }
  return s;
}

std::map<std::string, Interval> metric_intervals(const MethodResult& mr, const MetricOptions& metrics) {
  constexpr int64_t kResamples = 2000;
  const uint64_t seed = derive_seed(metrics.seed, {fnv1a_64(mr.name), fnv1a_64("bootstrap")});
  const bool pooled = metrics.averaging == Averaging::kPooledFrames;
  const bool lipsync = !mr.lipsync_sequences.empty() && std::isfinite(mr.lipsync.tau);
  std::map<std::string, Interval> out;
  for (const MetricDef* d : metrics_shown(kMetricInterval)) {
    if (!metric_applies(*d, mr) || (d->lipsync && !lipsync)) continue;
    RatioSamples x;
    x.num.resize(1);
    x.den.resize(1);
    if (d->pooling == MetricPooling::kSpans) {
      for (const auto& q : mr.lipsync_sequences) {
        double n = 0, e = 0;
        d->lip_piece(q, mr.lipsync.tau, n, e);
        x.num[0].push_back(n);
        x.den[0].push_back(e);
      }
    } else if (d->pooling == MetricPooling::kFrames) {
      for (const auto& q : mr.sequences) {
        const double T = static_cast<double>(q.frames), v = metric_table_detail::sequence_sum(*d, q);
        x.num[0].push_back(pooled ? v : v / T);
        x.den[0].push_back(pooled ? T : 1.0);
      }
    } else if (d->pooling == MetricPooling::kSequences) {
      for (const auto& q : mr.sequences) {
        const double v = metric_table_detail::sequence_sum(*d, q);
        x.num[0].push_back(v);
        x.den[0].push_back(1.0);
      }
    } else {
      continue;  // a percentile has no ratio to resample
    }
    out[d->key] = bootstrap_interval(x, kResamples, seed);
  }
  return out;
}

nlohmann::json experiment_metrics_json(const std::string& length_name, LipError lip) {
  nlohmann::json out = nlohmann::json::array();
  for (const MetricDef* d : metrics_shown(kMetricExperiment)) {
    const MetricScale s = metric_scale(d->unit, lip, 1.0, length_name, true);
    out.push_back({{"key", experiment_key(*d)},
                   {"title", d->title},
                   {"unit", s.name},
                   {"unit_kind", metric_unit_name(d->unit)},
                   {"better", metric_better_name(d->better)},
                   {"stochastic", d->stochastic}});
  }
  return out;
}

}  // namespace phonemenet
