#include "evaluation/evaluator.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>

#include "datasets/cache.h"
#include "evaluation/experiment_output.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/process.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/export/arkit_solve.h"
#include "phonemenet/export/exporters.h"
#include "phonemenet/export/gltf.h"
#include "phonemenet/formats/textgrid.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/text/speech.h"

namespace phonemenet {

namespace evaluator_detail {

namespace fs = std::filesystem;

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

/// Curve values with unmeasured frames (measured[t] false) replaced by NaN.
void mask_unmeasured(std::vector<double>& curve, const torch::Tensor& measured) {
  if (!measured.defined()) return;
  const torch::Tensor m = measured.to(torch::kBool).contiguous();
  const bool* p = m.data_ptr<bool>();
  for (size_t t = 0; t < curve.size() && static_cast<int64_t>(t) < m.numel(); ++t)
    if (!p[t]) curve[t] = std::numeric_limits<double>::quiet_NaN();
}

/// One utterance's GT side of the lip-sync metrics, scored against each method's curves.
struct LipCurves {
  torch::Tensor tpl;  ///< the subject's template on the delta vertices [V, 3]
  std::vector<double> gap_gt, width_gt;
  double neutral_gap = 0, neutral_width = 0;
  std::vector<FrameSpan> bilabials, rounded, open;
  SequenceLipSync score(const std::string& id, const std::vector<double>& gap,
                        const std::vector<double>& width, const LipSyncOptions& o) const {
    return sequence_lipsync(id, gap_gt, gap, width_gt, width, neutral_gap, neutral_width, bilabials, rounded,
                            open, o);
  }
};

nlohmann::json json_number(double v) {
  return std::isnan(v) ? nlohmann::json(nullptr) : nlohmann::json(v);
}

nlohmann::json lipsync_json(const LipSyncMetrics& m) {
  nlohmann::json j;
  const auto num = json_number;
  j["closure_rate"] = num(m.closure_rate);
  j["gap_mae"] = num(m.gap_mae);
  j["correlation"] = num(m.correlation);
  j["lag_median_ms"] = num(m.lag_median_ms);
  j["lag_p25_ms"] = num(m.lag_p25_ms);
  j["lag_p75_ms"] = num(m.lag_p75_ms);
  j["lag_mean_abs_ms"] = num(m.lag_mean_abs_ms);
  j["width_ratio"] = num(m.width_ratio);
  j["narrowing"] = num(m.narrowing);
  j["pass_through"] = num(m.pass_through);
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

/// Report scale of a metric: length metrics (MVE, Div, MeshTalk lip error) scale by mm_per_unit,
/// squared ones (LVE, MEE, CE, FDD) by its square.
struct Units {
  double length = 1, squared = 1, lip = 1;
  std::string length_name, squared_name, lip_name;
};

Units report_units(const EvaluationResult& r, LipError lip) {
  Units u;
  const bool mm = r.mm_per_unit > 0;
  const std::string base = mm ? "mm" : (r.units.empty() ? "rig units" : r.units);
  u.length = mm ? r.mm_per_unit : 1.0;
  u.squared = u.length * u.length;
  u.length_name = base;
  u.squared_name = base + "²";
  const bool sq = lip == LipError::kMaxSquared;
  u.lip = sq ? u.squared : u.length;
  u.lip_name = sq ? u.squared_name : u.length_name;
  return u;
}

std::string format_value(double v) {
  if (std::isnan(v)) return "N/A";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

/// The 95 % intervals of table.md: MVE, LVE and (when measured) Closure per method.
std::string intervals_markdown(const EvaluationResult& r) {
  const Units u = report_units(r, r.metrics.lip_error);
  std::ostringstream m;
  m << "\n95 % bootstrap intervals over the " << r.sequences
    << " test utterances (2000 seeded resamples of the utterances; `intervals_95` in results.json has every "
       "metric's):\n\n"
    << "| Method | MVE (" << u.length_name << ") | LVE (" << u.lip_name
    << ") | Closure (%) |\n|---|---:|---:|---:|\n";
  auto cell = [](const std::map<std::string, Interval>& iv, const char* key, double scale) {
    const auto it = iv.find(key);
    if (it == iv.end() || std::isnan(it->second.lo)) return std::string("N/A");
    return format_value(it->second.lo * scale) + " – " + format_value(it->second.hi * scale);
  };
  for (const auto& mr : r.methods)
    m << "| " << mr.name << " | " << cell(mr.intervals, "MVE", u.length) << " | "
      << cell(mr.intervals, "LVE", u.lip) << " | " << cell(mr.intervals, "closure_rate", 100) << " |\n";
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
  const Units u = report_units(r, r.metrics.lip_error);
  const double L = u.length;
  const LipSyncOptions& o = r.lipsync_options;
  m << "Inner-lip gap and mouth width on sample 0 (definitions: evaluation/README.md), vertex sets "
    << r.lipsync_source << ". Closure: share of the " << r.gt_lipsync.bilabials
    << " P/B/M spans of the alignment (± " << o.pad
    << " frame) whose minimum gap is at most τ = " << format_value(r.gt_lipsync.tau * L) << " "
    << u.length_name << " (GT's median closure " << format_value(r.closed_gap * L) << " " << u.length_name
    << " + " << o.closure_fraction << " × (median GT open-vowel gap " << format_value(r.median_open_gap * L)
    << " " << u.length_name << " − that); the neutral face's gap is " << format_value(r.neutral_gap * L)
    << " " << u.length_name
    << (r.neutral_gap <= r.gt_lipsync.tau ? ", so it counts as closed: read Closure with Gap err and r" : "")
    << "). "
    << "Gap err: mean |min gap − GT's| over those spans. r: Pearson correlation of the opening curves, mean "
       "over utterances. Lag: the shift (± "
    << o.max_lag << " frames) that best aligns the opening curve with GT's; positive = late; median and "
    << "25th–75th percentile over utterances. Width: mouth-corner distance over the "
    << r.gt_lipsync.rounding_frames
    << " UW/OW/W frames relative to GT's (1 = GT, above 1 = under-rounded); Narrowing: the share of "
       "GT's narrowing from the neutral width. Pass-through: share of frames whose gap is below "
    << format_value(r.gt_lipsync.pass_floor * L) << " " << u.length_name
    << " (the GT's lowest gap minus the closure tolerance): lips pressed through each other.\n\n";
  m << "| Method | Closure (%) | Gap err (" << u.length_name
    << ") | Opening r | Lag median (ms) | Lag 25–75 % (ms) | Width (× GT) | Narrowing (%) | Pass-through (%) "
       "|\n"
    << "|---|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  auto row = [&](const std::string& name, const LipSyncMetrics& x) {
    m << "| " << name << " | " << format_value(x.closure_rate * 100) << " | " << format_value(x.gap_mae * L)
      << " | " << format_value(x.correlation) << " | " << format_value(x.lag_median_ms) << " | "
      << (std::isnan(x.lag_p25_ms) ? std::string("N/A")
                                   : format_value(x.lag_p25_ms) + " – " + format_value(x.lag_p75_ms))
      << " | " << format_value(x.width_ratio) << " | " << format_value(x.narrowing * 100) << " | "
      << format_value(x.pass_through * 100) << " |\n";
  };
  row("GT", r.gt_lipsync);
  for (const auto& mr : r.methods) row(mr.name, mr.lipsync);
  m << "\nN/A: undefined for that method (a constant opening curve has no correlation or lag, e.g. the "
       "neutral face).\n";
  return m.str();
}

/// Seeds LibTorch's generator for one prediction: a pure function of (--seed, method, utterance,
/// purpose), so a row's numbers do not depend on which other rows (and how many models, whose
/// construction draws random numbers) are evaluated beside it.
void seed_prediction(uint64_t seed, const std::string& method, const std::string& utterance,
                     uint64_t purpose) {
  const uint64_t s = derive_seed(seed, {fnv1a_64(method), fnv1a_64(utterance), purpose});
  torch::manual_seed(s >> 1);  // a 63-bit value: LibTorch stores the seed as uint64, CUDA as int64
}

}  // namespace evaluator_detail

std::string results_table_markdown(const EvaluationResult& r) {
  using evaluator_detail::format_value;
  const evaluator_detail::Units u = evaluator_detail::report_units(r, r.metrics.lip_error);
  std::ostringstream m;
  m << "# Evaluation\n\n";
  if (!r.corpus.empty())
    m << "Corpus `" << r.corpus << "`, "
      << "test"
      << " split: " << r.sequences << " utterances, " << r.frames << " frames at " << r.fps
      << " fps; phone durations from the " << r.durations << "; PhonemeNet runs' latent: " << r.latent
      << ".\n\n";
  if (r.masked_frames > 0)
    m << r.masked_frames
      << " ground-truth frames hold no measured motion (tracking gaps kept as masked frames) and are"
      << " left out of every metric.\n\n";
  m << "Units: MVE and Div in " << u.length_name << "; LVE, MEE, CE in " << u.lip_name << "; FDD in "
    << u.squared_name;
  if (r.mm_per_unit > 0)
    m << " (the rig's unit is " << r.units << "; 1 " << r.units << " = " << r.mm_per_unit << " mm)";
  m << ". Lower is better for MVE, LVE, MEE and CE; FDD is signed (GT − prediction; positive = less "
       "upper-face "
       "motion than GT), closest to 0 is best; Div: higher = more diverse samples. N/A: deterministic "
       "method. "
       "Best value in bold.\n\n";
  struct Col {
    const char* name;
    double MethodMetrics::*field;
    double scale;
    int best;  // 0 min, 1 closest to zero, 2 max
  };
  const std::vector<Col> cols = {
      {"MVE", &MethodMetrics::MVE, u.length, 0},  {"LVE", &MethodMetrics::LVE, u.lip, 0},
      {"FDD", &MethodMetrics::FDD, u.squared, 1}, {"Div", &MethodMetrics::Div, u.length, 2},
      {"MEE", &MethodMetrics::MEE, u.lip, 0},     {"CE", &MethodMetrics::CE, u.lip, 0}};
  const std::vector<std::string> unit_of = {u.length_name, u.lip_name, u.squared_name,
                                            u.length_name, u.lip_name, u.lip_name};
  m << "| Method |";
  for (size_t c = 0; c < cols.size(); ++c) m << " " << cols[c].name << " (" << unit_of[c] << ") |";
  m << "\n|---|";
  for (size_t c = 0; c < cols.size(); ++c) m << "---:|";
  m << "\n";
  std::vector<int> best(cols.size(), -1);
  for (size_t c = 0; c < cols.size(); ++c) {
    double bv = 0;
    for (size_t i = 0; i < r.methods.size(); ++i) {
      double v = r.methods[i].metrics.*(cols[c].field);
      if (std::isnan(v)) continue;
      if (cols[c].best == 1) v = std::abs(v);
      if (cols[c].best == 2) v = -v;
      if (best[c] < 0 || v < bv) {
        best[c] = static_cast<int>(i);
        bv = v;
      }
    }
  }
  for (size_t i = 0; i < r.methods.size(); ++i) {
    m << "| " << r.methods[i].name << " |";
    for (size_t c = 0; c < cols.size(); ++c) {
      const double v = r.methods[i].metrics.*(cols[c].field);
      const std::string s = format_value(std::isnan(v) ? v : v * cols[c].scale);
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
  m << evaluator_detail::intervals_markdown(r);
  m << evaluator_detail::lipsync_markdown(r);
  return m.str();
}

std::string results_table_csv(const EvaluationResult& r) {
  const evaluator_detail::Units u = evaluator_detail::report_units(r, r.metrics.lip_error);
  const std::string L = r.mm_per_unit > 0 ? "mm" : (r.units.empty() ? "units" : r.units);
  const std::string S = L + "2";
  const std::string LL = r.metrics.lip_error == LipError::kMaxSquared ? S : L;
  std::ostringstream c;
  c << "method,MVE_" << L << ",LVE_" << LL << ",FDD_" << S << ",Div_" << L << ",MEE_" << LL << ",CE_" << LL
    << ",FDD_abs_" << S << ",DivAll_" << L << ",samples,sequences,frames"
    << ",closure_rate,gap_err_" << L
    << ",opening_r,lag_median_ms,lag_p25_ms,lag_p75_ms,width_ratio,narrowing,pass_through\n";
  auto v = [](double x, double s) {
    if (std::isnan(x)) return std::string();
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.10g", x * s);
    return std::string(buf);
  };
  for (const auto& mr : r.methods) {
    const MethodMetrics& m = mr.metrics;
    c << mr.name << "," << v(m.MVE, u.length) << "," << v(m.LVE, u.lip) << "," << v(m.FDD, u.squared) << ","
      << v(m.Div, u.length) << "," << v(m.MEE, u.lip) << "," << v(m.CE, u.lip) << ","
      << v(m.FDD_abs, u.squared) << "," << v(m.DivAll, u.length) << "," << m.samples << "," << m.sequences
      << "," << m.frames;
    const LipSyncMetrics& x = mr.lipsync;
    c << "," << v(x.closure_rate, 1) << "," << v(x.gap_mae, u.length) << "," << v(x.correlation, 1) << ","
      << v(x.lag_median_ms, 1) << "," << v(x.lag_p25_ms, 1) << "," << v(x.lag_p75_ms, 1) << ","
      << v(x.width_ratio, 1) << "," << v(x.narrowing, 1) << "," << v(x.pass_through, 1) << "\n";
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
  nlohmann::json methods = nlohmann::json::object();
  for (const auto& mr : r.methods) {
    const MethodMetrics& m = mr.metrics;
    const bool det = mr.deterministic;
    nlohmann::json e;
    e["MVE"] = json_number(m.MVE);
    e["LVE"] = json_number(m.LVE);
    e["FDD"] = json_number(m.FDD);
    e["FDD_abs"] = json_number(m.FDD_abs);
    e["Div"] = det ? nlohmann::json(nullptr) : json_number(m.Div);
    e["DivAll"] = det ? nlohmann::json(nullptr) : json_number(m.DivAll);
    e["MEE"] = det ? nlohmann::json(nullptr) : json_number(m.MEE);
    e["CE"] = det ? nlohmann::json(nullptr) : json_number(m.CE);
    e["DivStyles"] = json_number(mr.DivStyles);
    e["samples"] = m.samples;
    e["deterministic"] = det;
    e["source"] = mr.source;
    e["lipsync"] = evaluator_detail::lipsync_json(mr.lipsync);
    if (!mr.diagnostics.is_null()) e["diagnostics"] = mr.diagnostics;
    nlohmann::json iv = nlohmann::json::object();
    for (const auto& [metric, interval] : mr.intervals)
      iv[metric] = {json_number(interval.lo), json_number(interval.hi)};
    e["intervals_95"] = iv;
    std::map<std::string, const SequenceLipSync*> lip_of;
    for (const auto& q : mr.lipsync_sequences) lip_of[q.id] = &q;
    nlohmann::json per = nlohmann::json::object();
    for (const auto& s : mr.sequences) {
      const double T = static_cast<double>(s.frames);
      nlohmann::json q;
      q["frames"] = s.frames;
      q["MVE"] = json_number(s.mve_sum / T);
      q["LVE"] = json_number(s.lve_sum / T);
      q["FDD"] = json_number(s.fdd);
      if (!det) {
        q["Div"] = json_number(s.div);
        q["DivAll"] = json_number(s.div_all);
        q["MEE"] = json_number(s.mee_sum / T);
        q["CE"] = json_number(s.ce_sum / T);
        q["best_sample"] = s.best_sample;
      }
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
  ls["GT"] = evaluator_detail::lipsync_json(r.gt_lipsync);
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

/// What evaluate() works on: the prepared corpus, its vertex space and the test utterances.
struct Setup {
  std::shared_ptr<const PreparedCorpus> corpus;
  EvalSpace space;
  std::vector<TestSequence> seqs;
  int64_t tolerance = 0;      ///< external predictions' frames short of GT
  std::string cache_warning;  ///< the cache failed its content check and was rebuilt
};

Setup load_setup(const ExperimentConfig& config, const EvaluateOptions& options) {
  if (options.out.empty()) throw ConfigError("evaluate: --out is required");
  // A folder of the user's (a table.md or results.json without our marker) is refused before any work.
  check_report_folder(options.out, ReportFolder::kEvaluation, "evaluate --out");
  if (options.samples < 1)
    throw ConfigError("evaluate: --samples must be >= 1, got " + std::to_string(options.samples));
  check_diversity_samples(options.samples, options.metrics, "--samples");
  TestData t = load_test_data(config.data, config.run.dir, options.lip_region, options.upper_region);
  Setup s;
  s.cache_warning = std::move(t.cache_warning);
  s.corpus = std::move(t.corpus);
  s.space = std::move(t.space);
  s.seqs = std::move(t.seqs);
  if (options.durations_tts) use_tts_durations(s.seqs, s.corpus->fps);
  s.tolerance = options.frame_tolerance >= 0 ? options.frame_tolerance : config.data.frame_tolerance;
  return s;
}

/// The table's rows: baselines, runs, external folders (external ones validate their file lists
/// now). ConfigError for duplicate names or K that does not split into the Diversity's halves.
std::vector<std::unique_ptr<Method>> build_methods(const Setup& s, const EvaluateOptions& options) {
  std::vector<std::unique_ptr<Method>> methods;
  if (options.baselines) {
    methods.push_back(make_zero_method(s.space));
    methods.push_back(make_phoneme_mean_method(s.space));
    if (options.unstressed_mean) methods.push_back(make_phoneme_mean_method(s.space, false));
  }
  for (const auto& run : options.runs) {
    if (!options.run_factory)
      throw ConfigError("--run " + quote(run) + ": loading trained runs is not available in this build");
    for (auto& m : options.run_factory(run, s.space)) methods.push_back(std::move(m));
  }
  for (const auto& [name, dir] : options.methods)
    methods.push_back(make_external_method(name, dir, s.space, s.seqs, s.tolerance, options.metrics));
  std::set<std::string> names;
  for (const auto& m : methods) {
    if (m->name() == "GT")
      throw ConfigError(
          "evaluate: a method may not be named 'GT' (the ground truth's row in the lip-sync table); "
          "use --method OTHER_NAME=DIR");
    if (!names.insert(m->name()).second)
      throw ConfigError("evaluate: two methods are named " + quote(m->name()) +
                        " (use --method OTHER_NAME=DIR)");
    const std::string what = m->source().empty() ? m->name() : m->name() + " (" + m->source() + ")";
    check_diversity_samples(m->samples(options.samples), options.metrics, what);
  }
  return methods;
}

/// The method's K samples [K, T, D] for the sequence, seeded per (method, utterance), checked for
/// shape and for finite values (a metric of NaN is not a number: DataError naming both).
torch::Tensor checked_prediction(Method& m, const TestSequence& seq, int64_t k, const EvalSpace& space,
                                 uint64_t seed) {
  seed_prediction(seed, m.name(), seq.id, 0);
  torch::Tensor pred = m.predict(seq, k);
  if (pred.dim() == 2) pred = pred.unsqueeze(0);
  TORCH_CHECK(pred.dim() == 3 && pred.size(0) == k && pred.size(2) == space.dim(), "method ", m.name(),
              " returned ", pred.sizes(), " for ", seq.id, ", expected [", k, ", T, ", space.dim(), "]");
  if (!torch::isfinite(pred).all().item<bool>()) {
    const int64_t bad = pred.numel() - torch::isfinite(pred).sum().item<int64_t>();
    throw DataError("evaluate: method " + quote(m.name()) +
                    (m.source().empty() ? "" : " (" + m.source() + ")") + " predicted " +
                    std::to_string(bad) + " non-finite value(s) of " + std::to_string(pred.numel()) +
                    " for utterance " + quote(seq.id) + " (NaN or infinite weights or inputs?)");
  }
  return pred;
}

/// The GT side of the lip-sync metrics for one utterance: its curves (unmeasured frames NaN), the
/// template's, and the alignment's spans.
LipCurves gt_lip_curves(const EvalSpace& space, const TestSequence& seq, const torch::Tensor& gt,
                        const torch::Tensor& measured) {
  LipCurves lc;
  lc.tpl = space.delta_template(seq.subject);
  lc.gap_gt = lip_gap_curve(gt, lc.tpl, space.lipsync);
  lc.width_gt = mouth_width_curve(gt, lc.tpl, space.lipsync);
  mask_unmeasured(lc.gap_gt, measured);
  mask_unmeasured(lc.width_gt, measured);
  const torch::Tensor still = torch::zeros({1, space.dim()}, torch::kFloat);
  lc.neutral_gap = lip_gap_curve(still, lc.tpl, space.lipsync)[0];
  lc.neutral_width = mouth_width_curve(still, lc.tpl, space.lipsync)[0];
  lc.bilabials = phone_spans(seq.aligned_phones, seq.aligned_durations, is_bilabial);
  lc.rounded = phone_spans(seq.aligned_phones, seq.aligned_durations, is_rounded);
  lc.open = phone_spans(seq.aligned_phones, seq.aligned_durations, is_open_vowel);
  return lc;
}

/// The bootstrap intervals of one method's test-set values (MethodResult::intervals): each metric
/// as a ratio of per-utterance sums, reduced as the table reduces it.
std::map<std::string, Interval> method_intervals(const MethodResult& mr, const MetricOptions& metrics) {
  constexpr int64_t kResamples = 2000;
  const uint64_t seed = derive_seed(metrics.seed, {fnv1a_64(mr.name), fnv1a_64("bootstrap")});
  const bool pooled = metrics.averaging == Averaging::kPooledFrames;
  auto frame_metric = [&](double SequenceMetrics::*sum) {
    RatioSamples x;
    x.num.resize(1);
    x.den.resize(1);
    for (const auto& q : mr.sequences) {
      const double T = static_cast<double>(q.frames);
      x.num[0].push_back(pooled ? q.*sum : q.*sum / T);
      x.den[0].push_back(pooled ? T : 1.0);
    }
    return bootstrap_interval(x, kResamples, seed);
  };
  std::map<std::string, Interval> out;
  out["MVE"] = frame_metric(&SequenceMetrics::mve_sum);
  out["LVE"] = frame_metric(&SequenceMetrics::lve_sum);
  if (!mr.deterministic) {
    out["MEE"] = frame_metric(&SequenceMetrics::mee_sum);
    out["CE"] = frame_metric(&SequenceMetrics::ce_sum);
  }
  RatioSamples fdd;
  fdd.num.resize(1);
  fdd.den.resize(1);
  for (const auto& q : mr.sequences) {
    fdd.num[0].push_back(q.fdd);
    fdd.den[0].push_back(1.0);
  }
  out["FDD"] = bootstrap_interval(fdd, kResamples, seed);
  if (!mr.lipsync_sequences.empty() && std::isfinite(mr.lipsync.tau)) {
    RatioSamples closed, gap;
    closed.num.resize(1);
    closed.den.resize(1);
    gap = closed;
    for (const auto& q : mr.lipsync_sequences) {
      double c = 0, e = 0;
      for (size_t b = 0; b < q.min_gap.size(); ++b) {
        c += q.min_gap[b] <= mr.lipsync.tau ? 1 : 0;
        e += std::abs(q.min_gap[b] - q.min_gap_gt[b]);
      }
      const auto n = static_cast<double>(q.min_gap.size());
      closed.num[0].push_back(c);
      closed.den[0].push_back(n);
      gap.num[0].push_back(e);
      gap.den[0].push_back(n);
    }
    out["closure_rate"] = bootstrap_interval(closed, kResamples, seed);
    out["gap_mae"] = bootstrap_interval(gap, kResamples, seed);
  }
  return out;
}

/// The first test utterance as every method made it, for `phonemenet view EVAL_DIR` (write_view).
struct ViewTake {
  bool active = false;
  TestSequence seq;
  torch::Tensor gt;                                          ///< [T, V*3]
  std::vector<std::pair<std::string, torch::Tensor>> preds;  ///< sample 0 of each method [T, V*3]
  std::vector<nlohmann::json> metrics;                       ///< MVE / LVE of each, as the table shows them
};

/// The scoring loop: one utterance at a time, every method, only the per-sequence numbers kept.
class Scorer {
 public:
  Scorer(const Setup& setup, const EvaluateOptions& options, std::vector<std::unique_ptr<Method>>& methods,
         EvaluationResult& result)
      : setup_(setup),
        options_(options),
        methods_(methods),
        result_(result),
        acc_(methods.size(), MetricAccumulator(options.metrics.averaging)),
        lipsync_(setup.space.lipsync.complete()) {
    result_.methods.resize(methods.size());
    for (size_t i = 0; i < methods.size(); ++i) {
      result_.methods[i].name = methods[i]->name();
      result_.methods[i].source = methods[i]->source();
      result_.methods[i].deterministic = methods[i]->deterministic();
    }
    lip_options_ = options.lipsync;
    lip_options_.fps = setup.corpus->fps;
    result_.lipsync_options = lip_options_;
    result_.lipsync_source = setup.space.lipsync.source;
    if (!lipsync_)
      result_.lipsync_warning =
          "lip-sync metrics skipped: no inner-lip / mouth-corner vertices could be found on rig " +
          quote(setup.space.rig->name()) + " (" + setup.space.lipsync.source +
          "); declare lip_inner_upper, lip_inner_lower, mouth_corner_left and mouth_corner_right in its "
          "regions file";
  }

  /// Scores every method on one utterance (`plotted`: keep its curves for the plots).
  void utterance(const TestSequence& seq, bool plotted, GroundTruthWriter* gt_writer,
                 ViewTake* view = nullptr) {
    const EvalSpace& space = setup_.space;
    const torch::Tensor gt = space.ground_truth(seq);
    if (gt_writer) gt_writer->write(seq, gt);
    view_ = view;
    if (view_) {
      view_->active = true;
      view_->seq = seq;
      view_->gt = gt;
    }
    // Unmeasured ground-truth frames (masked tracking gaps) are left out of the metrics: the
    // frame indices that stay, within the ground-truth length.
    const torch::Tensor measured = space.measured_frames(seq);
    torch::Tensor keep;
    if (measured.defined() && !measured.all().item<bool>()) {
      keep = measured.nonzero().squeeze(1);
      result_.masked_frames += measured.numel() - keep.numel();
    }
    LipCurves lc;
    if (lipsync_) {
      lc = gt_lip_curves(space, seq, gt, measured);
      result_.gt_lipsync_sequences.push_back(lc.score(seq.id, lc.gap_gt, lc.width_gt, lip_options_));
    }
    nlohmann::json pj;
    if (plotted) {
      pj["id"] = seq.id;
      pj["text"] = seq.text;
      if (lipsync_) {
        pj["lip_opening"]["GT"] = lc.gap_gt;
        nlohmann::json spans = nlohmann::json::array();
        for (const FrameSpan& b : lc.bilabials) spans.push_back({b.begin, b.end, b.phone});
        pj["bilabials"] = spans;
      }
    }
    for (size_t i = 0; i < methods_.size(); ++i) method_on(i, seq, gt, keep, lc, plotted ? &pj : nullptr);
    if (plotted) plots_.push_back(pj);
    result_.frames += seq.frames;
  }

  /// Test-set values: the reductions, DivStyles and the lip-sync threshold.
  void finish() {
    result_.sequences = static_cast<int64_t>(setup_.seqs.size());
    for (size_t i = 0; i < methods_.size(); ++i) {
      result_.methods[i].metrics = acc_[i].result();
      const auto& ds = result_.methods[i].div_styles;
      if (!ds.empty()) {
        double sum = 0;
        for (double x : ds) sum += x;
        result_.methods[i].DivStyles = sum / static_cast<double>(ds.size());
      }
    }
    if (lipsync_) finish_lipsync();
    for (auto& mr : result_.methods) mr.intervals = method_intervals(mr, options_.metrics);
  }

  const nlohmann::json& plots() const { return plots_; }
  bool lipsync() const { return lipsync_; }

 private:
  ViewTake* view_ = nullptr;  ///< collecting the current utterance for view/ (else null)
  void method_on(size_t i, const TestSequence& seq, const torch::Tensor& gt, const torch::Tensor& keep,
                 const LipCurves& lc, nlohmann::json* pj) {
    const EvalSpace& space = setup_.space;
    Method& m = *methods_[i];
    const torch::Tensor pred =
        checked_prediction(m, seq, m.samples(options_.samples), space, options_.metrics.seed);
    SequenceMetrics sm;
    if (keep.defined()) {
      // Frames past the prediction's end are not kept (sequence_metrics truncates to the shorter).
      const torch::Tensor k_in = keep.masked_select(keep < pred.size(1));
      sm = sequence_metrics(seq.id, gt.index_select(0, k_in), pred.index_select(1, k_in), space.regions,
                            options_.metrics);
    } else {
      sm = sequence_metrics(seq.id, gt, pred, space.regions, options_.metrics);
    }
    acc_[i].add(sm);
    // Rig units to the table's: mm for MVE, mm² for the squared lip error (1 when the rig has no scale).
    const double mm = space.mm_per_unit > 0 ? space.mm_per_unit : 1.0;
    const double lve_scale = options_.metrics.lip_error == LipError::kMaxSquared ? mm * mm : mm;
    if (view_) {
      const double T = static_cast<double>(std::max<int64_t>(sm.frames, 1));
      view_->preds.emplace_back(m.name(), pred[0].to(torch::kCPU, torch::kFloat).clone());
      const bool in_mm = space.mm_per_unit > 0;
      view_->metrics.push_back({{in_mm ? "MVE (mm)" : "MVE", sm.mve_sum / T * mm},
                                {in_mm ? "LVE (mm²)" : "LVE", sm.lve_sum / T * lve_scale}});
    }
    std::vector<double> gap;
    if (lipsync_) {
      gap = lip_gap_curve(pred[0], lc.tpl, space.lipsync);
      result_.methods[i].lipsync_sequences.push_back(
          lc.score(seq.id, gap, mouth_width_curve(pred[0], lc.tpl, space.lipsync), lip_options_));
    }
    if (pj != nullptr) {
      std::vector<double> lve = sm.lve_per_frame;
      for (double& x : lve) x *= lve_scale;
      (*pj)["lve"][m.name()] = lve;
      if (lipsync_) (*pj)["lip_opening"][m.name()] = gap;
    } else {
      sm.lve_per_frame.clear();
      sm.lve_per_frame.shrink_to_fit();
    }
    result_.methods[i].sequences.push_back(std::move(sm));
    const std::vector<std::string> conds =
        options_.diversity_styles ? m.conditions() : std::vector<std::string>{};
    if (conds.size() >= 2) {
      std::vector<torch::Tensor> per;
      int64_t T = -1;
      for (size_t ci = 0; ci < conds.size(); ++ci) {
        seed_prediction(options_.metrics.seed, m.name(), seq.id, 1 + ci);
        per.push_back(m.predict_condition(seq, conds[ci]));
        T = T < 0 ? per.back().size(0) : std::min(T, per.back().size(0));
      }
      for (auto& x : per) x = x.narrow(0, 0, T);
      result_.methods[i].div_styles.push_back(condition_diversity(torch::stack(per), space.vertices));
    }
  }

  void finish_lipsync() {
    const double tau = closure_threshold(result_.gt_lipsync_sequences, lip_options_.closure_fraction);
    std::vector<double> open, closed;
    double g0 = 0;
    for (const auto& q : result_.gt_lipsync_sequences) {
      open.insert(open.end(), q.open_gap_gt.begin(), q.open_gap_gt.end());
      closed.insert(closed.end(), q.min_gap_gt.begin(), q.min_gap_gt.end());
      g0 += q.neutral_gap;
    }
    result_.median_open_gap = percentile(open, 0.5);
    result_.closed_gap = percentile(closed, 0.5);
    if (!(result_.median_open_gap > result_.closed_gap)) {
      // Open vowels no wider than closures: the vertex sets or the vertical axis are wrong for this
      // rig, and every lip-sync number would be meaningless.
      result_.lipsync_warning = "lip-sync metrics not computed: the GT's median open-vowel gap (" +
                                std::to_string(result_.median_open_gap) +
                                ") is not above its median closure (" + std::to_string(result_.closed_gap) +
                                ") with the vertex sets " + setup_.space.lipsync.source +
                                "; declare lip_inner_upper/lower in the rig's regions file";
      lipsync_ = false;
      result_.gt_lipsync_sequences.clear();
      for (auto& mr : result_.methods) mr.lipsync_sequences.clear();
      return;
    }
    result_.neutral_gap = result_.gt_lipsync_sequences.empty()
                              ? std::numeric_limits<double>::quiet_NaN()
                              : g0 / static_cast<double>(result_.gt_lipsync_sequences.size());
    const double floor = pass_through_floor(result_.gt_lipsync_sequences, tau);
    result_.gt_lipsync = reduce_lipsync(result_.gt_lipsync_sequences, tau, floor);
    for (auto& mr : result_.methods) mr.lipsync = reduce_lipsync(mr.lipsync_sequences, tau, floor);
  }

  const Setup& setup_;
  const EvaluateOptions& options_;
  std::vector<std::unique_ptr<Method>>& methods_;
  EvaluationResult& result_;
  std::vector<MetricAccumulator> acc_;
  bool lipsync_;
  LipSyncOptions lip_options_;
  nlohmann::json plots_ = nlohmann::json::array();
};

/// Renders plots.json with matplotlib; the PNG paths, or "" and a warning when it fails.
std::vector<std::string> render_plots(const EvaluationResult& result, const Setup& setup,
                                      const EvaluateOptions& options, const nlohmann::json& plot_seqs,
                                      bool lipsync, std::string& warning) {
  namespace fs = std::filesystem;
  if (options.plot_sequences <= 0 || plot_seqs.empty()) return {};
  const fs::path out(options.out);
  const Units u = report_units(result, result.metrics.lip_error);
  nlohmann::json pd;
  pd["fps"] = setup.corpus->fps;
  pd["lve_unit"] = u.lip_name;
  pd["length_unit"] = setup.space.units.empty() ? "rig units" : setup.space.units;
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

/// What the CLI prints: paths, warnings and the key numbers of every method.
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
  nlohmann::json ms = nlohmann::json::object();
  for (auto it = rj["methods"].begin(); it != rj["methods"].end(); ++it) {
    const nlohmann::json& e = it.value();
    ms[it.key()] = {{"MVE", e["MVE"]},
                    {"LVE", e["LVE"]},
                    {"FDD", e["FDD"]},
                    {"Div", e["Div"]},
                    {"MEE", e["MEE"]},
                    {"CE", e["CE"]},
                    {"closure_rate", e["lipsync"]["closure_rate"]},
                    {"lag_median_ms", e["lipsync"]["lag_median_ms"]}};
  }
  if (lipsync)
    sum["lipsync_gt"] = {{"closure_rate", rj["lipsync"]["GT"]["closure_rate"]},
                         {"tau", rj["lipsync"]["tau"]}};
  sum["methods"] = ms;
  sum["units"] = rj["units"];
  return sum;
}

}  // namespace evaluator_detail

namespace evaluator_detail {

/// OUT/view/: the rig as a .glb (its neutral and 52 ARKit targets), each method's and GT's weights
/// (the rig's ARKit solve of the deltas, JSON [T][52]), the utterance's phones (TextGrid) and flite
/// speech with that timing, and view.json naming the panels with their MVE / LVE. "" or a warning.
std::string write_view(const std::string& dir, const EvalSpace& space, const ViewTake& v, int fps) {
  namespace fs = std::filesystem;
  if (!v.active) return "";
  if (!space.rig || !space.rig->faces().defined() || space.rig->faces().numel() == 0)
    return "view/ skipped: the rig has no faces to draw";
  const auto& present = space.rig->present();
  if (std::none_of(present.begin(), present.end(), [](bool b) { return b; }))
    return "view/ skipped: rig " + quote(space.rig->name()) + " has no ARKit shapes to drive a .glb with";
  if (v.gt.size(1) != space.rig->basis().size(1))
    return "view/ skipped: the deltas (" + std::to_string(v.gt.size(1) / 3) +
           " vertices) are not the rig's " + std::to_string(space.rig->basis().size(1) / 3) +
           " masked vertices";
  const std::string partial = dir + ".partial";
  fs::remove_all(partial);
  fs::create_directories(partial);
  const ArkitSolver solver(*space.rig, ExportOptions().solve);
  write_glb(partial + "/rig.glb", *space.rig, torch::zeros({1, 52}), GlbOptions{static_cast<double>(fps)});
  nlohmann::json panels = nlohmann::json::array();
  auto add = [&](const std::string& name, const torch::Tensor& deltas, nlohmann::json metrics, bool gt) {
    const ArkitSolveResult r = solver.solve(deltas);
    const torch::Tensor w = r.weights.contiguous();
    nlohmann::json rows = nlohmann::json::array();
    const float* x = w.data_ptr<float>();
    for (int64_t t = 0; t < w.size(0); ++t) {
      nlohmann::json row = nlohmann::json::array();
      for (int64_t k = 0; k < 52; ++k) row.push_back(std::round(1e5 * x[t * 52 + k]) / 1e5);
      rows.push_back(row);
    }
    const std::string file = std::to_string(panels.size()) + ".json";
    write_file_bytes(partial + "/" + file, rows.dump() + "\n");
    metrics["ARKit residual"] = r.rms_error;
    panels.push_back({{"name", name},
                      {"weights", file},
                      {"frames", w.size(0)},
                      {"ground_truth", gt},
                      {"subject", v.seq.subject_name},
                      {"metrics", metrics}});
  };
  add("GT", v.gt, nlohmann::json::object(), true);
  for (size_t i = 0; i < v.preds.size(); ++i) add(v.preds[i].first, v.preds[i].second, v.metrics[i], false);
  // The utterance's timing (the corpus alignment the methods were driven by), with its words where
  // flite's G2P of the transcript has the same phones.
  const std::vector<std::string>& ph = v.seq.aligned_phones.empty() ? v.seq.phones : v.seq.aligned_phones;
  const std::vector<int64_t>& du = v.seq.aligned_phones.empty() ? v.seq.durations : v.seq.aligned_durations;
  G2pResult timing;
  timing.fps = fps;
  int64_t f = 0;
  for (size_t k = 0; k < ph.size(); ++k) {
    G2pPhone p;
    p.phone = ph[k];
    p.start = static_cast<double>(f) / fps;
    f += du[k];
    p.end = static_cast<double>(f) / fps;
    timing.phones.push_back(p);
    timing.frames.push_back(du[k]);
  }
  timing.total_seconds = static_cast<double>(f) / fps;
  try {
    G2pOptions go;
    go.fps = fps;
    const G2pResult said = text_to_phones(v.seq.text, go);
    std::vector<size_t> spoken;  // indices of non-silence phones
    for (size_t k = 0; k < timing.phones.size(); ++k)
      if (!is_silence_label(timing.phones[k].phone) && timing.phones[k].phone != "sil") spoken.push_back(k);
    size_t n = 0;
    bool same = true;
    std::vector<G2pWord> words;
    for (const G2pWord& w : said.words) {
      if (n + static_cast<size_t>(w.num_phones) > spoken.size()) {
        same = false;
        break;
      }
      G2pWord out = w;
      out.first_phone = static_cast<int>(spoken[n]);
      out.start = timing.phones[spoken[n]].start;
      out.end = timing.phones[spoken[n + static_cast<size_t>(w.num_phones) - 1]].end;
      for (int j = 0; j < w.num_phones; ++j)
        timing.phones[spoken[n + static_cast<size_t>(j)]].word = static_cast<int>(words.size());
      words.push_back(out);
      n += static_cast<size_t>(w.num_phones);
    }
    if (same && n == spoken.size())
      timing.words = words;
    else
      for (auto& p : timing.phones) p.word = -1;
  } catch (const Error&) {
    for (auto& p : timing.phones) p.word = -1;
  }
  write_textgrid(partial + "/phones.TextGrid", timing_textgrid(timing));
  try {
    write_wav(partial + "/speech.wav", synthesize_speech(timing));
  } catch (const Error&) {
    // no speech for this timing (flite): the page plays without sound
  }
  const nlohmann::json vj = {{"title", v.seq.id + ": " + quote(v.seq.text, 80)},
                             {"utterance", v.seq.id},
                             {"text", v.seq.text},
                             {"fps", fps},
                             {"rig", "rig.glb"},
                             {"weights_from", "the rig's ARKit solve of each method's vertex deltas"},
                             {"panels", panels}};
  write_file_bytes(partial + "/view.json", vj.dump(2) + "\n");
  fs::remove_all(dir);
  fs::rename(partial, dir);
  return "";
}

}  // namespace evaluator_detail

EvaluationResult evaluate(const ExperimentConfig& config, const EvaluateOptions& options) {
  namespace fs = std::filesystem;
  namespace d = evaluator_detail;
  const auto t0 = std::chrono::steady_clock::now();
  const d::Setup setup = d::load_setup(config, options);
  std::vector<std::unique_ptr<Method>> methods = d::build_methods(setup, options);
  std::unique_ptr<GroundTruthWriter> gt_writer;
  if (!options.export_gt.empty())
    gt_writer = std::make_unique<GroundTruthWriter>(options.export_gt, setup.space);

  EvaluationResult result;
  result.units = setup.space.units;
  result.mm_per_unit = setup.space.mm_per_unit;
  d::Scorer scorer(setup, options, methods, result);
  d::ViewTake view;
  for (size_t s = 0; s < setup.seqs.size(); ++s)
    scorer.utterance(setup.seqs[s], static_cast<int64_t>(s) < options.plot_sequences, gt_writer.get(),
                     s == 0 && options.view ? &view : nullptr);
  scorer.finish();
  for (size_t i = 0; i < methods.size(); ++i) {
    result.methods[i].diagnostics = methods[i]->diagnostics();
    const nlohmann::json& dj = result.methods[i].diagnostics;
    if (dj.is_object() && dj.contains("code_accuracy"))
      spdlog::info(
          "evaluate: {}: code accuracy {:.3f} (frames x code slots whose code is the ground truth's)",
          result.methods[i].name, dj["code_accuracy"].get<double>());
  }
  result.metrics = options.metrics;
  result.corpus = config.data.root;
  result.durations = options.durations_tts ? "TTS (flite G2P)" : "alignments";
  result.latent = options.latent;
  result.fps = setup.corpus->fps;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  // Reports.
  claim_report_folder(options.out, ReportFolder::kEvaluation, "evaluate --out");  // checked again, marked
  const fs::path out(options.out);
  write_output((out / "table.md").string(), results_table_markdown(result), OutputLink::kReplace);
  write_output((out / "table.csv").string(), results_table_csv(result), OutputLink::kReplace);
  nlohmann::json rj = results_json(result);
  std::string plot_warning;
  const std::vector<std::string> plots =
      d::render_plots(result, setup, options, scorer.plots(), scorer.lipsync(), plot_warning);
  std::vector<std::string> warnings;
  const std::string view_warning = d::write_view((out / "view").string(), setup.space, view,
                                                 static_cast<int>(std::lround(setup.corpus->fps)));
  for (const std::string& w : {plot_warning, result.lipsync_warning, setup.cache_warning, view_warning})
    if (!w.empty()) warnings.push_back(w);
  if (!warnings.empty()) rj["warnings"] = warnings;
  write_output((out / "results.json").string(), rj.dump(2) + "\n", OutputLink::kReplace);
  result.summary = d::summary_json(result, options, rj, plots, warnings, scorer.lipsync());
  return result;
}

}  // namespace phonemenet
