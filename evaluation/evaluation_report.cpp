// evaluate's reports (evaluator.h): table.md, table.csv, results.json, the plots and the CLI
// summary, every metric column read from the metric table (metric_table.h).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <sstream>

#include "evaluation/evaluator_internal.h"
#include "evaluation/metric_table.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/process.h"

namespace phonemenet {

namespace evaluator_detail {

/// Matplotlib script that renders plots.json (written next to the reports so anyone can rerun it).
constexpr const char* kPlotScript =
    R"PY(# Renders the evaluator's plots from plots.json (written by `phonemenet evaluate`).
#   /usr/bin/python3 plot_eval.py plots.json OUT_DIR
import json, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

data = json.load(open(sys.argv[1]))
out = sys.argv[2]
seqs = data["sequences"]
fps = data.get("fps", 30)
if not seqs:
    sys.exit(0)

def grid(n):
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.8 * n), squeeze=False)
    return fig, [a[0] for a in axes]

def save(fig, axes, title, name):
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(fontsize=8, ncol=4)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out + "/" + name, dpi=90)

fig, axes = grid(len(seqs))
for ax, s in zip(axes, seqs):
    for name, ys in s["lve"].items():
        ax.plot([i / fps for i in range(len(ys))], ys, label=name, linewidth=1.2)
    ax.set_title(s["id"], fontsize=9)
    ax.set_ylabel("lip error (" + data["lve_unit"] + ")")
    ax.grid(alpha=0.3)
save(fig, axes, "Per-frame lip vertex error (max over lip vertices)", "lve_per_frame.png")

if all(s.get("lip_opening") for s in seqs):
    tau = data.get("tau")
    fig, axes = grid(len(seqs))
    for ax, s in zip(axes, seqs):
        for k, (b, e, phone) in enumerate(s.get("bilabials", [])):
            ax.axvspan(b / fps, e / fps, color="tab:red", alpha=0.12, linewidth=0,
                       label="P/B/M (alignment)" if k == 0 else None)
            ax.text((b + e) / 2 / fps, 1.0, phone, transform=ax.get_xaxis_transform(), ha="center",
                    va="bottom", fontsize=6, color="tab:red")
        for name, ys in s["lip_opening"].items():
            ys = [float("nan") if v is None else v for v in ys]
            style = dict(color="black", linewidth=2.0) if name == "GT" else dict(linewidth=1.2)
            ax.plot([i / fps for i in range(len(ys))], ys, label=name, **style)
        if tau is not None:
            ax.axhline(tau, color="gray", linestyle="--", linewidth=0.8, label="closure threshold")
        ax.set_title(s["id"] + ": " + s.get("text", "")[:90], fontsize=9, pad=10)
        ax.set_ylabel("inner-lip gap (" + data["length_unit"] + ")")
        ax.grid(alpha=0.3)
    save(fig, axes, "Lip opening: upper minus lower inner-lip height (GT vs methods); P/B/M spans shaded",
         "lip_opening.png")
)PY";

nlohmann::json json_number(double v) {
  return std::isnan(v) ? nlohmann::json(nullptr) : nlohmann::json(v);
}

/// A MethodResult that carries only lip-sync values (GT's row of the lip-sync table and JSON).
MethodResult lipsync_only(const LipSyncMetrics& m) {
  MethodResult r;
  r.lipsync = m;
  return r;
}

/// The lip-sync object of results.json: every lip-sync metric of the table, then the counts.
nlohmann::json lipsync_json(const MethodResult& mr) {
  nlohmann::json j;
  for (const MetricDef& d : metric_table())
    if (d.lipsync && (d.shown & kMetricJson))
      j[d.key] = json_number(metric_value(d, mr, Averaging::kPooledFrames));
  const LipSyncMetrics& m = mr.lipsync;
  j["bilabials"] = m.bilabials;
  j["correlated_sequences"] = m.correlated;
  j["lagged_sequences"] = m.lagged;
  j["rounding_frames"] = m.rounding_frames;
  return j;
}

