#include "evaluation/evaluator.h"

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
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/rng.h"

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

fig, axes = grid(len(seqs))
for ax, s in zip(axes, seqs):
    for name, ys in s["lve"].items():
        ax.plot([i / fps for i in range(len(ys))], ys, label=name, linewidth=1.2)
    ax.set_title(s["id"], fontsize=9)
    ax.set_ylabel("lip error (" + data["lve_unit"] + ")")
    ax.grid(alpha=0.3)
axes[-1].set_xlabel("time (s)")
axes[0].legend(fontsize=8, ncol=4)
fig.suptitle("Per-frame lip vertex error (max over lip vertices)")
fig.tight_layout()
fig.savefig(out + "/lve_per_frame.png", dpi=90)

fig, axes = grid(len(seqs))
for ax, s in zip(axes, seqs):
    for name, ys in s["lip_opening"].items():
        style = dict(color="black", linewidth=2.0) if name == "GT" else dict(linewidth=1.2)
        ax.plot([i / fps for i in range(len(ys))], ys, label=name, **style)
    ax.set_title(s["id"] + ": " + s.get("text", "")[:90], fontsize=9)
    ax.set_ylabel("opening (" + data["length_unit"] + ")")
    ax.grid(alpha=0.3)
axes[-1].set_xlabel("time (s)")
axes[0].legend(fontsize=8, ncol=4)
fig.suptitle("Lip opening: mean upper-lip minus mean lower-lip height (GT vs methods)")
fig.tight_layout()
fig.savefig(out + "/lip_opening.png", dpi=90)
)PY";

/// Upper and lower central lip vertices (indices into the delta vertices) from a template [V, 3].
struct LipPair {
  std::vector<int64_t> upper, lower;
};

LipPair lip_groups(const torch::Tensor& tpl, const std::vector<int64_t>& lips) {
  const torch::Tensor p = tpl.index_select(0, torch::tensor(lips, torch::kInt64)).to(torch::kFloat64);
  const double xmin = p.select(1, 0).min().item<double>(), xmax = p.select(1, 0).max().item<double>();
  const double cx = 0.5 * (xmin + xmax), half = 0.2 * (xmax - xmin);
  std::vector<int64_t> central;
  double ysum = 0;
  for (size_t i = 0; i < lips.size(); ++i) {
    const double x = p[static_cast<int64_t>(i)][0].item<double>();
    if (std::abs(x - cx) <= half) {
      central.push_back(static_cast<int64_t>(i));
      ysum += p[static_cast<int64_t>(i)][1].item<double>();
    }
  }
  LipPair g;
  if (central.empty()) return g;
  const double cy = ysum / static_cast<double>(central.size());
  for (int64_t i : central)
    (p[i][1].item<double>() >= cy ? g.upper : g.lower).push_back(lips[static_cast<size_t>(i)]);
  return g;
}

