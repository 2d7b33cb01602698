// The experiment table: seeds × utterances → mean ± std, intervals, paired comparisons
// (experiment_table.h).
#include "evaluation/experiment_table.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <set>
#include <sstream>
#include <utility>

#include "evaluation/metric_table.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

namespace experiment_table_detail {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double number(const nlohmann::json& j, const std::string& key) {
  if (!j.contains(key) || j[key].is_null()) return kNaN;
  if (!j[key].is_number()) return kNaN;
  return j[key].get<double>();
}

/// One metric of one method in one seed: the per-utterance numerators/denominators (utterance order
/// = `ids`) and the method value results.json reports.
struct SeedMetric {
  std::vector<double> num, den;
  double reported = kNaN;
};

/// The per-utterance ratio pieces of `metric` (experiment_table.h file comment), rebuilt from
/// results.json by the metric's pooling; `defined` false when the method does not have it
/// (deterministic methods: Div, MEE, CE; no lip sync).
SeedMetric seed_metric(const nlohmann::json& method, const MetricDef& def,
                       const std::vector<std::string>& ids, bool pooled, double tau, bool& defined) {
  SeedMetric m;
  const nlohmann::json& per = method.at("per_sequence");
  if (def.lipsync) {
    if (!method.contains("lipsync") || !method["lipsync"].is_object() || !std::isfinite(tau)) {
      defined = false;
      return m;
    }
    m.reported = number(method["lipsync"], def.key);
  } else {
    m.reported = number(method, def.key);
  }
  defined = std::isfinite(m.reported);
  if (!defined) return m;
  for (const auto& id : ids) {
    const nlohmann::json& q = per.at(id);
    const nlohmann::json* at = &q;
    if (def.lipsync) at = q.contains("lipsync") ? &q["lipsync"] : nullptr;
    double n = 0, d = 0;
    if (at == nullptr) {
      // no lip-sync record for this utterance: it adds nothing
    } else if (def.pooling == MetricPooling::kSpans) {
      def.json_piece(*at, tau, n, d);
    } else if (def.pooling == MetricPooling::kSequences) {
      if (const double v = number(*at, def.per_sequence); std::isfinite(v)) {
        n = v;
        d = 1;
      }
    } else {
      const double v = number(*at, def.per_sequence), T = number(q, "frames");
      n = pooled ? v * T : v;
      d = pooled ? T : 1.0;
      if (!std::isfinite(n)) n = kNaN;  // a NaN frame metric is an error below
    }
    m.num.push_back(n);
    m.den.push_back(d);
  }
  return m;
}

std::string fmt(double v, int digits = 4) {
  if (!std::isfinite(v)) return "N/A";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*g", digits, v);
  return buf;
}

/// "< 0.0005" when no resample crossed 0 (p is then below 1 / resamples), else 2 digits.
std::string p_text(double p, int64_t resamples) {
  if (std::isfinite(p) && p == 0) return "< " + fmt(1.0 / static_cast<double>(resamples), 2);
  return fmt(p, 2);
}

/// The experiment table's metrics (kMetricExperiment) that can be rebuilt per utterance.
std::vector<const MetricDef*> table_metrics() {
  std::vector<const MetricDef*> out;
  for (const MetricDef* d : metrics_shown(kMetricExperiment))
    if (d->pooling != MetricPooling::kSummary && !d->per_sequence.empty() &&
        (d->pooling != MetricPooling::kSpans || d->json_piece))
      out.push_back(d);
  return out;
}

/// " (mm)", " (mm²)", " (%)" or "" (dimensionless, or no unit known).
std::string unit_label(const MetricDef& d, const ExperimentTable& t) {
  const MetricScale s = metric_scale(d.unit, t.lip_error, 1.0, t.units, true);
  if (s.name.empty() || (s.name != "%" && t.units.empty())) return "";
  return " (" + s.name + ")";
}

}  // namespace experiment_table_detail

const MethodSummary* ExperimentTable::find(const std::string& name) const {
  for (const auto& m : methods)
    if (m.name == name) return &m;
  return nullptr;
}

