#pragma once
/// What experiment_spec.cpp (the spec and the layered configs), experiment_runner.cpp (plan,
/// calibration, training, evaluation per seed) and experiment_report.cpp (the table over seeds and
/// the figures) share: the spec, the jobs and the Runner. Not installed (cmake/PhonemenetInstall.cmake leaves
/// *_internal.h out); the library's interface is experiment_runner.h.
#include <nlohmann/json.hpp>
#include <spdlog/sinks/sink.h>
#include <spdlog/spdlog.h>
#include <yaml-cpp/yaml.h>

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "evaluation/experiment_runner.h"
#include "evaluation/experiment_table.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/config.h"

namespace phonemenet {
namespace experiment_runner_detail {

namespace fs = std::filesystem;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// ---------------------------------------------------------------------------------------------
// The spec.

struct MethodSpec {
  std::string name, stage, overlay;  ///< overlay: absolute path or ""
  bool diagnose = false;             ///< evaluate's RUN/teacher_forced and RUN/vq_recon rows
};

struct EvalSpec {
  int64_t samples = 10, diversity_pairs = 5, plot_sequences = 3;
  bool unstressed_mean = false;  ///< `evaluate: {phoneme_mean_unstressed: true}`: that baseline row too
};

struct SynthSpec {
  std::string kind = "multi";
  int subjects = 4, sentences = 40, rate = 60;
  int64_t seed = 0;
  double held_out = 0.2;
  bool audio = true;
  double take_variation = 0;  ///< SynthOptions::take_variation (0: one fixed style per subject)
};

struct FigureSpec {
  bool enabled = true, video = true;
  std::string phone = "SH";
  int panel = 256;
};

struct ScaleSpec {
  std::string config;  ///< absolute path
  /// `sets: {METHOD: [key=value, ...]}`: overrides of one method at this scale (after its overlay),
  /// e.g. the pretrained encoder of the scale's sizes.
  std::map<std::string, std::vector<std::string>> sets;
  SynthSpec synth;
  EvalSpec evaluate;
  FigureSpec figures;
};

struct Spec {
  std::string file, dir;
  std::map<std::string, ScaleSpec> scales;
  std::vector<std::string> scale_names;
  std::string reference;
  std::vector<MethodSpec> methods;
};

/// The spec file (experiments/table2.yaml documents every key); ConfigError naming file:line:key.
Spec load_spec(const std::string& path);
/// The key of a `key=value` override ("" when malformed; apply_override reports it).
std::string override_key(const std::string& kv);
/// The scale's config ← the method's overlay ← the scale's sets of `method` ← the runner's keys ←
/// the user's --set; `name` labels it in messages.
ExperimentConfig layered_config(const Spec& spec, const ScaleSpec& scale, const std::string& overlay,
                                const std::string& name, const std::vector<std::string>& runner_sets,
                                const std::vector<std::string>& user_sets, const std::string& method = "");

// ---------------------------------------------------------------------------------------------
// Runs on disk.

/// Whether the stage's metrics.jsonl ends with its `end` line.
bool run_finished(const std::string& stage_dir);
/// "" when equal, else the first differing line of the two configs.
std::string first_difference(const std::string& a, const std::string& b);
/// A number, or null where it is not finite (a time or rate not measured).
nlohmann::json num(double v);
double seconds_since(std::chrono::steady_clock::time_point t0);

/// Keeps the trainer's stderr lines at warning level and drops the file sinks it adds.
class TrainingLogScope {
 public:
  explicit TrainingLogScope(bool quiet) {
    auto logger = spdlog::default_logger();
    sinks_ = logger->sinks();
    if (quiet && !sinks_.empty()) {
      level_ = sinks_.front()->level();
      sinks_.front()->set_level(std::max(level_, spdlog::level::warn));
      quiet_ = true;
    }
  }
  ~TrainingLogScope() {
    auto logger = spdlog::default_logger();
    logger->flush();
    logger->sinks() = sinks_;
    if (quiet_) sinks_.front()->set_level(level_);
  }
  TrainingLogScope(const TrainingLogScope&) = delete;
  TrainingLogScope& operator=(const TrainingLogScope&) = delete;

 private:
  std::vector<spdlog::sink_ptr> sinks_;
  spdlog::level::level_enum level_ = spdlog::level::info;
  bool quiet_ = false;
};

// ---------------------------------------------------------------------------------------------
// The plan.

struct Job {
  int64_t seed = 0;
  /// "stage1" for the shared VQ-VAE, "stage1_NAME" for method NAME's own one (its stage-1 keys differ)
  std::string method, stage;
  std::string spec_method;  ///< the method whose overlay and sets it takes ("" for the shared stage 1)
  ExperimentConfig cfg;
  std::string run_dir, stage_dir;
  std::string rel_run, rel_vq;  ///< its run folder and the stage 1 it reads, relative to seed_S
  std::string state;            ///< finished | resume | new
  double estimate_s = kNaN, measured_s = kNaN;
};

struct Estimate {
  double seconds = kNaN, samples_per_s = kNaN;
  int64_t parameters = 0, trainable = 0, steps_per_epoch = 0, epochs = 0;
  std::string config_checksum;  ///< of seed 0's config: a later invocation reuses a matching estimate
};
class Runner {
 public:
  explicit Runner(const ExperimentRunOptions& o) : o_(o), spec_(load_spec(o.spec)) {}

  ExperimentRunResult run();

 private:
  void check_overrides() const;
  /// The spec's method `name` (nullptr for "": the shared stage 1).
  const MethodSpec* method_spec(const std::string& name) const;
  std::vector<std::string> runner_sets(int64_t seed, const std::string& run_dir,
                                       const std::string& vq_run) const;
  void prepare_corpus_dir(const ExperimentConfig& probe);
  void plan();
  void calibrate();
  std::set<std::string> absent_encoders_;  ///< encoder files a dry run estimates without (run())
  bool train_all();
  nlohmann::json evaluation_inputs(int64_t seed, const ExperimentConfig& cfg) const;
  std::vector<SeedEvaluation> evaluate_all();
  /// zero, phoneme_mean (and phoneme_mean_unstressed when the spec asks): the rows every table has.
  std::vector<std::string> baseline_rows() const;
  /// The table over seeds (table.md, table.csv, results.json) and the figures (experiment_report.cpp).
  void report(const std::vector<SeedEvaluation>& seeds);
  /// table.md's training-time section: per method, its stage, parameters, estimate and measured time.
  std::string training_time_markdown() const;
  /// results.json: the plan, the table, the metric descriptions, the training times.
  nlohmann::json report_json(const ExperimentTable& t) const;
  /// figures/: the bars, Figures 7 and 8 of seed 0, seed 0's lip-opening plot (into figures_).
  void draw_figures();
  void write_plan() const;
  nlohmann::json plan_json() const;

  ExperimentRunOptions o_;
  Spec spec_;
  ScaleSpec scale_;
  std::string out_, corpus_root_;
  int64_t base_seed_ = 0;
  std::vector<Job> jobs_;
  std::map<std::string, Estimate> estimates_;  ///< by method
  std::map<std::string, std::string> stage_of_;
  nlohmann::json previous_;        ///< experiment.json of an earlier invocation (measured times)
  std::string seed0_fingerprint_;  ///< seed 0's evaluation inputs (the figures are drawn from its runs)
  std::vector<std::string> figures_;
  std::vector<std::string> warnings_;
};

}  // namespace experiment_runner_detail
}  // namespace phonemenet