/// Lip opening per frame: mean y of the upper group − mean y of the lower group, positions =
/// template + deltas ([T, V*3]).
std::vector<double> lip_opening(const torch::Tensor& deltas, const torch::Tensor& tpl, const LipPair& g) {
  std::vector<double> out;
  if (g.upper.empty() || g.lower.empty()) return out;
  const int64_t T = deltas.size(0);
  const torch::Tensor pos =
      deltas.to(torch::kFloat64).view({T, -1, 3}) + tpl.to(torch::kFloat64).unsqueeze(0);
  const torch::Tensor y = pos.select(2, 1);
  const torch::Tensor up = y.index_select(1, torch::tensor(g.upper, torch::kInt64)).mean(1);
  const torch::Tensor lo = y.index_select(1, torch::tensor(g.lower, torch::kInt64)).mean(1);
  const torch::Tensor d = (up - lo).contiguous();
  out.assign(d.data_ptr<double>(), d.data_ptr<double>() + T);
  return out;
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

nlohmann::json json_number(double v) {
  return std::isnan(v) ? nlohmann::json(nullptr) : nlohmann::json(v);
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
      << " fps; phone durations from the " << r.durations << ".\n\n";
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
  return m.str();
}

std::string results_table_csv(const EvaluationResult& r) {
  const evaluator_detail::Units u = evaluator_detail::report_units(r, r.metrics.lip_error);
  const std::string L = r.mm_per_unit > 0 ? "mm" : (r.units.empty() ? "units" : r.units);
  const std::string S = L + "2";
  const std::string LL = r.metrics.lip_error == LipError::kMaxSquared ? S : L;
  std::ostringstream c;
  c << "method,MVE_" << L << ",LVE_" << LL << ",FDD_" << S << ",Div_" << L << ",MEE_" << LL << ",CE_" << LL
    << ",FDD_abs_" << S << ",DivAll_" << L << ",samples,sequences,frames\n";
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
      << "," << m.frames << "\n";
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
  j["protocol"] = {{"corpus", r.corpus},
                   {"split", "test"},
                   {"durations", r.durations},
                   {"fps", r.fps},
                   {"lip_error", lip_error_name(r.metrics.lip_error)},
                   {"averaging", averaging_name(r.metrics.averaging)},
                   {"diversity_pairs", r.metrics.diversity_pairs},
                   {"seed", r.metrics.seed}};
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
      per[s.id] = q;
    }
    e["per_sequence"] = per;
    methods[mr.name] = e;
  }
  j["methods"] = methods;
  return j;
}