ExperimentTable aggregate_seeds(const std::vector<SeedEvaluation>& seeds, const std::string& reference,
                                const std::vector<std::string>& order, int64_t resamples, uint64_t seed) {
  using namespace experiment_table_detail;
  if (seeds.empty()) throw DataError("experiment: no seed was evaluated");
  ExperimentTable t;
  t.reference = reference;
  t.resamples = resamples;
  const nlohmann::json& first = seeds.front().results;
  t.mm_per_unit = first.contains("units") ? number(first["units"], "mm_per_unit") : 0;
  if (!std::isfinite(t.mm_per_unit)) t.mm_per_unit = 0;
  t.units = t.mm_per_unit > 0 ? "mm" : first.value("/units/length"_json_pointer, std::string());
  t.lip_error = parse_lip_error(first.value("/protocol/lip_error"_json_pointer, std::string("max_squared")));
  std::vector<std::string> names, rest;
  for (const auto& [name, m] : first.at("methods").items()) rest.push_back(name);
  for (const auto& name : order)
    if (std::find(rest.begin(), rest.end(), name) != rest.end()) names.push_back(name);
  for (const auto& name : rest)
    if (std::find(names.begin(), names.end(), name) == names.end()) names.push_back(name);
  // The utterances: the first method's, in sorted order; every method and seed must have them all.
  std::vector<std::string> ids;
  for (const auto& [id, q] : first.at("methods").at(names.front()).at("per_sequence").items())
    ids.push_back(id);
  std::sort(ids.begin(), ids.end());
  t.utterances = static_cast<int64_t>(ids.size());
  for (const auto& s : seeds) {
    t.seeds.push_back(s.seed);
    const nlohmann::json& ms = s.results.at("methods");
    std::set<std::string> have;
    for (const auto& [name, m] : ms.items()) have.insert(name);
    if (have != std::set<std::string>(names.begin(), names.end()))
      throw DataError(s.file + ": its methods differ from " + seeds.front().file + "'s (" +
                      join(names, ", ") + "); every seed must evaluate the same methods");
    for (const auto& name : names) {
      const nlohmann::json& per = ms.at(name).at("per_sequence");
      if (static_cast<int64_t>(per.size()) != t.utterances)
        throw DataError(s.file + ": method " + quote(name) + " has " + std::to_string(per.size()) +
                        " test utterances, " + seeds.front().file + " has " + std::to_string(t.utterances));
      for (const auto& id : ids)
        if (!per.contains(id))
          throw DataError(s.file + ": method " + quote(name) + " has no test utterance " + quote(id) +
                          " (the seeds were evaluated on different test sets)");
    }
  }
  if (std::find(names.begin(), names.end(), reference) == names.end())
    throw ConfigError("experiment: the reference method " + quote(reference) +
                      " is not among the evaluated (" + join(names, ", ") + ")");

  // Per method and metric, the seeds' pieces.
  std::map<std::string, std::map<std::string, RatioSamples>> samples;
  for (const auto& name : names) {
    MethodSummary ms;
    ms.name = name;
    ms.deterministic = first["methods"][name].value("deterministic", true);
    for (const MetricDef* def : table_metrics()) {
      const std::string metric = experiment_key(*def);
      const double scale = metric_scale(def->unit, t.lip_error, t.mm_per_unit, "", true).factor;
      RatioSamples x;
      MetricSummary sum;
      bool all_defined = true, any_defined = false;
      for (const auto& s : seeds) {
        const nlohmann::json& r = s.results;
        const bool pooled = r.value("/protocol/averaging"_json_pointer, std::string("frames")) == "frames";
        const double tau = r.contains("lipsync") ? number(r["lipsync"], "tau") : kNaN;
        bool defined = false;
        SeedMetric sm = seed_metric(r["methods"][name], *def, ids, pooled, tau, defined);
        all_defined = all_defined && defined;
        any_defined = any_defined || defined;
        if (!defined) continue;
        for (size_t u = 0; u < ids.size(); ++u)
          if (!std::isfinite(sm.num[u]) || !std::isfinite(sm.den[u]))
            throw DataError(s.file + ": method " + quote(name) + ", utterance " + quote(ids[u]) + ": " +
                            metric + " is not a finite number");
        for (double& v : sm.num) v *= scale;
        RatioSamples one;
        one.num = {sm.num};
        one.den = {sm.den};
        const double rebuilt = ratio_statistic(one), reported = sm.reported * scale;
        if (std::abs(rebuilt - reported) > 1e-6 * std::max(1.0, std::abs(reported)))
          throw DataError(s.file + ": method " + quote(name) + ": " + metric +
                          " rebuilt from its utterances is " + fmt(rebuilt, 10) + ", the file says " +
                          fmt(reported, 10) +
                          " (the per-utterance values do not add up; was the file edited?)");
        x.num.push_back(sm.num);
        x.den.push_back(sm.den);
        sum.per_seed.push_back(reported);
      }
      if (!any_defined) continue;
      if (!all_defined)
        throw DataError("experiment: method " + quote(name) + " has " + metric +
                        " in some seeds and not in others; the seeds' evaluations differ in protocol");
      sum.spread = seed_spread(sum.per_seed);
      sum.interval = bootstrap_interval(x, resamples, derive_seed(seed, {fnv1a_64(name), fnv1a_64(metric)}));
      samples[name][metric] = std::move(x);
      ms.metrics[metric] = std::move(sum);
    }
    t.methods.push_back(std::move(ms));
  }
  // Paired comparisons against the reference, on the same seeds × utterances.
  for (auto& ms : t.methods) {
    if (ms.name == reference) continue;
    for (auto& [metric, sum] : ms.metrics) {
      auto rit = samples[reference].find(metric);
      if (rit == samples[reference].end()) continue;
      sum.compared = true;
      sum.vs_reference = paired_bootstrap(samples[ms.name][metric], rit->second, resamples,
                                          derive_seed(seed, {fnv1a_64(ms.name), fnv1a_64(metric), 1}));
    }
  }
  return t;
}