nlohmann::json lipsync_sequence_json(const SequenceLipSync& s) {
  const auto num = json_number;
  nlohmann::json q;
  q["bilabial_phones"] = s.bilabial_phones;
  q["bilabial_frames"] = s.bilabial_frames;
  q["min_gap"] = s.min_gap;
  q["min_gap_gt"] = s.min_gap_gt;
  q["correlation"] = num(s.correlation);
  q["lag_ms"] = num(s.lag_ms);
  q["rounding_frames"] = s.rounding_frames;
  q["width_sum"] = s.width_sum;
  q["width_gt_sum"] = s.width_gt_sum;
  q["narrowing_sum"] = s.narrowing_sum;
  q["narrowing_gt_sum"] = s.narrowing_gt_sum;
  return q;
}

/// The report's length unit: mm when the rig declares its scale, else the rig's unit.
std::string length_name(const EvaluationResult& r, const std::string& unknown) {
  return r.mm_per_unit > 0 ? "mm" : (r.units.empty() ? unknown : r.units);
}

/// The scale of a metric in table.md (shares as %) or table.csv / the view (shares as 0–1).
MetricScale report_scale(const EvaluationResult& r, const MetricDef& d, bool percent,
                         const std::string& unknown = "rig units") {
  return metric_scale(d.unit, r.metrics.lip_error, r.mm_per_unit, length_name(r, unknown), percent);
}

/// "MVE (mm)", "Opening r", "Closure (%)".
std::string column_title(const EvaluationResult& r, const MetricDef& d) {
  const MetricScale s = report_scale(r, d, true);
  return s.name.empty() ? d.title : d.title + " (" + s.name + ")";
}

std::string format_value(double v) {
  if (std::isnan(v)) return "N/A";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

/// The 95 % intervals of table.md (kMetricIntervalTable) per method.
std::string intervals_markdown(const EvaluationResult& r) {
  const std::vector<const MetricDef*> cols = metrics_shown(kMetricIntervalTable);
  std::ostringstream m;
  m << "\n95 % bootstrap intervals over the " << r.sequences
    << " test utterances (2000 seeded resamples of the utterances; `intervals_95` in results.json has every "
       "metric's):\n\n"
    << "| Method |";
  for (const MetricDef* d : cols) m << " " << column_title(r, *d) << " |";
  m << "\n|---|";
  for (size_t c = 0; c < cols.size(); ++c) m << "---:|";
  m << "\n";
  for (const auto& mr : r.methods) {
    m << "| " << mr.name << " |";
    for (const MetricDef* d : cols) {
      const double scale = report_scale(r, *d, true).factor;
      const auto it = mr.intervals.find(d->key);
      m << " "
        << (it == mr.intervals.end() || std::isnan(it->second.lo)
                ? std::string("N/A")
                : format_value(it->second.lo * scale) + " – " + format_value(it->second.hi * scale))
        << " |";
    }
    m << "\n";
  }
  return m.str();
}

/// The lip-sync table's legend: the protocol and what each column measures.
std::string lipsync_legend(const EvaluationResult& r) {
  const std::string L = length_name(r, "rig units");
  const double scale = r.mm_per_unit > 0 ? r.mm_per_unit : 1.0;
  const LipSyncOptions& o = r.lipsync_options;
  std::ostringstream m;
  m << "Inner-lip gap and mouth width on sample 0 (definitions: evaluation/README.md), vertex sets "
    << r.lipsync_source << ". Closure: share of the " << r.gt_lipsync.bilabials
    << " P/B/M spans of the alignment (± " << o.pad
    << " frame) whose minimum gap is at most τ = " << format_value(r.gt_lipsync.tau * scale) << " " << L
    << " (GT's median closure " << format_value(r.closed_gap * scale) << " " << L << " + "
    << o.closure_fraction << " × (median GT open-vowel gap " << format_value(r.median_open_gap * scale) << " "
    << L << " − that); the neutral face's gap is " << format_value(r.neutral_gap * scale) << " " << L
    << (r.neutral_gap <= r.gt_lipsync.tau ? ", so it counts as closed: read Closure with Gap err and r" : "")
    << "). "
    << "Gap err: mean |min gap − GT's| over those spans. r: Pearson correlation of the opening curves, mean "
       "over utterances. Lag: the shift (± "
    << o.max_lag << " frames) that best aligns the opening curve with GT's; positive = late; median and "
    << "25th–75th percentile over utterances. Width: mouth-corner distance over the "
    << r.gt_lipsync.rounding_frames
    << " UW/OW/W frames relative to GT's (1 = GT, above 1 = under-rounded); Narrowing: the share of "
       "GT's narrowing from the neutral width. Pass-through: share of frames whose gap is below "
    << format_value(r.gt_lipsync.pass_floor * scale) << " " << L
    << " (the GT's lowest gap minus the closure tolerance): lips pressed through each other.\n\n";
  return m.str();
}

/// The lip-sync section of table.md: GT (scored against itself) first, then every method.
std::string lipsync_markdown(const EvaluationResult& r) {
  std::ostringstream m;
  m << "\n## Lip sync\n\n";
  if (!r.lipsync_warning.empty()) {
    m << r.lipsync_warning << ".\n";
    return m.str();
  }
  m << lipsync_legend(r);
  const std::vector<const MetricDef*> cols = metrics_shown(kMetricLipTable);
  m << "| Method |";
  for (const MetricDef* d : cols) m << " " << column_title(r, *d) << " |";
  m << "\n|---|";
  for (size_t c = 0; c < cols.size(); ++c) m << "---:|";
  m << "\n";
  auto row = [&](const std::string& name, const MethodResult& x) {
    m << "| " << name << " |";
    for (const MetricDef* d : cols) {
      const double scale = report_scale(r, *d, true).factor;
      const double v = metric_value(*d, x, r.metrics.averaging);
      std::string cell = format_value(std::isnan(v) ? v : v * scale);
      if (!d->range.empty() && !std::isnan(v)) {
        const MetricDef* hi = find_metric(d->range);
        const double w = hi ? metric_value(*hi, x, r.metrics.averaging) : std::nan("");
        cell += " – " + format_value(std::isnan(w) ? w : w * scale);
      }
      m << " " << cell << " |";
    }
    m << "\n";
  };
  row("GT", lipsync_only(r.gt_lipsync));
  for (const auto& mr : r.methods) row(mr.name, mr);
  m << "\nN/A: undefined for that method (a constant opening curve has no correlation or lag, e.g. the "
       "neutral face).\n";
  return m.str();
}

/// "A, B and C".
std::string listed(const std::vector<std::string>& v) {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i == 0 ? "" : i + 1 == v.size() ? " and " : ", ") + v[i];
  return s;
}

