// `experiment run`'s report (experiment_runner_internal.h Runner::report): the table over seeds
// (table.md, table.csv, results.json) and the figures.
#include <cmath>
#include <filesystem>
#include <sstream>

#include "evaluation/experiment_figures.h"
#include "evaluation/experiment_runner_internal.h"
#include "evaluation/experiment_table.h"
#include "evaluation/metric_table.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/process.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {
namespace experiment_runner_detail {

namespace experiment_report_detail {

/// Measured training seconds per method, over every seed.
std::map<std::string, std::vector<double>> measured_times(const std::vector<Job>& jobs) {
  std::map<std::string, std::vector<double>> measured;
  for (const auto& j : jobs)
    if (std::isfinite(j.measured_s)) measured[j.method].push_back(j.measured_s);
  return measured;
}

/// The jobs of one seed in training order: stage1, then each method (after its own stage 1, if any).
std::vector<std::string> training_order(const std::vector<Job>& jobs) {
  std::vector<std::string> order;
  for (const auto& j : jobs)
    if (j.seed == 0) order.push_back(j.method);
  return order;
}

}  // namespace experiment_report_detail

std::string Runner::training_time_markdown() const {
  const auto measured = experiment_report_detail::measured_times(jobs_);
  std::ostringstream md;
  md << "\nTraining time per method (this machine; per seed):\n\n| Method | Stage | Parameters | Estimate | "
        "Measured (mean over seeds) |\n|---|---|---:|---:|---:|\n";
  double total = 0;
  for (const auto& name : experiment_report_detail::training_order(jobs_)) {
    const auto e = estimates_.find(name);
    const auto mit = measured.find(name);
    double mean = kNaN;
    if (mit != measured.end() && !mit->second.empty()) {
      mean = 0;
      for (double x : mit->second) mean += x;
      total += mean;
      mean /= static_cast<double>(mit->second.size());
    }
    const auto st = stage_of_.find(name);
    md << "| " << name << " | " << (st != stage_of_.end() ? st->second : "") << " | "
       << (e != estimates_.end() ? std::to_string(e->second.parameters) : "?") << " | "
       << (e != estimates_.end() ? format_duration(e->second.seconds) : "?") << " | " << format_duration(mean)
       << " |\n";
  }
  md << "\nTotal training time over every seed: " << format_duration(total) << ".\n";
  return md.str();
}

nlohmann::json Runner::report_json(const ExperimentTable& t) const {
  nlohmann::json rj;
  rj["experiment"] = plan_json();
  rj["seeds"] = t.seeds;
  rj["utterances"] = t.utterances;
  rj["units"] = t.units;
  rj["reference"] = t.reference;
  rj["protocol"] = {{"bootstrap",
                     "95 % percentile bootstrap over the test utterances, every seed of an utterance "
                     "kept together, " +
                         std::to_string(t.resamples) + " resamples"},
                    {"paired",
                     "method - reference on the same utterances and seeds; significant = the 95 % "
                     "interval excludes 0"},
                    {"std", "sample standard deviation over seeds (n - 1)"},
                    {"units", "MVE, Div in mm (or rig units); LVE, MEE, CE, FDD squared; closure in %"}};
  // What each metric is (title, unit, which way is better), from the metric table: the plots read it.
  rj["metrics"] = experiment_metrics_json(t.units.empty() ? "rig units" : t.units, t.lip_error);
  rj["methods"] = experiment_table_json(t);
  nlohmann::json method_order = nlohmann::json::array();
  for (const auto& m : t.methods) method_order.push_back(m.name);
  rj["method_order"] = method_order;  // the table's row order (JSON objects are unordered)
  const auto measured = experiment_report_detail::measured_times(jobs_);
  nlohmann::json timing = nlohmann::json::object();
  for (const auto& name : experiment_report_detail::training_order(jobs_)) {
    nlohmann::json per = nlohmann::json::array();
    if (const auto mit = measured.find(name); mit != measured.end())
      for (double x : mit->second) per.push_back(num(x));
    const auto e = estimates_.find(name);
    timing[name] = {{"measured_s", per},
                    {"estimate_s", e != estimates_.end() ? num(e->second.seconds) : nullptr}};
  }
  rj["training_time"] = timing;
  if (!warnings_.empty()) rj["warnings"] = warnings_;
  return rj;
}

void Runner::draw_figures() {
  // Bars per metric (from results.json) and the lip-opening plot of seed 0.
  const fs::path fig = fs::path(out_) / "figures";
  fs::create_directories(fig);
  const int rc = run_bundled_script(
      o_.python, "scripts/plot_experiment.py", (fig / "plot_experiment.py").string(),
      {out_ + "/results.json", fig.string()}, (fig / "plot_experiment.log").string(), /*keep=*/true);
  if (rc == 0) {
    figures_ = {(fig / "bars.png").string()};
  } else {
    warnings_.push_back("figures skipped: " + o_.python + " plot_experiment.py failed (see " +
                        (fig / "plot_experiment.log").string() + "; needs python3-matplotlib)");
  }
  // Figures 7 and 8 from seed 0's runs.
  if (scale_.figures.enabled) {
    const std::string seed_dir = out_ + "/seed_0";
    // Drawn again when seed 0's evaluation inputs or the spec's figures settings differ from the
    // ones recorded in .figures_done (or it is missing or damaged).
    const std::string done = (fig / ".figures_done").string();
    const nlohmann::json want = {{"evaluation", seed0_fingerprint_},
                                 {"figures",
                                  {{"phone", scale_.figures.phone},
                                   {"panel", scale_.figures.panel},
                                   {"video", scale_.figures.video}}}};
    nlohmann::json drawn;
    if (fs::exists(done)) drawn = nlohmann::json::parse(read_file_bytes(done), nullptr, false);
    const bool fresh = drawn.is_object() && drawn.value("inputs", nlohmann::json()) == want &&
                       drawn.contains("files") && drawn["files"].is_array();
    if (!fresh) {
      ComparisonFigureOptions fo;
      fo.out = fig.string();
      for (const auto& m : spec_.methods) fo.runs.push_back(seed_dir + "/" + m.name);
      fo.phone = scale_.figures.phone;
      fo.panel = scale_.figures.panel;
      fo.video = scale_.figures.video;
      ExperimentConfig cfg =
          layered_config(spec_, scale_, "", "figures",
                         runner_sets(0, seed_dir + "/stage1", seed_dir + "/stage1/vqvae"), o_.overrides);
      try {
        const auto t0 = std::chrono::steady_clock::now();
        const ComparisonFigures f = render_comparison_figures(cfg, fo);
        for (const auto& w : f.warnings) warnings_.push_back(w);
        drawn = {{"inputs", want}, {"files", f.files}};
        write_output(done, drawn.dump() + "\n", OutputLink::kReplace);
        spdlog::info("experiment: figures 7 and 8 ({}) drawn in {}", f.utterance,
                     format_duration(seconds_since(t0)));
      } catch (const DataError& e) {
        warnings_.push_back(std::string("figures 7 and 8 skipped: ") + e.what());
      }
    }
    if (drawn.is_object() && drawn.contains("files") && drawn["files"].is_array())
      for (const auto& f : drawn["files"])
        if (f.is_string()) figures_.push_back(f.get<std::string>());
  }
  const fs::path lip = fs::path(out_) / "seed_0" / "eval" / "lip_opening.png";
  if (fs::exists(lip)) {
    write_output((fig / "lip_opening.png").string(), read_file_bytes(lip.string()), OutputLink::kReplace);
    figures_.push_back((fig / "lip_opening.png").string());
  }
}

void Runner::report(const std::vector<SeedEvaluation>& seeds) {
  // Rows: the baselines, then the spec's methods, each followed by its diagnostic rows.
  std::vector<std::string> rows = baseline_rows();
  for (const auto& m : spec_.methods)
    for (const char* suffix : {"", "/teacher_forced", "/train_fed", "/vq_recon"})
      rows.push_back(m.name + suffix);
  const ExperimentTable t = aggregate_seeds(seeds, spec_.reference, rows);
  std::vector<std::string> own_stage1;  // methods whose stage-1 keys differ: their own stage 1
  for (const auto& j : jobs_)
    if (j.seed == 0 && j.stage == "vqvae" && !j.spec_method.empty()) own_stage1.push_back(j.spec_method);
  std::ostringstream md;
  md << "# Experiment: " << fs::path(spec_.file).filename().string() << ", scale " << o_.scale << "\n\n";
  md << "Corpus `" << corpus_root_ << "`; " << t.seeds.size() << " seeds; " << t.utterances
     << " test utterances; stage 1 trained once per seed and shared by every method of that seed";
  if (!own_stage1.empty())
    md << " except " << join(own_stage1, ", ")
       << ", whose stage-1 keys (model.vqvae, train.vqvae) differ: each trains its own (seed_S/NAME/vqvae)";
  md << ". Command: `" << o_.command_line << "`.\n\n";
  md << experiment_table_markdown(t);
  md << training_time_markdown();
  write_output(out_ + "/results.json", report_json(t).dump(2) + "\n", OutputLink::kReplace);
  write_output(out_ + "/table.csv", experiment_table_csv(t), OutputLink::kReplace);
  draw_figures();
  if (!figures_.empty()) {
    md << "\nFigures:";
    for (const auto& f : figures_) md << " `" << fs::path(f).lexically_relative(out_).string() << "`";
    md << "\n";
  }
  if (!warnings_.empty()) {
    md << "\nWarnings:\n\n";
    for (const auto& w : warnings_) md << "- " << w << "\n";
  }
  write_output(out_ + "/table.md", md.str(), OutputLink::kReplace);
}

}  // namespace experiment_runner_detail
}  // namespace phonemenet