std::string experiment_table_markdown(const ExperimentTable& t) {
  using namespace experiment_table_detail;
  std::ostringstream m;
  std::vector<std::pair<std::string, const MetricDef*>> metrics;
  for (const MetricDef* d : table_metrics()) metrics.emplace_back(experiment_key(*d), d);
  // One table: a row per method (the reference left out when `skip_reference`), a column per metric,
  // `cell` filling the metrics the method has (N/A otherwise).
  auto table =
      [&](bool skip_reference,
          const std::function<std::string(const MethodSummary&, const std::string&, const MetricSummary&)>&
              cell) {
        m << "| Method";
        for (const auto& [metric, def] : metrics) m << " | " << def->title << unit_label(*def, t);
        m << " |\n|---";
        for (size_t i = 0; i < metrics.size(); ++i) m << "|---:";
        m << "|\n";
        for (const auto& ms : t.methods) {
          if (skip_reference && ms.name == t.reference) continue;
          m << "| " << ms.name;
          for (const auto& [metric, def] : metrics) {
            auto it = ms.metrics.find(metric);
            const std::string c = it == ms.metrics.end() ? "" : cell(ms, metric, it->second);
            m << " | " << (c.empty() ? "N/A" : c);
          }
          m << " |\n";
        }
      };
  // Best mean per metric (closest to 0 for FDD).
  std::map<std::string, std::string> best;
  for (const auto& [metric, def] : metrics) {
    if (def->better == MetricBetter::kNone) continue;
    double bv = kNaN;
    for (const auto& ms : t.methods) {
      auto it = ms.metrics.find(metric);
      if (it == ms.metrics.end() || !std::isfinite(it->second.spread.mean)) continue;
      double v = it->second.spread.mean;
      if (def->better == MetricBetter::kClosestToZero)
        v = -std::abs(v);
      else if (def->better == MetricBetter::kLower)
        v = -v;
      if (!std::isfinite(bv) || v > bv) {
        bv = v;
        best[metric] = ms.name;
      }
    }
  }
  // Which way is better, and which metrics need K > 1 samples, from the metric table.
  std::vector<std::string> higher, zero, stochastic;
  for (const auto& [metric, def] : metrics) {
    if (def->better == MetricBetter::kHigher) higher.push_back(def->title);
    if (def->better == MetricBetter::kClosestToZero) zero.push_back(def->title);
    if (def->stochastic) stochastic.push_back(def->title);
  }
  auto legend = [&] {
    std::string l = "Lower is better";
    std::vector<std::string> except;
    if (!higher.empty()) except.push_back(join(higher, ", ") + " (higher)");
    if (!zero.empty()) except.push_back(join(zero, ", ") + " (closest to 0)");
    if (!except.empty()) l += " except " + join(except, " and ");
    return l + ".";
  };
  m << "Mean ± standard deviation over " << t.seeds.size() << " seed" << (t.seeds.size() == 1 ? "" : "s")
    << ", on " << t.utterances << " test utterances. Best mean in bold. † = the paired bootstrap against **"
    << t.reference << "** (same utterances and seeds) puts the 95 % interval of the difference away from 0. "
    << legend() << " N/A: the method does not have the metric (deterministic methods have no "
    << join(stochastic, ", ") << ").\n\n";
  table(false, [&](const MethodSummary& ms, const std::string& metric, const MetricSummary& s) {
    std::string cell = fmt(s.spread.mean);
    // Identical seeds (zero, phoneme_mean) leave a rounding residue, not a spread.
    const double sd = s.spread.std <= 1e-9 * std::abs(s.spread.mean) ? 0.0 : s.spread.std;
    if (s.spread.n > 1) cell += " ± " + fmt(sd, 2);
    if (best[metric] == ms.name) cell = "**" + cell + "**";
    if (s.compared && s.vs_reference.significant) cell += " †";
    return cell;
  });
  m << "\n95 % bootstrap intervals over the test utterances (" << t.resamples
    << " resamples of the utterances; each utterance keeps its measurements of every seed):\n\n";
  table(false, [](const MethodSummary&, const std::string&, const MetricSummary& s) {
    return fmt(s.interval.lo) + " – " + fmt(s.interval.hi);
  });
  m << "\nPaired comparison with **" << t.reference
    << "**: the difference method − reference, its 95 % paired-bootstrap interval and two-sided p "
       "(* = the interval excludes 0).\n\n";
  table(true, [&](const MethodSummary&, const std::string&, const MetricSummary& s) -> std::string {
    if (!s.compared) return "";
    const PairedComparison& c = s.vs_reference;
    return (c.difference >= 0 ? "+" : "") + fmt(c.difference, 3) + " [" + fmt(c.lo, 3) + ", " + fmt(c.hi, 3) +
           "] p " + p_text(c.p_value, t.resamples) + (c.significant ? " *" : "");
  });
  m << "\nPer seed (seeds";
  for (int64_t s : t.seeds) m << " " << s;
  m << "):\n\n";
  table(false, [](const MethodSummary&, const std::string&, const MetricSummary& s) {
    std::vector<std::string> v;
    for (double x : s.per_seed) v.push_back(fmt(x));
    return join(v, " / ");
  });
  return m.str();
}