/// The main table's legend: units grouped, which way is better, the notes.
std::string main_legend(const EvaluationResult& r, const std::vector<const MetricDef*>& cols) {
  std::vector<std::string> unit_order;
  std::map<std::string, std::vector<std::string>> by_unit, by_better;
  std::vector<std::string> notes;
  for (const MetricDef* d : cols) {
    const std::string u = report_scale(r, *d, true).name;
    if (!by_unit.count(u)) unit_order.push_back(u);
    by_unit[u].push_back(d->key);
    by_better[metric_better_name(d->better)].push_back(d->key);
    if (!d->note.empty()) notes.push_back(d->key + " is " + d->note);
  }
  std::vector<std::string> units;
  for (const auto& u : unit_order) units.push_back(listed(by_unit[u]) + (u.empty() ? "" : " in " + u));
  std::ostringstream m;
  m << "Units: " << join(units, "; ");
  if (r.mm_per_unit > 0)
    m << " (the rig's unit is " << r.units << "; 1 " << r.units << " = " << r.mm_per_unit << " mm)";
  m << ".";
  if (by_better.count("lower")) m << " Lower is better for " << listed(by_better["lower"]) << ".";
  if (by_better.count("higher")) m << " Higher is better for " << listed(by_better["higher"]) << ".";
  if (by_better.count("closest_to_zero"))
    m << " Closest to 0 is best for " << listed(by_better["closest_to_zero"]) << ".";
  for (const auto& n : notes) m << " " << n << ".";
  m << " N/A: deterministic method. Best value in bold.\n\n";
  return m.str();
}

}  // namespace evaluator_detail