EvaluationResult evaluate(const ExperimentConfig& config, const EvaluateOptions& options) {
  namespace fs = std::filesystem;
  using evaluator_detail::lip_groups;
  using evaluator_detail::lip_opening;
  using evaluator_detail::LipPair;
  const auto t0 = std::chrono::steady_clock::now();
  if (options.out.empty()) throw ConfigError("evaluate: --out is required");
  if (options.samples < 1)
    throw ConfigError("evaluate: --samples must be >= 1, got " + std::to_string(options.samples));
  check_diversity_samples(options.samples, options.metrics, "--samples");

  auto rig = std::make_shared<const BlendshapeRig>(BlendshapeRig::load(config.data.rig));
  VertexLayout layout;
  if (config.data.format == "meshes") {
    layout.num_vertices = rig->num_vertices();
    layout.mask = rig->mask();
  }
  const PrepareResult prepared =
      prepare_corpus(config.data, corpus_cache_path(config.data, config.run.dir), layout);
  auto corpus = std::make_shared<const PreparedCorpus>(prepared.corpus);
  const EvalSpace space = make_eval_space(corpus, rig, config.data, options.lip_region, options.upper_region);
  std::vector<TestSequence> seqs = test_sequences(*corpus, Split::kTest);
  if (seqs.empty()) throw DataError("evaluate: the test split of " + quote(config.data.root) + " is empty");
  if (options.durations_tts) use_tts_durations(seqs, corpus->fps);
  const int64_t tolerance =
      options.frame_tolerance >= 0 ? options.frame_tolerance : config.data.frame_tolerance;

  // Methods: baselines, runs, external folders (external ones validate their file lists now).
  std::vector<std::unique_ptr<Method>> methods;
  if (options.baselines) {
    methods.push_back(make_zero_method(space));
    methods.push_back(make_phoneme_mean_method(space));
  }
  for (const auto& run : options.runs) {
    if (!options.run_factory)
      throw ConfigError("--run " + quote(run) + ": loading trained runs is not available in this build");
    for (auto& m : options.run_factory(run, space)) methods.push_back(std::move(m));
  }
  for (const auto& [name, dir] : options.methods)
    methods.push_back(make_external_method(name, dir, space, seqs, tolerance, options.metrics));
  std::set<std::string> names;
  for (const auto& m : methods) {
    if (!names.insert(m->name()).second)
      throw ConfigError("evaluate: two methods are named " + quote(m->name()) +
                        " (use --method OTHER_NAME=DIR)");
    const std::string what = m->source().empty() ? m->name() : m->name() + " (" + m->source() + ")";
    check_diversity_samples(m->samples(options.samples), options.metrics, what);
  }

  std::unique_ptr<GroundTruthWriter> gt_writer;
  if (!options.export_gt.empty()) gt_writer = std::make_unique<GroundTruthWriter>(options.export_gt, space);

  EvaluationResult result;
  result.units = space.units;
  result.mm_per_unit = space.mm_per_unit;
  std::vector<MetricAccumulator> acc(methods.size(), MetricAccumulator(options.metrics.averaging));
  result.methods.resize(methods.size());
  for (size_t i = 0; i < methods.size(); ++i) {
    result.methods[i].name = methods[i]->name();
    result.methods[i].source = methods[i]->source();
    result.methods[i].deterministic = methods[i]->deterministic();
  }
  nlohmann::json plot_seqs = nlohmann::json::array();
  for (size_t s = 0; s < seqs.size(); ++s) {
    const TestSequence& seq = seqs[s];
    const torch::Tensor gt = space.ground_truth(seq);
    if (gt_writer) gt_writer->write(seq, gt);
    // Unmeasured ground-truth frames (masked tracking gaps) are left out of the metrics: the
    // frame indices that stay, within the ground-truth length.
    const torch::Tensor measured = space.measured_frames(seq);
    torch::Tensor keep;
    if (measured.defined() && !measured.all().item<bool>()) {
      keep = measured.nonzero().squeeze(1);
      result.masked_frames += measured.numel() - keep.numel();
    }
    const bool plotted = static_cast<int64_t>(s) < options.plot_sequences;
    nlohmann::json pj;
    LipPair lips;
    torch::Tensor tpl;
    if (plotted) {
      tpl = space.delta_template(seq.subject);
      lips = lip_groups(tpl, space.regions.lips);
      pj["id"] = seq.id;
      pj["text"] = seq.text;
      pj["lip_opening"]["GT"] = lip_opening(gt, tpl, lips);
    }
    for (size_t i = 0; i < methods.size(); ++i) {
      const int64_t k = methods[i]->samples(options.samples);
      evaluator_detail::seed_prediction(options.metrics.seed, methods[i]->name(), seq.id, 0);
      torch::Tensor pred = methods[i]->predict(seq, k);
      if (pred.dim() == 2) pred = pred.unsqueeze(0);
      TORCH_CHECK(pred.dim() == 3 && pred.size(0) == k && pred.size(2) == space.dim(), "method ",
                  methods[i]->name(), " returned ", pred.sizes(), " for ", seq.id, ", expected [", k, ", T, ",
                  space.dim(), "]");
      SequenceMetrics sm;
      if (keep.defined()) {
        // Frames past the prediction's end are not kept (sequence_metrics truncates to the shorter).
        const torch::Tensor k_in = keep.masked_select(keep < pred.size(1));
        sm = sequence_metrics(seq.id, gt.index_select(0, k_in), pred.index_select(1, k_in), space.regions,
                              options.metrics);
      } else {
        sm = sequence_metrics(seq.id, gt, pred, space.regions, options.metrics);
      }
      acc[i].add(sm);
      if (plotted) {
        const double scale = options.metrics.lip_error == LipError::kMaxSquared
                                 ? (space.mm_per_unit > 0 ? space.mm_per_unit * space.mm_per_unit : 1.0)
                                 : (space.mm_per_unit > 0 ? space.mm_per_unit : 1.0);
        std::vector<double> lve = sm.lve_per_frame;
        for (double& x : lve) x *= scale;
        pj["lve"][methods[i]->name()] = lve;
        pj["lip_opening"][methods[i]->name()] = lip_opening(pred[0], tpl, lips);
      } else {
        sm.lve_per_frame.clear();
        sm.lve_per_frame.shrink_to_fit();
      }
      result.methods[i].sequences.push_back(std::move(sm));
      const std::vector<std::string> conds =
          options.diversity_styles ? methods[i]->conditions() : std::vector<std::string>{};
      if (conds.size() >= 2) {
        std::vector<torch::Tensor> per;
        int64_t T = -1;
        for (size_t ci = 0; ci < conds.size(); ++ci) {
          evaluator_detail::seed_prediction(options.metrics.seed, methods[i]->name(), seq.id, 1 + ci);
          per.push_back(methods[i]->predict_condition(seq, conds[ci]));
          T = T < 0 ? per.back().size(0) : std::min(T, per.back().size(0));
        }
        for (auto& x : per) x = x.narrow(0, 0, T);
        result.methods[i].div_styles.push_back(condition_diversity(torch::stack(per), space.vertices));
      }
    }
    if (plotted) plot_seqs.push_back(pj);
    result.frames += seq.frames;
  }
  result.sequences = static_cast<int64_t>(seqs.size());
  for (size_t i = 0; i < methods.size(); ++i) {
    result.methods[i].metrics = acc[i].result();
    const auto& ds = result.methods[i].div_styles;
    if (!ds.empty()) {
      double sum = 0;
      for (double x : ds) sum += x;
      result.methods[i].DivStyles = sum / static_cast<double>(ds.size());
    }
  }

  result.metrics = options.metrics;
  result.corpus = config.data.root;
  result.durations = options.durations_tts ? "TTS (flite G2P)" : "alignments";
  result.fps = corpus->fps;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  // Reports.
  fs::create_directories(options.out);
  const fs::path out(options.out);
  write_file_bytes((out / "table.md").string(), results_table_markdown(result));
  write_file_bytes((out / "table.csv").string(), results_table_csv(result));
  nlohmann::json rj = results_json(result);
  std::vector<std::string> plots;
  std::string plot_warning;
  if (options.plot_sequences > 0 && !plot_seqs.empty()) {
    const evaluator_detail::Units u = evaluator_detail::report_units(result, result.metrics.lip_error);
    nlohmann::json pd;
    pd["fps"] = corpus->fps;
    pd["lve_unit"] = u.lip_name;
    pd["length_unit"] = space.units.empty() ? "rig units" : space.units;
    pd["sequences"] = plot_seqs;
    write_file_bytes((out / "plots.json").string(), pd.dump() + "\n");
    write_file_bytes((out / "plot_eval.py").string(), evaluator_detail::kPlotScript);
    const std::string cmd = options.python + " '" + (out / "plot_eval.py").string() + "' '" +
                            (out / "plots.json").string() + "' '" + out.string() + "' > '" +
                            (out / "plot_eval.log").string() + "' 2>&1";
    const int rc = std::system(cmd.c_str());
    if (rc == 0) {
      plots = {(out / "lve_per_frame.png").string(), (out / "lip_opening.png").string()};
    } else {
      plot_warning = "plots skipped: " + options.python + " plot_eval.py failed (see " +
                     (out / "plot_eval.log").string() + "; needs python3-matplotlib)";
    }
  }
  if (!plot_warning.empty()) rj["warnings"] = {plot_warning};
  write_file_bytes((out / "results.json").string(), rj.dump(2) + "\n");

  nlohmann::json sum;
  sum["out"] = options.out;
  sum["table"] = (out / "table.md").string();
  sum["results"] = (out / "results.json").string();
  sum["plots"] = plots;
  if (!plot_warning.empty()) sum["warnings"] = {plot_warning};
  if (gt_writer) sum["export_gt"] = options.export_gt;
  sum["sequences"] = result.sequences;
  sum["frames"] = result.frames;
  sum["masked_frames"] = result.masked_frames;
  sum["seconds"] = result.seconds;
  nlohmann::json ms = nlohmann::json::object();
  for (auto it = rj["methods"].begin(); it != rj["methods"].end(); ++it) {
    const nlohmann::json& e = it.value();
    ms[it.key()] = {{"MVE", e["MVE"]}, {"LVE", e["LVE"]}, {"FDD", e["FDD"]},
                    {"Div", e["Div"]}, {"MEE", e["MEE"]}, {"CE", e["CE"]}};
  }
  sum["methods"] = ms;
  sum["units"] = rj["units"];
  result.summary = sum;
  return result;
}

}  // namespace phonemenet
