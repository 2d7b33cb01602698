// `phonemenet experiment run` (experiment_runner.h): plan → calibration → training → evaluation
// per seed; the spec is read by experiment_spec.cpp, the report written by experiment_report.cpp.
#include "evaluation/experiment_runner.h"

#include <spdlog/sinks/sink.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <utility>

#include "datasets/synthetic/corpus_writer.h"
#include "evaluation/evaluator.h"
#include "evaluation/experiment_output.h"
#include "evaluation/experiment_runner_internal.h"
#include "evaluation/experiment_table.h"
#include "evaluation/run_method.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/process.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/train/train_run.h"

namespace phonemenet {

namespace experiment_runner_detail {

// ---------------------------------------------------------------------------------------------
// Runs on disk.

bool run_finished(const std::string& stage_dir) {
  std::ifstream in(stage_dir + "/metrics.jsonl");
  if (!in) return false;
  std::string line, last;
  while (std::getline(in, line))
    if (!trim(line).empty()) last = line;
  try {
    return !last.empty() && nlohmann::json::parse(last).value("kind", std::string()) == "end";
  } catch (const nlohmann::json::exception&) {
    return false;
  }
}

std::string first_difference(const std::string& a, const std::string& b) {
  std::istringstream x(a), y(b);
  std::string la, lb;
  int n = 0;
  while (true) {
    const bool ga = static_cast<bool>(std::getline(x, la)), gb = static_cast<bool>(std::getline(y, lb));
    ++n;
    if (!ga && !gb) return "";
    if (!ga) la = "(end)";
    if (!gb) lb = "(end)";
    if (la != lb)
      return "line " + std::to_string(n) + ": " + quote(trim(la)) + " there, " + quote(trim(lb)) + " now";
  }
}

nlohmann::json num(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

void Runner::check_overrides() const {
  for (const auto& kv : o_.overrides) {
    const std::string key = override_key(kv);
    for (const char* owned : {"run.dir", "run.seed", "model.vqvae_run", "data.cache_dir"})
      if (key == owned)
        throw ConfigError(
            "--set " + quote(kv) + ": " + owned +
            " is set by the experiment runner (DIR/seed_S/METHOD, the seed, the shared stage 1, "
            "DIR/cache); choose --out and --seeds instead");
  }
}

const MethodSpec* Runner::method_spec(const std::string& name) const {
  for (const auto& m : spec_.methods)
    if (m.name == name) return &m;
  return nullptr;
}

/// The keys the runner owns (experiment_runner.h): corpus, shared cache, run folder, seed, stage 1.
std::vector<std::string> Runner::runner_sets(int64_t seed, const std::string& run_dir,
                                             const std::string& vq_run) const {
  std::vector<std::string> s = {"data.root=" + corpus_root_, "data.cache_dir=" + out_ + "/cache",
                                "run.dir=" + run_dir, "run.seed=" + std::to_string(base_seed_ + seed),
                                "model.vqvae_run=" + vq_run};
  if (o_.threads > 0) s.push_back("run.threads=" + std::to_string(o_.threads));
  return s;
}

void Runner::prepare_corpus_dir(const ExperimentConfig& probe) {
  bool user_root = false;
  for (const auto& kv : o_.overrides)
    if (override_key(kv) == "data.root") user_root = true;
  if (user_root) {
    corpus_root_ = fs::absolute(probe.data.root).lexically_normal().string();
    if (!fs::is_directory(corpus_root_))
      throw DataError("--set data.root: corpus folder not found: " + corpus_root_);
    return;
  }
  corpus_root_ = out_ + "/corpus";
  const SynthSpec& s = scale_.synth;
  nlohmann::json want = {{"kind", s.kind},   {"subjects", s.subjects}, {"sentences", s.sentences},
                         {"seed", s.seed},   {"rate", s.rate},         {"held_out", s.held_out},
                         {"audio", s.audio}, {"rig", probe.data.rig}};
  if (s.take_variation > 0) want["take_variation"] = s.take_variation;  // absent: markers made before it
  const std::string marker = out_ + "/corpus.json";
  if (fs::exists(corpus_root_ + "/corpus.yaml") && fs::exists(marker)) {
    const nlohmann::json have = nlohmann::json::parse(read_file_bytes(marker), nullptr, false);
    if (have.is_discarded())
      throw DataError(marker + ": damaged (not valid JSON), so which corpus " + corpus_root_ +
                      " holds is unknown; delete " + corpus_root_ + " and " + marker +
                      " to generate it again (the runs trained on it then belong to another corpus: "
                      "use another --out)");
    if (have == want) return;
    throw DataError(out_ + ": its corpus was generated with " + have.dump() +
                    ", this spec and scale ask for " + want.dump() +
                    "; use another --out (the runs there belong to that corpus)");
  }
  synth::SynthOptions so;
  so.out = corpus_root_;
  so.kind = synth::CorpusKind::kMulti;
  so.subjects = s.subjects;
  so.sentences = s.sentences;
  so.seed = static_cast<uint64_t>(s.seed);
  so.rig = probe.data.rig;
  so.audio = s.audio;
  so.held_out_fraction = s.held_out;
  so.fps = s.rate;
  so.take_variation = s.take_variation;
  so.progress = false;
  spdlog::info("experiment: generating the corpus ({} subjects x {} sentences, rig {}) in {}", s.subjects,
               s.sentences, probe.data.rig, corpus_root_);
  const synth::SynthSummary sum = synth::synthesize_corpus(so);
  spdlog::info("experiment: corpus: {} utterances, {} test sentences", sum.utterances, sum.test_sentences);
  write_output(marker, want.dump(2) + "\n", OutputLink::kReplace);
}

/// The keys that decide what stage 1 is: its model and its training. Two configs that agree here
/// share one stage 1; a method whose overlay or sets change them (model.vqvae.causal) gets its own.
std::string stage1_keys(const ExperimentConfig& cfg) {
  const YAML::Node n = YAML::Load(cfg.resolved_yaml);
  YAML::Node k(YAML::NodeType::Map);
  k["model.vqvae"] = n["model"]["vqvae"];
  k["train.vqvae"] = n["train"]["vqvae"];
  return emit_yaml(k);
}

void Runner::plan() {
  // Stage 1 is planned for every seed; methods without the VQ prior simply do not read it.
  for (int64_t s = 0; s < o_.seeds; ++s) {
    const std::string seed_dir = out_ + "/seed_" + std::to_string(s);
    auto add = [&](Job j) {
      j.seed = s;
      j.run_dir = seed_dir + "/" + j.rel_run;
      const MethodSpec* ms = method_spec(j.spec_method);
      j.cfg =
          layered_config(spec_, scale_, ms ? ms->overlay : "", j.method,
                         runner_sets(s, j.run_dir, seed_dir + "/" + j.rel_vq), o_.overrides, j.spec_method);
      j.stage_dir = stage_run_dir(j.cfg, j.stage);
      if (run_finished(j.stage_dir)) {
        const std::string diff =
            first_difference(read_file_bytes(j.stage_dir + "/config.yaml"), j.cfg.resolved_yaml);
        if (!diff.empty())
          throw ConfigError(j.stage_dir + " was trained with another config (" + diff +
                            "); use another --out, or delete that folder to retrain it");
        j.state = "finished";
      } else {
        j.state = fs::exists(j.stage_dir + "/checkpoints/last.pt") ? "resume" : "new";
      }
      stage_of_[j.method] = j.stage;
      jobs_.push_back(std::move(j));
      return jobs_.back().cfg;
    };
    Job shared;
    shared.method = "stage1";
    shared.stage = "vqvae";
    shared.rel_run = "stage1";
    shared.rel_vq = "stage1/vqvae";
    const std::string shared_keys = stage1_keys(add(shared));
    for (const auto& m : spec_.methods) {
      Job j;
      j.method = m.name;
      j.spec_method = m.name;
      j.stage = m.stage;
      j.rel_run = m.name;
      j.rel_vq = "stage1/vqvae";
      const ExperimentConfig probe = layered_config(
          spec_, scale_, m.overlay, m.name,
          runner_sets(s, seed_dir + "/" + m.name, seed_dir + "/" + j.rel_vq), o_.overrides, m.name);
      if (stage1_keys(probe) != shared_keys) {
        // Its own stage 1, in its run folder next to its final stage (seed_S/NAME/vqvae).
        Job own;
        own.method = "stage1_" + m.name;
        own.spec_method = m.name;
        own.stage = "vqvae";
        own.rel_run = m.name;
        own.rel_vq = m.name + "/vqvae";
        add(own);
        j.rel_vq = own.rel_vq;
      }
      add(j);
    }
  }
  // Measured times of an earlier invocation.
  if (fs::exists(out_ + "/experiment.json")) {
    previous_ = nlohmann::json::parse(read_file_bytes(out_ + "/experiment.json"), nullptr, false);
    if (!previous_.is_object()) {
      spdlog::warn(
          "experiment: {}/experiment.json is damaged (not a JSON object); its measured times and "
          "estimates are not reused (it is written again)",
          out_);
      previous_ = nlohmann::json::object();
    }
    for (auto& j : jobs_) {
      const auto p = nlohmann::json::json_pointer("/jobs/seed_" + std::to_string(j.seed) + "/" + j.method +
                                                  "/measured_s");
      if (previous_.contains(p) && previous_[p].is_number()) j.measured_s = previous_[p].get<double>();
    }
  }
}

void Runner::calibrate() {
  // One calibration per method, on seed 0's config in DIR/.calibrate (removed afterwards).
  const std::string cal = out_ + "/.calibrate";
  std::set<std::string> needed;
  for (const auto& j : jobs_)
    if (j.state != "finished" || o_.dry_run) needed.insert(j.method);
  constexpr int64_t kSteps = 12;
  // An earlier invocation's (or --dry-run's) measurement of the same config is reused.
  auto reuse = [&](const Job& j) {
    const auto p = nlohmann::json::json_pointer("/methods/" + j.method);
    if (!previous_.contains(p)) return false;
    const nlohmann::json& m = previous_[p];
    if (m.value("config_checksum", std::string()) != hex64(fnv1a_64(j.cfg.resolved_yaml)) ||
        !m.value("estimate_s", nlohmann::json()).is_number())
      return false;
    Estimate e;
    e.seconds = m["estimate_s"].get<double>();
    e.samples_per_s = m.value("calibrated_samples_per_s", kNaN);
    e.parameters = m.value("parameters", int64_t{0});
    e.trainable = m.value("trainable_parameters", int64_t{0});
    e.epochs = m.value("epochs", int64_t{0});
    e.steps_per_epoch = m.value("steps_per_epoch", int64_t{0});
    e.config_checksum = m["config_checksum"].get<std::string>();
    estimates_[j.method] = e;
    return true;
  };
  // Every earlier estimate is kept, also for the finished methods: the report and experiment.json
  // show them, and a later call that has nothing left to train must not drop them.
  std::set<std::string> reused;
  for (const auto& j : jobs_)
    if (j.seed == 0 && reuse(j)) reused.insert(j.method);
  auto copy_estimates = [&] {
    for (auto& j : jobs_) {
      auto it = estimates_.find(j.method);
      if (it != estimates_.end()) j.estimate_s = it->second.seconds;
    }
  };
  if (needed.empty()) return copy_estimates();
  auto calibrate_one = [&](const Job& j) {
    std::vector<std::string> sets = runner_sets(0, cal + "/" + j.rel_run, cal + "/" + j.rel_vq);
    const std::string sec = "train." + j.stage + ".";
    sets.push_back(sec + "max_steps=" + std::to_string(kSteps));
    sets.push_back(sec + "log_every=6");
    sets.push_back(sec + "checkpoint_every=0");
    std::vector<std::string> user_sets = o_.overrides;
    if (absent_encoders_.count(j.cfg.model.text_encoder.weights))
      user_sets.push_back("model.text_encoder.weights=");  // dry run only (see run()): same shapes and time
    const MethodSpec* ms = method_spec(j.spec_method);
    ExperimentConfig cfg = layered_config(spec_, scale_, ms ? ms->overlay : "", j.method + " (calibration)",
                                          sets, user_sets, j.spec_method);
    const std::string dir = stage_run_dir(cfg, j.stage);
    fs::remove_all(dir);
    TrainRunOptions to;
    to.stage = j.stage;
    to.progress = false;
    to.git_revision = o_.git_revision;
    const auto t0 = std::chrono::steady_clock::now();
    {
      TrainingLogScope logs(true);
      setup_runtime(cfg.run);
      const TrainResult r = train_experiment(cfg, to, false);
      if (r.interrupted) throw DataError("experiment: interrupted during calibration (nothing was trained)");
    }
    const double wall = seconds_since(t0);
    Estimate e;
    const nlohmann::json info = read_json_file(dir + "/run.json");
    e.steps_per_epoch = info.value("steps_per_epoch", int64_t{0});
    e.parameters = info.value("/parameters/total"_json_pointer, int64_t{0});
    e.trainable = info.value("/parameters/trainable"_json_pointer, int64_t{0});
    const StageTrainConfig& tc = j.cfg.train.stage(j.stage);
    e.epochs = tc.epochs;
    // The rate of the last logged window (steps 7-12: past the first steps' allocations).
    std::ifstream in(dir + "/metrics.jsonl");
    std::string line;
    while (std::getline(in, line)) {
      if (trim(line).empty()) continue;
      const nlohmann::json l = nlohmann::json::parse(line, nullptr, false);
      if (l.is_object() && l.value("kind", std::string()) == "step" && l.contains("samples_per_s"))
        e.samples_per_s = l["samples_per_s"].get<double>();
    }
    if (!(e.samples_per_s > 0)) e.samples_per_s = static_cast<double>(kSteps * tc.batch_size) / wall;
    const double val_samples = static_cast<double>(info.value("val_samples", int64_t{0}));
    int64_t epoch_steps = e.steps_per_epoch * tc.epochs;
    if (tc.max_steps > 0) epoch_steps = std::min(epoch_steps, tc.max_steps);
    const double train_s = static_cast<double>(epoch_steps) * tc.batch_size / e.samples_per_s;
    // Validation: forward passes only, about a third of a training step each.
    const double val_s =
        tc.val_every > 0 ? static_cast<double>(tc.epochs / tc.val_every) * val_samples / (3 * e.samples_per_s)
                         : 0;
    e.seconds = train_s + val_s;
    e.config_checksum = hex64(fnv1a_64(j.cfg.resolved_yaml));
    estimates_[j.method] = e;
  };
  std::vector<const Job*> todo;
  for (const auto& j : jobs_)
    if (j.seed == 0 && needed.count(j.method) && !reused.count(j.method)) todo.push_back(&j);
  // Stage 1 first (the shared one and the methods' own): the other calibrations decode through it,
  // so it is trained even when its estimate is reused.
  const bool stage2 = std::any_of(todo.begin(), todo.end(), [](const Job* j) { return j->stage != "vqvae"; });
  for (const auto& j : jobs_)
    if (j.seed == 0 && j.stage == "vqvae" &&
        (stage2 || std::find(todo.begin(), todo.end(), &j) != todo.end()))
      calibrate_one(j);
  for (const Job* j : todo)
    if (j->stage != "vqvae") calibrate_one(*j);
  if (!todo.empty())
    spdlog::info("experiment: measured the step time of {} run kinds ({} steps each, in {}, removed)",
                 todo.size(), kSteps, cal);
  fs::remove_all(cal);
  copy_estimates();
}

nlohmann::json Runner::plan_json() const {
  nlohmann::json j;
  j["spec"] = spec_.file;
  j["scale"] = o_.scale;
  j["scale_config"] = scale_.config;
  j["seeds"] = o_.seeds;
  j["first_seed"] = base_seed_;
  j["corpus"] = corpus_root_;
  j["reference"] = spec_.reference;
  j["overrides"] = o_.overrides;
  j["command"] = o_.command_line;
  j["git"] = o_.git_revision;
  nlohmann::json methods = nlohmann::json::object();
  for (const auto& [name, e] : estimates_)
    methods[name] = {
        {"stage", stage_of_.at(name)},          {"parameters", e.parameters},
        {"trainable_parameters", e.trainable},  {"epochs", e.epochs},
        {"steps_per_epoch", e.steps_per_epoch}, {"calibrated_samples_per_s", num(e.samples_per_s)},
        {"estimate_s", num(e.seconds)},         {"config_checksum", e.config_checksum}};
  j["methods"] = methods;
  nlohmann::json jobs = nlohmann::json::object();
  for (const auto& jb : jobs_)
    jobs["seed_" + std::to_string(jb.seed)][jb.method] = {{"stage", jb.stage},
                                                          {"dir", jb.stage_dir},
                                                          {"state", jb.state},
                                                          {"estimate_s", num(jb.estimate_s)},
                                                          {"measured_s", num(jb.measured_s)}};
  j["jobs"] = jobs;
  return j;
}

void Runner::write_plan() const {
  write_output(out_ + "/experiment.json", plan_json().dump(2) + "\n", OutputLink::kReplace);
}

bool Runner::train_all() {
  double left = 0;
  for (const auto& j : jobs_)
    if (j.state != "finished" && std::isfinite(j.estimate_s)) left += j.estimate_s;
  size_t k = 0;
  for (auto& j : jobs_) {
    ++k;
    const std::string label = "seed " + std::to_string(j.seed) + " " + j.method + " (" + j.stage + ")";
    if (j.state == "finished") {
      spdlog::info("experiment [{}/{}] {}: finished before, skipped", k, jobs_.size(), label);
      continue;
    }
    TrainRunOptions to;
    to.stage = j.stage;
    to.resume = j.state == "resume";
    to.progress = false;
    to.git_revision = o_.git_revision;
    const auto t0 = std::chrono::steady_clock::now();
    TrainResult r;
    {
      TrainingLogScope logs(o_.quiet_training);
      setup_runtime(j.cfg.run);  // the seed of this run, whatever ran before it
      r = train_experiment(j.cfg, to);
    }
    const double secs = seconds_since(t0);
    if (r.interrupted) {
      spdlog::warn("experiment [{}/{}] {}: interrupted after {}; the checkpoint is in {}", k, jobs_.size(),
                   label, format_duration(secs), j.stage_dir);
      write_plan();
      return false;
    }
    j.measured_s = to.resume && std::isfinite(j.measured_s) ? j.measured_s + secs : secs;
    j.state = "finished";
    if (std::isfinite(j.estimate_s)) left = std::max(0.0, left - j.estimate_s);
    write_plan();
    spdlog::info("experiment [{}/{}] {}: {} {} (estimate {}); best val {:.4g} at epoch {}; about {} left", k,
                 jobs_.size(), label, to.resume ? "resumed and trained in" : "trained in",
                 format_duration(secs), format_duration(j.estimate_s), r.best_val, r.best_epoch,
                 format_duration(left));
  }
  return true;
}

/// What seed `s`'s evaluation depends on (recorded as results.json's "inputs"; evaluation_staleness
/// compares it with what this invocation would evaluate): the spec's evaluate settings, the
/// evaluation config (the scale's config with the runner's keys and --set), each method's stage,
/// diagnose flag and resolved config, and the content checksum of every checkpoint the evaluation
/// can load (each run's best.pt, else last.pt, stage 1 included). "fingerprint" hashes the rest.
nlohmann::json Runner::evaluation_inputs(int64_t s, const ExperimentConfig& cfg) const {
  nlohmann::json in;
  in["evaluate"] = {{"samples", scale_.evaluate.samples},
                    {"diversity_pairs", scale_.evaluate.diversity_pairs},
                    {"plot_sequences", scale_.evaluate.plot_sequences}};
  in["config"] = hex64(fnv1a_64(cfg.resolved_yaml));
  nlohmann::json methods = nlohmann::json::object();
  for (const auto& m : spec_.methods) {
    std::string config;
    for (const auto& j : jobs_)
      if (j.seed == s && j.method == m.name) config = hex64(fnv1a_64(j.cfg.resolved_yaml));
    methods[m.name] = {{"stage", m.stage}, {"diagnose", m.diagnose}, {"config", config}};
  }
  in["methods"] = methods;
  nlohmann::json checkpoints = nlohmann::json::object();
  for (const auto& j : jobs_) {
    if (j.seed != s) continue;
    for (const char* which : {"best.pt", "last.pt"}) {
      const fs::path ck = fs::path(j.stage_dir) / "checkpoints" / which;
      if (!fs::is_regular_file(ck)) continue;
      checkpoints[ck.lexically_relative(out_).string()] = file_checksum(ck.string());
      break;  // the one load_run picks ("best", else "last")
    }
  }
  in["checkpoints"] = checkpoints;
  in["fingerprint"] = hex64(fnv1a_64(in.dump()));
  return in;
}

std::vector<std::string> Runner::baseline_rows() const {
  std::vector<std::string> rows = {"zero", "phoneme_mean"};
  if (scale_.evaluate.unstressed_mean) rows.push_back("phoneme_mean_unstressed");
  return rows;
}

std::vector<SeedEvaluation> Runner::evaluate_all() {
  std::vector<SeedEvaluation> out;
  std::vector<std::string> rows = baseline_rows();
  for (const auto& m : spec_.methods) rows.push_back(m.name);
  for (int64_t s = 0; s < o_.seeds; ++s) {
    const std::string seed_dir = out_ + "/seed_" + std::to_string(s);
    const std::string eval_dir = seed_dir + "/eval";
    const std::string results = eval_dir + "/results.json";
    ExperimentConfig cfg =
        layered_config(spec_, scale_, "", "evaluation",
                       runner_sets(s, seed_dir + "/stage1", seed_dir + "/stage1/vqvae"), o_.overrides);
    // Up to date when results.json parses, has every row and records the inputs evaluated now.
    const nlohmann::json inputs = evaluation_inputs(s, cfg);
    nlohmann::json have;
    const std::string stale = evaluation_staleness(results, inputs, rows, have);
    if (!stale.empty()) {
      spdlog::info("experiment: seed {} is evaluated{}: {}", s, fs::exists(results) ? " again" : "", stale);
      {
        TrainingLogScope logs(true);
        setup_runtime(cfg.run);
      }
      EvaluateOptions eo;
      eo.out = eval_dir;
      std::set<std::string> diagnose;
      for (const auto& m : spec_.methods) {
        eo.runs.push_back(seed_dir + "/" + m.name);
        if (m.diagnose) diagnose.insert(seed_dir + "/" + m.name);
      }
      const std::string device = cfg.run.device;
      const DataConfig data = cfg.data;
      eo.run_factory = [device, data, diagnose](const std::string& dir, const EvalSpace& space) {
        RunMethodOptions r;
        r.device = device;
        r.data = data;
        return make_run_methods(dir, space, r, diagnose.count(dir) > 0);
      };
      eo.samples = scale_.evaluate.samples;
      eo.unstressed_mean = scale_.evaluate.unstressed_mean;
      eo.metrics.diversity_pairs = scale_.evaluate.diversity_pairs;
      eo.plot_sequences = scale_.evaluate.plot_sequences;
      eo.python = o_.python;
      // seed_S/eval belongs to this experiment (its folder is ours): marked as an evaluation's, so
      // that evaluate() takes it whatever an earlier, interrupted or damaged one left there.
      mark_report_folder(eval_dir, ReportFolder::kEvaluation);
      const auto t0 = std::chrono::steady_clock::now();
      const EvaluationResult r = evaluate(cfg, eo);
      spdlog::info("experiment: seed {} evaluated ({} methods, {} utterances) in {}", s, r.methods.size(),
                   r.sequences, format_duration(seconds_since(t0)));
      // The record of what was evaluated, in the same file (replaced whole).
      have = read_json_file(results);
      have["inputs"] = inputs;
      write_output(results, have.dump(2) + "\n", OutputLink::kReplace);
      if (r.summary.contains("warnings"))
        for (const auto& w : r.summary["warnings"])
          warnings_.push_back("seed " + std::to_string(s) + ": " +
                              (w.is_string() ? w.get<std::string>() : w.dump()));
    } else {
      spdlog::info("experiment: seed {} evaluation is up to date ({})", s, results);
    }
    if (s == 0) seed0_fingerprint_ = inputs["fingerprint"].get<std::string>();
    SeedEvaluation se;
    se.seed = base_seed_ + s;
    se.file = results;
    se.results = std::move(have);
    out.push_back(std::move(se));
  }
  return out;
}

ExperimentRunResult Runner::run() {
  ExperimentRunResult result;
  if (o_.out.empty()) throw ConfigError("experiment run: --out is required");
  if (o_.seeds < 1 || o_.seeds > 100)
    throw ConfigError("--seeds: expected 1..100, got " + std::to_string(o_.seeds));
  const auto sit = spec_.scales.find(o_.scale);
  if (sit == spec_.scales.end())
    throw ConfigError(spec_.file + ": scale " + quote(o_.scale) + " is not in its scales (" +
                      join(spec_.scale_names, ", ") + ")");
  scale_ = sit->second;
  check_overrides();
  out_ = fs::absolute(o_.out).lexically_normal().string();
  if (!out_.empty() && out_.back() == '/') out_.pop_back();
  // An existing folder is ours (its marker, or an experiment.json of an earlier run) or empty: the
  // user's own table.md or results.json are never replaced (nothing is written when refused).
  claim_report_folder(out_, ReportFolder::kExperiment, "experiment run --out");
  const std::unique_ptr<RunDirLock> lock = lock_run_dir(out_, "experiment run");
  const auto t0 = std::chrono::steady_clock::now();
  // The scale's config with the user's overrides, for the corpus' rig and the first seed.
  const ExperimentConfig probe = layered_config(spec_, scale_, "", "probe", {}, o_.overrides);
  // A fixed converted stage 1 does not fit a table that trains one stage 1 per seed; refused before
  // the corpus is written (the overrides) and once every method's overlay is layered.
  auto refuse_stage1_file = [](const ExperimentConfig& cfg, const std::string& who) {
    if (!cfg.model.vqvae.weights.empty())
      throw ConfigError(who + "model.vqvae.weights (" + quote(cfg.model.vqvae.weights) +
                        "): experiment run trains one stage 1 per seed and shares it; a fixed converted "
                        "stage 1 is not supported here yet (use phonemenet train --stage "
                        "phonemenet|codetalker and evaluate)");
  };
  refuse_stage1_file(probe, "");
  base_seed_ = probe.run.seed;
  prepare_corpus_dir(probe);
  plan();
  for (const auto& j : jobs_) refuse_stage1_file(j.cfg, j.method + ": ");
  // A pretrained encoder file (the paper configs' model.text_encoder.weights) that is absent: a dry run
  // and its estimate go on with a random frozen encoder of the same shape (the same step time) and say
  // so; a real run refuses before anything is trained.
  std::map<std::string, std::vector<std::string>> absent;  // file -> methods
  for (const auto& j : jobs_) {
    const std::string& w = j.cfg.model.text_encoder.weights;
    if (j.stage == "phonemenet" && j.state != "finished" && !w.empty() && !fs::exists(w)) {
      auto& who = absent[w];
      if (std::find(who.begin(), who.end(), j.method) == who.end()) who.push_back(j.method);
    }
  }
  for (const auto& [file, methods] : absent) {
    const std::string what = "model.text_encoder.weights " + quote(file) + " (methods " +
                             join(methods, ", ") +
                             ") does not exist; make it with `phonemenet pretrain encoder` (the config's "
                             "header says how) or convert SpeechBrain's with "
                             "scripts/convert_speechbrain_fastspeech2.py";
    if (!o_.dry_run) throw ConfigError("experiment run: " + what);
    spdlog::warn("experiment --dry-run: {}; estimated with a random frozen encoder of the same shape", what);
    absent_encoders_.insert(file);
  }
  calibrate();
  // The estimate, per method and in all.
  double total = 0;
  for (const auto& j : jobs_)
    if (j.state != "finished" && std::isfinite(j.estimate_s)) total += j.estimate_s;
  for (const auto& [name, e] : estimates_)
    spdlog::info(
        "experiment: {:<16} {:<10} {:>10} parameters ({} trainable), {} epochs x {} steps at {:.1f} "
        "samples/s: about {} per seed",
        name, stage_of_[name], e.parameters, e.trainable, e.epochs, e.steps_per_epoch, e.samples_per_s,
        format_duration(e.seconds));
  size_t pending = 0;
  for (const auto& j : jobs_) pending += j.state != "finished" ? 1 : 0;
  spdlog::info("experiment: {} of {} runs to train over {} seed(s): about {} of training, then evaluation",
               pending, jobs_.size(), o_.seeds, format_duration(total));
  if (o_.dry_run) {
    write_plan();  // the estimates, reused by the real run
    result.summary = plan_json();
    result.summary["dry_run"] = true;
    result.summary["estimate_total_s"] = total;
    return result;
  }
  write_plan();
  if (!train_all()) {
    result.interrupted = true;
    result.summary = plan_json();
    result.summary["interrupted"] = true;
    return result;
  }
  const std::vector<SeedEvaluation> seeds = evaluate_all();
  report(seeds);
  write_plan();
  result.summary = {{"out", out_},
                    {"table", out_ + "/table.md"},
                    {"results", out_ + "/results.json"},
                    {"figures", figures_},
                    {"seeds", o_.seeds},
                    {"scale", o_.scale},
                    {"seconds", seconds_since(t0)}};
  if (!warnings_.empty()) result.summary["warnings"] = warnings_;
  spdlog::info("experiment: done in {}; table: {}/table.md", format_duration(seconds_since(t0)), out_);
  return result;
}

}  // namespace experiment_runner_detail

ExperimentRunResult run_experiment(const ExperimentRunOptions& options) {
  experiment_runner_detail::Runner runner(options);
  return runner.run();
}

}  // namespace phonemenet