std::string results_table_markdown(const EvaluationResult& r) {
  namespace d = evaluator_detail;
  std::ostringstream m;
  m << "# Evaluation\n\n";
  if (!r.corpus.empty())
    m << "Corpus `" << r.corpus << "`, test split: " << r.sequences << " utterances, " << r.frames
      << " frames at " << r.fps << " fps; phone durations from the " << r.durations
      << "; PhonemeNet runs' latent: " << r.latent << ".\n\n";
  if (r.masked_frames > 0)
    m << r.masked_frames
      << " ground-truth frames hold no measured motion (tracking gaps kept as masked frames) and are"
      << " left out of every metric.\n\n";
  const std::vector<const MetricDef*> cols = metrics_shown(kMetricEvalTable);
  m << d::main_legend(r, cols);
  m << "| Method |";
  for (const MetricDef* c : cols) m << " " << d::column_title(r, *c) << " |";
  m << "\n|---|";
  for (size_t c = 0; c < cols.size(); ++c) m << "---:|";
  m << "\n";
  std::vector<int> best(cols.size(), -1);
  for (size_t c = 0; c < cols.size(); ++c) {
    double bv = 0;
    for (size_t i = 0; i < r.methods.size(); ++i) {
      double v = metric_value(*cols[c], r.methods[i], r.metrics.averaging);
      if (std::isnan(v) || cols[c]->better == MetricBetter::kNone) continue;
      if (cols[c]->better == MetricBetter::kClosestToZero) v = std::abs(v);
      if (cols[c]->better == MetricBetter::kHigher) v = -v;
      if (best[c] < 0 || v < bv) {
        best[c] = static_cast<int>(i);
        bv = v;
      }
    }
  }
  for (size_t i = 0; i < r.methods.size(); ++i) {
    m << "| " << r.methods[i].name << " |";
    for (size_t c = 0; c < cols.size(); ++c) {
      const double v = metric_value(*cols[c], r.methods[i], r.metrics.averaging);
      const std::string s =
          d::format_value(std::isnan(v) ? v : v * d::report_scale(r, *cols[c], true).factor);
      m << " " << (best[c] == static_cast<int>(i) && r.methods.size() > 1 ? "**" + s + "**" : s) << " |";
    }
    m << "\n";
  }
  m << "\nMVE, LVE and FDD use sample 0; MEE, CE and Div use the K samples (Div: "
    << r.metrics.diversity_pairs << "/" << r.metrics.diversity_pairs << " random pairs, seed "
    << r.metrics.seed << "). LVE: "
    << (r.metrics.lip_error == LipError::kMaxSquared ? "max over lip vertices of the squared L2"
                                                     : "MeshTalk (lips centred, non-squared max)")
    << "; frame metrics averaged over "
    << (r.metrics.averaging == Averaging::kPooledFrames ? "all frames (pooled)" : "sequences")
    << ". Sources:\n\n";
  for (const auto& mr : r.methods)
    m << "- **" << mr.name << "**: " << mr.source
      << (mr.deterministic ? "" : ", K = " + std::to_string(mr.metrics.samples)) << "\n";
  m << d::intervals_markdown(r);
  m << d::lipsync_markdown(r);
  return m.str();
}

std::string results_table_csv(const EvaluationResult& r) {
  namespace d = evaluator_detail;
  // Columns: the kMetricCsv metrics (the test set's first, then the counts, then lip sync's), each
  // named with its unit (MVE_mm, LVE_mm2; shares and ratios bare).
  std::vector<const MetricDef*> face, lip;
  for (const MetricDef* x : metrics_shown(kMetricCsv)) (x->lipsync ? lip : face).push_back(x);
  auto header = [&](const MetricDef& x) {
    std::string u = d::report_scale(r, x, false, "units").name;
    if (u == "ms") u.clear();  // lag_*_ms already says it
    const auto sq = u.find("²");
    if (sq != std::string::npos) u.replace(sq, std::string("²").size(), "2");
    return u.empty() ? x.csv : x.csv + "_" + u;
  };
  std::ostringstream c;
  c << "method";
  for (const MetricDef* x : face) c << "," << header(*x);
  c << ",samples,sequences,frames";
  for (const MetricDef* x : lip) c << "," << header(*x);
  c << "\n";
  auto cell = [&](const MetricDef& x, const MethodResult& mr) {
    const double v = metric_value(x, mr, r.metrics.averaging);
    if (std::isnan(v)) return std::string();
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.10g", v * d::report_scale(r, x, false).factor);
    return std::string(buf);
  };
  for (const auto& mr : r.methods) {
    c << mr.name;
    for (const MetricDef* x : face) c << "," << cell(*x, mr);
    c << "," << mr.metrics.samples << "," << mr.metrics.sequences << "," << mr.metrics.frames;
    for (const MetricDef* x : lip) c << "," << cell(*x, mr);
    c << "\n";
  }
  return c.str();
}