std::string experiment_table_csv(const ExperimentTable& t) {
  using namespace experiment_table_detail;
  std::ostringstream c;
  c << "method,metric,unit,mean,std,seeds,ci_lo,ci_hi,diff_vs_reference,diff_lo,diff_hi,p_value,significant,"
       "per_seed\n";
  for (const auto& ms : t.methods)
    for (const MetricDef* def : table_metrics()) {
      const std::string metric = experiment_key(*def);
      auto it = ms.metrics.find(metric);
      if (it == ms.metrics.end()) continue;
      const MetricSummary& s = it->second;
      std::string unit = unit_label(*def, t);
      if (unit.size() > 3) unit = unit.substr(2, unit.size() - 3);
      std::vector<std::string> per;
      for (double x : s.per_seed) per.push_back(fmt(x, 10));
      c << ms.name << "," << metric << "," << unit << "," << fmt(s.spread.mean, 10) << ","
        << fmt(s.spread.std, 10) << "," << s.spread.n << "," << fmt(s.interval.lo, 10) << ","
        << fmt(s.interval.hi, 10) << ",";
      if (s.compared)
        c << fmt(s.vs_reference.difference, 10) << "," << fmt(s.vs_reference.lo, 10) << ","
          << fmt(s.vs_reference.hi, 10) << "," << fmt(s.vs_reference.p_value, 6) << ","
          << (s.vs_reference.significant ? "true" : "false");
      else
        c << ",,,,";
      c << "," << join(per, ";") << "\n";
    }
  return c.str();
}

nlohmann::json experiment_table_json(const ExperimentTable& t) {
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  nlohmann::json out = nlohmann::json::object();
  for (const auto& ms : t.methods) {
    nlohmann::json e;
    e["deterministic"] = ms.deterministic;
    nlohmann::json metrics = nlohmann::json::object();
    for (const auto& [metric, s] : ms.metrics) {
      nlohmann::json j;
      nlohmann::json per = nlohmann::json::array();
      for (double x : s.per_seed) per.push_back(num(x));
      j["per_seed"] = per;
      j["mean"] = num(s.spread.mean);
      j["std"] = num(s.spread.std);
      j["interval_95"] = {num(s.interval.lo), num(s.interval.hi)};
      if (s.compared)
        j["vs_reference"] = {{"difference", num(s.vs_reference.difference)},
                             {"interval_95", {num(s.vs_reference.lo), num(s.vs_reference.hi)}},
                             {"p_value", num(s.vs_reference.p_value)},
                             {"significant", s.vs_reference.significant}};
      metrics[metric] = j;
    }
    e["metrics"] = metrics;
    out[ms.name] = e;
  }
  return out;
}

}  // namespace phonemenet
