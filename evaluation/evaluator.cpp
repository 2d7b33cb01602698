// The evaluate() loop (evaluator.h): the test utterances one at a time, every method scored on
// each; the reports are evaluation_report.cpp's, OUT/view/ evaluation_view.cpp's.
#include "evaluation/evaluator.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <set>

#include "datasets/cache.h"
#include "evaluation/evaluator_internal.h"
#include "evaluation/experiment_output.h"
#include "evaluation/metric_table.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

namespace evaluator_detail {

namespace fs = std::filesystem;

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

/// Seeds LibTorch's generator for one prediction: a pure function of (--seed, method, utterance,
/// purpose), so a row's numbers do not depend on which other rows (and how many models, whose
/// construction draws random numbers) are evaluated beside it.
void seed_prediction(uint64_t seed, const std::string& method, const std::string& utterance,
                     uint64_t purpose) {
  const uint64_t s = derive_seed(seed, {fnv1a_64(method), fnv1a_64(utterance), purpose});
  torch::manual_seed(s >> 1);  // a 63-bit value: LibTorch stores the seed as uint64, CUDA as int64
}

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
    for (auto& mr : result_.methods) mr.intervals = metric_intervals(mr, options_.metrics);
  }

  const nlohmann::json& plots() const { return plots_; }
  bool lipsync() const { return lipsync_; }

 private:
  ViewTake* view_ = nullptr;  ///< collecting the current utterance for view/ (else null)

  /// The metrics add_metric added (metric_table.h): each one's function on the same frames
  /// sequence_metrics scored (measured frames, truncated to the shorter), into sm.extra.
  void added_metrics(SequenceMetrics& sm, const torch::Tensor& gt, const torch::Tensor& pred,
                     const torch::Tensor& keep) const {
    torch::Tensor g, p;
    for (const MetricDef& d : metric_table()) {
      if (!d.compute || (d.stochastic && sm.samples < 2)) continue;
      if (!g.defined()) {
        g = gt.to(torch::kCPU, torch::kFloat);
        p = pred.to(torch::kCPU, torch::kFloat);
        if (keep.defined()) {
          const torch::Tensor k_in = keep.masked_select(keep < p.size(1));
          g = g.index_select(0, k_in);
          p = p.index_select(1, k_in);
        }
        const int64_t T = std::min(g.size(0), p.size(1));
        g = g.narrow(0, 0, T).contiguous();
        p = p.narrow(1, 0, T).contiguous();
      }
      const double v = d.compute(g, p, setup_.space.regions);
      if (!std::isfinite(v))
        throw DataError("evaluate: metric " + quote(d.key) + " is not a finite number for utterance " +
                        quote(sm.id));
      sm.extra[d.key] = v;
    }
  }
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
    added_metrics(sm, gt, pred, keep);
    acc_[i].add(sm);
    // Rig units to the table's: mm for MVE, mm² for the squared lip error (1 when the rig has no scale).
    const LipError lip = options_.metrics.lip_error;
    const double lve_scale = metric_scale(MetricUnit::kLipError, lip, space.mm_per_unit, "", false).factor;
    if (view_) {
      view_->preds.emplace_back(m.name(), pred[0].to(torch::kCPU, torch::kFloat).clone());
      nlohmann::json numbers = nlohmann::json::object();
      for (const MetricDef* d : metrics_shown(kMetricView)) {
        const MetricScale sc = metric_scale(d->unit, lip, space.mm_per_unit, "mm", false);
        const double v = sm.frames > 0 ? metric_sequence_value(*d, sm) : 0.0;
        numbers[space.mm_per_unit > 0 && !sc.name.empty() ? d->title + " (" + sc.name + ")" : d->title] =
            v * sc.factor;
      }
      view_->metrics.push_back(numbers);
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
  const std::vector<std::string> plots = d::render_plots(result, options, scorer.plots(), setup.corpus->fps,
                                                         setup.space.units, scorer.lipsync(), plot_warning);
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