nlohmann::json results_json(const EvaluationResult& r) {
  using evaluator_detail::json_number;

  nlohmann::json j;
  j["units"] = {{"length", r.units},
                {"mm_per_unit", r.mm_per_unit},
                {"note",
                 "values are in the rig's units (squared for LVE, MEE, CE, FDD); table.md/csv are in mm when "
                 "the rig declares its scale"}};
  j["protocol"] = {
      {"corpus", r.corpus},
      {"split", "test"},
      {"durations", r.durations},
      {"latent", r.latent},
      {"fps", r.fps},
      {"lip_error", lip_error_name(r.metrics.lip_error)},
      {"averaging", averaging_name(r.metrics.averaging)},
      {"diversity_pairs", r.metrics.diversity_pairs},
      {"seed", r.metrics.seed},
      {"intervals", "intervals_95: 95 % percentile bootstrap over the test utterances, 2000 resamples"}};
  j["sequences"] = r.sequences;
  j["frames"] = r.frames;
  j["masked_frames"] = r.masked_frames;
  j["seconds"] = r.seconds;
  std::vector<const MetricDef*> face;
  for (const MetricDef* x : metrics_shown(kMetricJson))
    if (!x->lipsync) face.push_back(x);
  nlohmann::json methods = nlohmann::json::object();
  for (const auto& mr : r.methods) {
    const MethodMetrics& m = mr.metrics;
    const bool det = mr.deterministic;
    nlohmann::json e;
    for (const MetricDef* x : face)
      e[x->key] = metric_applies(*x, mr) ? json_number(metric_value(*x, mr, r.metrics.averaging))
                                         : nlohmann::json(nullptr);
    e["samples"] = m.samples;
    e["deterministic"] = det;
    e["source"] = mr.source;
    e["lipsync"] = evaluator_detail::lipsync_json(mr);
    if (!mr.diagnostics.is_null()) e["diagnostics"] = mr.diagnostics;
    nlohmann::json iv = nlohmann::json::object();
    for (const auto& [metric, interval] : mr.intervals)
      iv[metric] = {json_number(interval.lo), json_number(interval.hi)};
    e["intervals_95"] = iv;
    std::map<std::string, const SequenceLipSync*> lip_of;
    for (const auto& q : mr.lipsync_sequences) lip_of[q.id] = &q;
    nlohmann::json per = nlohmann::json::object();
    for (const auto& s : mr.sequences) {
      nlohmann::json q;
      q["frames"] = s.frames;
      for (const MetricDef* x : face)
        if (!x->per_sequence.empty() && metric_applies(*x, mr))
          q[x->per_sequence] = json_number(metric_sequence_value(*x, s));
      if (!det) q["best_sample"] = s.best_sample;
      const auto lit = lip_of.find(s.id);
      if (lit != lip_of.end()) q["lipsync"] = evaluator_detail::lipsync_sequence_json(*lit->second);
      per[s.id] = q;
    }
    e["per_sequence"] = per;
    methods[mr.name] = e;
  }
  j["methods"] = methods;
  nlohmann::json ls;
  ls["source"] = r.lipsync_source;
  if (!r.lipsync_warning.empty()) ls["warning"] = r.lipsync_warning;
  ls["tau"] = json_number(r.gt_lipsync.tau);
  ls["neutral_gap"] = json_number(r.neutral_gap);
  ls["median_open_vowel_gap"] = json_number(r.median_open_gap);
  ls["median_closed_gap"] = json_number(r.closed_gap);
  ls["pass_through_floor"] = json_number(r.gt_lipsync.pass_floor);
  ls["closure_fraction"] = r.lipsync_options.closure_fraction;
  ls["pad_frames"] = r.lipsync_options.pad;
  ls["max_lag_frames"] = r.lipsync_options.max_lag;
  ls["GT"] = evaluator_detail::lipsync_json(evaluator_detail::lipsync_only(r.gt_lipsync));
  nlohmann::json gper = nlohmann::json::object();
  for (const auto& q : r.gt_lipsync_sequences) gper[q.id] = evaluator_detail::lipsync_sequence_json(q);
  ls["GT"]["per_sequence"] = gper;
  ls["note"] =
      "gaps and tau in the rig's units; closure_rate and narrowing are shares (0-1); lag in ms, positive = "
      "late; per-utterance values are in methods.NAME.per_sequence.ID.lipsync";
  j["lipsync"] = ls;
  return j;
}

namespace evaluator_detail {

std::vector<std::string> render_plots(const EvaluationResult& result, const EvaluateOptions& options,
                                      const nlohmann::json& plot_seqs, double fps,
                                      const std::string& length_unit, bool lipsync, std::string& warning) {
  namespace fs = std::filesystem;
  if (options.plot_sequences <= 0 || plot_seqs.empty()) return {};
  const fs::path out(options.out);
  const MetricDef* lve = find_metric("LVE");
  nlohmann::json pd;
  pd["fps"] = fps;
  pd["lve_unit"] = report_scale(result, *lve, true).name;
  pd["length_unit"] = length_unit.empty() ? "rig units" : length_unit;
  pd["sequences"] = plot_seqs;
  if (lipsync && std::isfinite(result.gt_lipsync.tau)) pd["tau"] = result.gt_lipsync.tau;
  write_output((out / "plots.json").string(), pd.dump() + "\n", OutputLink::kReplace);
  write_output((out / "plot_eval.py").string(), kPlotScript, OutputLink::kReplace);
  const int rc = run_program(
      {options.python, (out / "plot_eval.py").string(), (out / "plots.json").string(), out.string()},
      (out / "plot_eval.log").string());
  if (rc == 0) return {(out / "lve_per_frame.png").string(), (out / "lip_opening.png").string()};
  warning = "plots skipped: " + options.python + " plot_eval.py failed (see " +
            (out / "plot_eval.log").string() + "; needs python3-matplotlib)";
  return {};
}

nlohmann::json summary_json(const EvaluationResult& result, const EvaluateOptions& options,
                            const nlohmann::json& rj, const std::vector<std::string>& plots,
                            const std::vector<std::string>& warnings, bool lipsync) {
  namespace fs = std::filesystem;
  const fs::path out(options.out);
  nlohmann::json sum;
  sum["out"] = options.out;
  sum["table"] = (out / "table.md").string();
  sum["results"] = (out / "results.json").string();
  sum["plots"] = plots;
  if (!warnings.empty()) sum["warnings"] = warnings;
  if (!options.export_gt.empty()) sum["export_gt"] = options.export_gt;
  sum["sequences"] = result.sequences;
  sum["frames"] = result.frames;
  sum["masked_frames"] = result.masked_frames;
  sum["seconds"] = result.seconds;
  const std::vector<const MetricDef*> keys = metrics_shown(kMetricSummary);
  nlohmann::json ms = nlohmann::json::object();
  for (auto it = rj["methods"].begin(); it != rj["methods"].end(); ++it) {
    const nlohmann::json& e = it.value();
    nlohmann::json row = nlohmann::json::object();
    for (const MetricDef* x : keys) row[x->key] = x->lipsync ? e["lipsync"][x->key] : e[x->key];
    ms[it.key()] = row;
  }
  if (lipsync)
    sum["lipsync_gt"] = {{"closure_rate", rj["lipsync"]["GT"]["closure_rate"]},
                         {"tau", rj["lipsync"]["tau"]}};
  sum["methods"] = ms;
  sum["units"] = rj["units"];
  return sum;
}

}  // namespace evaluator_detail

}  // namespace phonemenet
