// The evaluator on a tiny synthetic corpus: baselines, the external file contract (GT export read
// back, GT + noise, bad folders), reports.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "datasets/cache.h"
#include "datasets/synthetic/corpus_writer.h"
#include "evaluation/evaluator.h"
#include "evaluation/experiment_table.h"
#include "evaluation/metric_table.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/npy.h"
#include "tests/support.h"

namespace phonemenet {
namespace test_evaluator_detail {

namespace fs = std::filesystem;
using test::TempDir;

/// One corpus (2 subjects x 10 sentences, procedural rig) and its prepared cache, for the whole suite.
class EvaluatorTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir("evalcorpus");
    synth::SynthOptions o;
    o.out = dir_->file("corpus");
    o.subjects = 2;
    o.sentences = 10;
    o.audio = false;
    o.progress = false;
    o.held_out_fraction = 0.4;
    synth::synthesize_corpus(o);
    const std::string yaml = "data:\n  root: " + o.out + "\n  split_file: " + o.out +
                             "/splits.yaml\nrun:\n  dir: " + dir_->file("run") + "\n  threads: 1\n";
    test::write_file(dir_->file("cfg.yaml"), yaml);
    cfg_ = new ExperimentConfig(load_experiment(dir_->file("cfg.yaml"), {}));
  }
  static void TearDownTestSuite() {
    delete cfg_;
    delete dir_;
  }
  static EvaluateOptions options(const std::string& out) {
    EvaluateOptions o;
    o.out = dir_->file(out);
    o.plot_sequences = 0;
    return o;
  }
  /// Writes an external method folder from the exported GT: f(gt) per file.
  static void derive(const std::string& gt_dir, const std::string& out, const std::string& yaml,
                     const std::function<torch::Tensor(const torch::Tensor&)>& f) {
    fs::create_directories(out);
    test::write_file(out + "/method.yaml", yaml);
    for (const auto& e : fs::directory_iterator(gt_dir))
      if (e.path().extension() == ".npy")
        write_npy(out + "/" + e.path().filename().string(), f(read_npy(e.path())));
  }
  static TempDir* dir_;
  static ExperimentConfig* cfg_;
};
TempDir* EvaluatorTest::dir_ = nullptr;
ExperimentConfig* EvaluatorTest::cfg_ = nullptr;

// The per-phoneme mean keyed both ways (`evaluate --diagnose`): stress kept (AH0 and AH1 apart) and
// stress ignored (pooled), the information the stress-free symbol table gives a model. The synthetic
// corpus opens the jaw by stress, so the stressed table is the better baseline.
TEST_F(EvaluatorTest, PhonemeMeanKeyedWithAndWithoutStress) {
  EvaluateOptions o = options("unstressed");
  o.unstressed_mean = true;
  const EvaluationResult r = evaluate(*cfg_, o);
  ASSERT_EQ(r.methods.size(), 3U);
  EXPECT_EQ(r.methods[1].name, "phoneme_mean");
  EXPECT_EQ(r.methods[2].name, "phoneme_mean_unstressed");
  EXPECT_NE(r.methods[2].source.find("stress ignored"), std::string::npos) << r.methods[2].source;
  EXPECT_GT(r.methods[2].metrics.MVE, r.methods[1].metrics.MVE);
  EXPECT_LT(r.methods[2].metrics.MVE, r.methods[0].metrics.MVE);  // still far better than the neutral face
}

TEST_F(EvaluatorTest, BaselinesGtRoundTripAndNoise) {
  EvaluateOptions o = options("out1");
  o.export_gt = dir_->file("gt");
  o.plot_sequences = 2;
  const EvaluationResult r = evaluate(*cfg_, o);
  ASSERT_EQ(r.methods.size(), 2U);
  EXPECT_GT(r.sequences, 0);
  EXPECT_EQ(r.units, "cm");
  const MethodMetrics& zero = r.methods[0].metrics;
  const MethodMetrics& mean = r.methods[1].metrics;
  EXPECT_EQ(r.methods[0].name, "zero");
  EXPECT_GT(zero.MVE, 0);
  EXPECT_LT(mean.MVE, zero.MVE);  // the phoneme means carry real information
  EXPECT_LT(mean.LVE, zero.LVE);
  EXPECT_TRUE(std::isnan(zero.MEE) && std::isnan(zero.Div));
  for (const char* f : {"table.md", "table.csv", "results.json", "plots.json"})
    EXPECT_TRUE(fs::exists(fs::path(o.out) / f)) << f;
  const std::string table = test::read_file(o.out + "/table.md");
  EXPECT_NE(table.find("| zero |"), std::string::npos);
  EXPECT_NE(table.find("N/A"), std::string::npos);
  EXPECT_NE(table.find("(mm)"), std::string::npos);
  EXPECT_NE(table.find("**"), std::string::npos);
  const auto j = nlohmann::json::parse(test::read_file(o.out + "/results.json"));
  EXPECT_TRUE(j["methods"]["zero"]["Div"].is_null());
  EXPECT_EQ(j["methods"]["phoneme_mean"]["per_sequence"].size(), static_cast<size_t>(r.sequences));
  // The exported GT is a valid external method with exactly zero error.
  EXPECT_TRUE(fs::exists(o.export_gt + "/method.yaml"));
  EXPECT_TRUE(fs::exists(o.export_gt + "/regions.json"));
  EXPECT_TRUE(fs::exists(o.export_gt + "/templates/S01.npy"));
  EvaluateOptions back = options("out2");
  back.baselines = false;
  back.methods = {{"gt", o.export_gt}};
  const EvaluationResult g = evaluate(*cfg_, back);
  ASSERT_EQ(g.methods.size(), 1U);
  EXPECT_EQ(g.methods[0].metrics.MVE, 0.0);
  EXPECT_EQ(g.methods[0].metrics.LVE, 0.0);
  EXPECT_EQ(g.methods[0].metrics.FDD, 0.0);
}

int run_lipsync_oracle(const std::string& gt, const std::string& pred, const std::string& out) {
  const std::string py = test::env_or("PHONEMENET_PYTHON", "/usr/bin/python3");
  const std::string src = test::env_or("PHONEMENET_SOURCE_DIR", test::test_data() + "/../..");
  if (!fs::exists(py)) return -1;
  const std::string cmd = py + " " + src + "/tests/reference/lipsync_oracle.py " + gt + " " + pred + " " +
                          out + " > " + out + ".log 2>&1";
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : 128;
}

void expect_same_lipsync(const nlohmann::json& mine, const nlohmann::json& oracle, const std::string& what) {
  for (const char* k : {"closure_rate", "gap_mae", "correlation", "lag_median_ms", "lag_p25_ms", "lag_p75_ms",
                        "width_ratio", "narrowing", "pass_through", "bilabials"}) {
    ASSERT_TRUE(mine.contains(k)) << what << " " << k;
    if (oracle[k].is_null()) {
      EXPECT_TRUE(mine[k].is_null()) << what << " " << k;
      continue;
    }
    ASSERT_FALSE(mine[k].is_null()) << what << " " << k;
    EXPECT_NEAR(mine[k].get<double>(), oracle[k].get<double>(), 1e-6) << what << " " << k;
  }
}

// Lip sync (lipsync.h) on the synthetic corpus: the GT row scores 100 % closure, r = 1 and no lag;
// the GT delayed by 2 frames scores a +66.7 ms median lag; every number equals the NumPy oracle's
// (tests/reference/lipsync_oracle.py), computed from the exported files alone; the tables carry it.
TEST_F(EvaluatorTest, LipSyncGtSanityDelayedMethodAndOracle) {
  EvaluateOptions o = options("lip1");
  o.export_gt = dir_->file("lip_gt");
  const EvaluationResult r = evaluate(*cfg_, o);
  EXPECT_TRUE(r.lipsync_warning.empty()) << r.lipsync_warning;
  EXPECT_NE(r.lipsync_source.find("declared"), std::string::npos) << r.lipsync_source;
  ASSERT_GT(r.gt_lipsync.bilabials, 5);
  EXPECT_GE(r.gt_lipsync.closure_rate, 0.95) << "the synthetic GT closes its lips on P/B/M";
  EXPECT_DOUBLE_EQ(r.gt_lipsync.correlation, 1.0);
  EXPECT_DOUBLE_EQ(r.gt_lipsync.lag_median_ms, 0.0);
  EXPECT_DOUBLE_EQ(r.gt_lipsync.gap_mae, 0.0);
  EXPECT_DOUBLE_EQ(r.gt_lipsync.pass_through, 0.0);
  EXPECT_GT(r.gt_lipsync.tau, r.closed_gap);
  const LipSyncMetrics& zero = r.methods[0].lipsync;
  EXPECT_TRUE(std::isnan(zero.correlation));  // the neutral face has a flat curve
  EXPECT_NEAR(zero.narrowing, 0.0, 1e-9);
  EXPECT_GT(r.methods[1].lipsync.correlation, 0.5);  // the phoneme means follow the opening
  const std::string table = test::read_file(o.out + "/table.md");
  EXPECT_NE(table.find("## Lip sync"), std::string::npos);
  EXPECT_NE(table.find("| GT | 100 |"), std::string::npos) << table;
  EXPECT_NE(test::read_file(o.out + "/table.csv").find("closure_rate"), std::string::npos);
  // The GT delayed by 2 frames (the first frame held), as an external method.
  const std::string late = dir_->file("lip_late");
  const int64_t vertices = nlohmann::json::parse(test::read_file(o.export_gt + "/regions.json"))["vertices"];
  derive(
      o.export_gt, late, "kind: deltas\nvertices: " + std::to_string(vertices) + "\n",
      [](const torch::Tensor& g) {
        return torch::cat({g.narrow(0, 0, 1), g.narrow(0, 0, 1), g.narrow(0, 0, g.size(0) - 2)}).contiguous();
      });
  EvaluateOptions o2 = options("lip2");
  o2.baselines = false;
  o2.methods = {{"late", late}};
  const EvaluationResult r2 = evaluate(*cfg_, o2);
  ASSERT_EQ(r2.methods.size(), 1U);
  EXPECT_NEAR(r2.methods[0].lipsync.lag_median_ms, 2000.0 / 30.0, 1e-9);
  EXPECT_LT(r2.methods[0].lipsync.correlation, 1.0);
  const int rc = run_lipsync_oracle(o.export_gt, late, dir_->file("lip_oracle.json"));
  if (rc == 77 || rc == -1) PN_SKIP_MISSING_DEPENDENCY("numpy not available");
  ASSERT_EQ(rc, 0) << test::read_file(dir_->file("lip_oracle.json.log"));
  const auto oracle = nlohmann::json::parse(test::read_file(dir_->file("lip_oracle.json")));
  const auto mine = nlohmann::json::parse(test::read_file(o2.out + "/results.json"));
  EXPECT_NEAR(mine["lipsync"]["tau"].get<double>(), oracle["tau"].get<double>(), 1e-9);
  EXPECT_NEAR(mine["lipsync"]["pass_through_floor"].get<double>(), oracle["pass_floor"].get<double>(), 1e-9);
  expect_same_lipsync(mine["lipsync"]["GT"], oracle["GT"], "GT");
  expect_same_lipsync(mine["methods"]["late"]["lipsync"], oracle["method"], "late");
}

// Masked tracking gaps (data.gap_policy: mask) are left out of every metric: a method that is
// exact on the measured frames scores 0 whatever it predicts on the unmeasured ones, and the
// report counts the frames left out.
TEST(EvaluatorMasked, UnmeasuredFramesAreLeftOut) {
  TempDir dir("evalmasked");
  synth::SynthOptions so;
  so.out = dir.file("corpus");
  so.subjects = 2;
  so.sentences = 6;
  so.audio = false;
  so.progress = false;
  so.defects = true;  // tracking-loss runs of 2-8 rows
  so.held_out_fraction = 0.5;
  synth::synthesize_corpus(so);
  test::write_file(dir.file("cfg.yaml"), "data:\n  root: " + so.out +
                                             "\n  gap_policy: mask\n  max_gap_frames: 1\nrun:\n  dir: " +
                                             dir.file("run") + "\n  threads: 1\n");
  const ExperimentConfig cfg = load_experiment(dir.file("cfg.yaml"), {});
  EvaluateOptions o;
  o.out = dir.file("out");
  o.plot_sequences = 0;
  o.export_gt = dir.file("gt");
  const EvaluationResult r = evaluate(cfg, o);
  ASSERT_GT(r.masked_frames, 0) << "the synthetic defects made no masked gap in the test split";
  EXPECT_NE(test::read_file(o.out + "/table.md").find("left out of every metric"), std::string::npos);

  // The unmeasured frames of each test utterance, from the prepared corpus.
  auto rig = std::make_shared<const BlendshapeRig>(BlendshapeRig::load(cfg.data.rig));
  auto corpus = std::make_shared<const PreparedCorpus>(
      prepare_corpus(cfg.data, corpus_cache_path(cfg.data, cfg.run.dir), VertexLayout{}).corpus);
  const EvalSpace space = make_eval_space(corpus, rig, cfg.data, "lips", "upper_face");
  std::map<std::string, torch::Tensor> unmeasured;  // file stem -> [T] bool
  int64_t total = 0;
  for (const TestSequence& s : test_sequences(*corpus, Split::kTest)) {
    const torch::Tensor m = space.measured_frames(s);
    if (!m.defined()) continue;
    unmeasured[s.file_stem] = ~m;
    total += (~m).sum().item<int64_t>();
  }
  EXPECT_EQ(total, r.masked_frames);

  // GT with garbage on the unmeasured frames (exact elsewhere), and GT with garbage on one measured frame.
  auto derive = [&](const std::string& out, bool on_measured) {
    fs::create_directories(out);
    fs::copy_file(o.export_gt + "/method.yaml", out + "/method.yaml");
    for (const auto& e : fs::directory_iterator(o.export_gt)) {
      if (e.path().extension() != ".npy") continue;
      torch::Tensor t = read_npy(e.path()).clone();
      const auto it = unmeasured.find(e.path().stem().string());
      if (it != unmeasured.end()) {
        const torch::Tensor rows = on_measured ? (~it->second).nonzero().squeeze(1).narrow(0, 0, 1)
                                               : it->second.nonzero().squeeze(1);
        t.index_fill_(0, rows, 5.0);
      }
      write_npy(out + "/" + e.path().filename().string(), t);
    }
  };
  derive(dir.file("garbage_unmeasured"), false);
  derive(dir.file("garbage_measured"), true);
  EvaluateOptions e;
  e.out = dir.file("out2");
  e.plot_sequences = 0;
  e.baselines = false;
  e.methods = {{"unmeasured", dir.file("garbage_unmeasured")}, {"measured", dir.file("garbage_measured")}};
  const EvaluationResult g = evaluate(cfg, e);
  ASSERT_EQ(g.methods.size(), 2U);
  EXPECT_EQ(g.methods[0].metrics.MVE, 0.0);
  EXPECT_EQ(g.methods[0].metrics.LVE, 0.0);
  EXPECT_GT(g.methods[1].metrics.MVE, 0.0);
}

TEST_F(EvaluatorTest, ExternalNoisyGtAndSamples) {
  EvaluateOptions o = options("out3");
  o.export_gt = dir_->file("gt3");
  o.baselines = false;
  o.plot_sequences = 0;
  o.methods = {};
  // Baselines off and no method: the run still exports GT and writes an empty table.
  evaluate(*cfg_, o);
  const auto regions = nlohmann::json::parse(test::read_file(o.export_gt + "/regions.json"));
  const int64_t V = regions["vertices"].get<int64_t>();
  // GT + N(0, σ²) per coordinate: MVE ≈ σ·E‖N(0, I₃)‖ = 1.5958σ.
  const double sigma = 1e-3;
  torch::manual_seed(0);
  derive(o.export_gt, dir_->file("noisy"), "kind: deltas\nvertices: " + std::to_string(V) + "\n",
         [&](const torch::Tensor& t) { return t + sigma * torch::randn_like(t); });
  // Ten noisy samples as [K, T, V, 3] positions (template added back): Div ≈ √2 · 1.5958σ.
  derive(o.export_gt, dir_->file("noisy10"),
         "kind: positions\nvertices: " + std::to_string(V) + "\nsamples: 10\n", [&](const torch::Tensor& t) {
           const torch::Tensor tpl = read_npy(o.export_gt + "/templates/S01.npy");
           return (t.view({1, t.size(0), V, 3}) + tpl.unsqueeze(0).unsqueeze(0)).repeat({10, 1, 1, 1}) +
                  sigma * torch::randn({10, t.size(0), V, 3});
         });
  EvaluateOptions e = options("out4");
  e.baselines = false;
  e.methods = {{"noisy", dir_->file("noisy")}, {"noisy10", dir_->file("noisy10")}};
  e.metrics.diversity_all_pairs = true;
  const EvaluationResult r = evaluate(*cfg_, e);
  ASSERT_EQ(r.methods.size(), 2U);
  const MethodMetrics& n = r.methods[0].metrics;
  EXPECT_NEAR(n.MVE / sigma, 1.5958, 0.02);
  EXPECT_GT(n.LVE, 0);
  EXPECT_LT(n.LVE, 30 * sigma * sigma);  // max of |L| χ²₃ draws, far below any real lip error
  EXPECT_TRUE(r.methods[0].deterministic);
  const MethodMetrics& k = r.methods[1].metrics;
  EXPECT_FALSE(r.methods[1].deterministic);
  EXPECT_EQ(k.samples, 10);
  EXPECT_NEAR(k.MVE / sigma, 1.5958, 0.02);  // S01 and S02 share the procedural neutral
  EXPECT_NEAR(k.Div / sigma, 1.5958 * std::sqrt(2.0), 0.03);
  EXPECT_NEAR(k.DivAll / sigma, 1.5958 * std::sqrt(2.0), 0.03);
  EXPECT_LT(k.MEE, k.LVE);  // the sample mean averages the noise out
  EXPECT_LE(k.CE, k.LVE);
}

TEST_F(EvaluatorTest, BadExternalFolders) {
  EvaluateOptions o = options("out5");
  o.export_gt = dir_->file("gt5");
  o.baselines = false;
  evaluate(*cfg_, o);
  const auto regions = nlohmann::json::parse(test::read_file(o.export_gt + "/regions.json"));
  const int64_t V = regions["vertices"].get<int64_t>();
  const std::string ok_yaml = "kind: deltas\nvertices: " + std::to_string(V) + "\n";
  std::vector<std::string> files;
  for (const auto& f : fs::directory_iterator(o.export_gt))
    if (f.path().extension() == ".npy") files.push_back(f.path().filename().string());
  std::sort(files.begin(), files.end());
  ASSERT_GE(files.size(), 2U);
  auto run = [&](const std::string& dir) {
    EvaluateOptions e = options("bad");
    e.baselines = false;
    e.methods = {{"m", dir}};
    evaluate(*cfg_, e);
  };
  const auto same = [](const torch::Tensor& t) { return t; };
  // Missing and extra files in one message.
  derive(o.export_gt, dir_->file("b1"), ok_yaml, same);
  fs::remove(dir_->file("b1") + "/" + files[0]);
  fs::copy_file(dir_->file("b1") + "/" + files[1], dir_->file("b1") + "/stray__file.npy");
  try {
    run(dir_->file("b1"));
    ADD_FAILURE() << "expected DataError";
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("missing 1: " + files[0]), std::string::npos) << m;
    EXPECT_NE(m.find("extra 1: stray__file.npy"), std::string::npos) << m;
  }
  // Wrong dtype, NaN, too few frames, vertex count disagreeing with method.yaml, bad K.
  derive(o.export_gt, dir_->file("b2"), ok_yaml,
         [](const torch::Tensor& t) { return t.to(torch::kFloat64); });
  PN_EXPECT_THROW_WITH(run(dir_->file("b2")), DataError, ".npy: dtype Double, expected float32");
  derive(o.export_gt, dir_->file("b3"), ok_yaml, [](const torch::Tensor& t) {
    torch::Tensor c = t.clone();
    c[0][0] = NAN;
    return c;
  });
  PN_EXPECT_THROW_WITH(run(dir_->file("b3")), DataError, "1 non-finite value(s)");
  derive(o.export_gt, dir_->file("b4"), ok_yaml,
         [](const torch::Tensor& t) { return t.narrow(0, 0, t.size(0) - 5).clone(); });
  PN_EXPECT_THROW_WITH(run(dir_->file("b4")), DataError, "(tolerance 3)");
  derive(o.export_gt, dir_->file("b5"), ok_yaml,
         [](const torch::Tensor& t) { return t.narrow(1, 0, t.size(1) - 3).clone(); });
  PN_EXPECT_THROW_WITH(run(dir_->file("b5")), DataError,
                       "disagrees with method.yaml (vertices: " + std::to_string(V));
  derive(o.export_gt, dir_->file("b6"), ok_yaml + "samples: 4\n", [](const torch::Tensor& t) {
    return t.unsqueeze(0).repeat({4, 1, 1});
  });
  PN_EXPECT_THROW_WITH(run(dir_->file("b6")), ConfigError,
                       "b6/method.yaml: 4 samples do not split into 5/5 pairs");
  derive(o.export_gt, dir_->file("b7"), "kind: deltas\nvertices: 17\n", same);
  PN_EXPECT_THROW_WITH(run(dir_->file("b7")), DataError, "method.yaml: vertices: 17 matches neither");
  derive(o.export_gt, dir_->file("b8"), ok_yaml + "colour: red\n", same);
  PN_EXPECT_THROW_WITH(run(dir_->file("b8")), ConfigError, "colour");
}

/// A stand-in for a trained multi-subject run: GT + a per-condition offset, K noisy samples.
class FakeRun : public Method {
 public:
  explicit FakeRun(const EvalSpace& space, std::string name = "fake_run")
      : space_(space), name_(std::move(name)) {}
  const std::string& name() const override { return name_; }
  bool deterministic() const override { return false; }
  torch::Tensor predict(const TestSequence& seq, int64_t k) override {
    const torch::Tensor gt = space_.ground_truth(seq);
    return gt.unsqueeze(0) + 0.01 * torch::randn({k, gt.size(0), gt.size(1)});
  }
  std::vector<std::string> conditions() const override { return {"S01", "S02"}; }
  torch::Tensor predict_condition(const TestSequence& seq, const std::string& c) override {
    // Condition S02 moves every vertex by (0, 0.3, 0.4): |offset| = 0.5.
    const torch::Tensor gt = space_.ground_truth(seq);
    if (c == "S01") return gt;
    return gt + torch::tensor({0.0f, 0.3f, 0.4f}).repeat({space_.vertices});
  }

 private:
  const EvalSpace& space_;
  std::string name_;
};

// A run whose checkpoint holds NaN weights predicts NaN: that is one error naming the method and the
// utterance, never a table in which its LVE of 0 is the best value.
class NanRun : public FakeRun {
 public:
  explicit NanRun(const EvalSpace& space) : FakeRun(space, "nan_run") {}
  torch::Tensor predict(const TestSequence& seq, int64_t k) override {
    torch::Tensor p = FakeRun::predict(seq, k);
    p[0][1][2] = std::numeric_limits<float>::quiet_NaN();
    return p;
  }
};

TEST_F(EvaluatorTest, NonFinitePredictionsAreAnErrorNotANumber) {
  EvaluateOptions o = options("out_nan");
  o.runs = {"runs/nan"};
  o.run_factory = [&](const std::string&, const EvalSpace& space) {
    std::vector<std::unique_ptr<Method>> rows;
    rows.push_back(std::make_unique<NanRun>(space));
    return rows;
  };
  PN_EXPECT_THROW_WITH(evaluate(*cfg_, o), DataError,
                       "evaluate: method 'nan_run' predicted 1 non-finite value(s)");
  EXPECT_FALSE(fs::exists(o.out + "/table.md"));
}

TEST_F(EvaluatorTest, RunFactoryAndStyleDiversity) {
  EvaluateOptions o = options("out6");
  o.baselines = false;
  o.runs = {"runs/fake"};
  o.diversity_styles = true;
  std::string asked;
  o.run_factory = [&](const std::string& dir, const EvalSpace& space) {
    asked = dir;
    std::vector<std::unique_ptr<Method>> rows;
    rows.push_back(std::make_unique<FakeRun>(space));
    return rows;
  };
  const EvaluationResult r = evaluate(*cfg_, o);
  EXPECT_EQ(asked, "runs/fake");
  ASSERT_EQ(r.methods.size(), 1U);
  EXPECT_FALSE(r.methods[0].deterministic);
  EXPECT_EQ(r.methods[0].metrics.samples, 10);
  EXPECT_NEAR(r.methods[0].DivStyles, 0.5, 1e-6);
  EXPECT_GT(r.methods[0].metrics.Div, 0);
  const auto j = nlohmann::json::parse(test::read_file(o.out + "/results.json"));
  EXPECT_NEAR(j["methods"]["fake_run"]["DivStyles"].get<double>(), 0.5, 1e-6);
  // A row's numbers do not depend on the rows beside it: each prediction has its own seed, so an
  // extra stochastic row, and random numbers drawn while building it, change nothing.
  EvaluateOptions more = options("out6b");
  more.baselines = false;
  more.runs = {"runs/fake"};
  more.run_factory = [&](const std::string&, const EvalSpace& space) {
    std::vector<std::unique_ptr<Method>> rows;
    (void)torch::randn({1000});  // as a model's initialisation would
    rows.push_back(std::make_unique<FakeRun>(space, "another_run"));
    rows.push_back(std::make_unique<FakeRun>(space));
    return rows;
  };
  const EvaluationResult r2 = evaluate(*cfg_, more);
  ASSERT_EQ(r2.methods.size(), 2U);
  EXPECT_EQ(r2.methods[1].name, "fake_run");
  EXPECT_EQ(r2.methods[1].metrics.MVE, r.methods[0].metrics.MVE);
  EXPECT_EQ(r2.methods[1].metrics.Div, r.methods[0].metrics.Div);
  EXPECT_NE(r2.methods[0].metrics.MVE, r.methods[0].metrics.MVE);  // its own stream, not a copy
  // Without a factory, --run is one clear error.
  EvaluateOptions none = options("out7");
  none.runs = {"runs/x"};
  PN_EXPECT_THROW_WITH(evaluate(*cfg_, none), ConfigError, "--run 'runs/x'");
}

// --out: a folder holding the user's table.md is refused before any work and left as it was; the
// evaluator's own folder (its marker) is evaluated into again.
TEST_F(EvaluatorTest, OutputFolderOfTheUserIsRefusedItsOwnIsReused) {
  EvaluateOptions o = options("users");
  fs::create_directories(o.out);
  test::write_file(o.out + "/table.md", "my own table\n");
  PN_EXPECT_THROW_WITH(evaluate(*cfg_, o), DataError,
                       "evaluate --out " + o.out + ": the folder holds '" + o.out + "/table.md'");
  EXPECT_EQ(test::read_file(o.out + "/table.md"), "my own table\n");
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(o.out)) names.push_back(e.path().filename().string());
  EXPECT_EQ(names, std::vector<std::string>{"table.md"});  // nothing written beside it
  EvaluateOptions own = options("own");
  evaluate(*cfg_, own);
  EXPECT_TRUE(fs::exists(own.out + "/.phonemenet-evaluate"));
  test::write_file(own.out + "/table.md", "stale\n");
  evaluate(*cfg_, own);  // its own folder: replaced
  EXPECT_NE(test::read_file(own.out + "/table.md").find("| zero |"), std::string::npos);
}

/// Adds metrics to the table for one test and takes them out again, whatever the test does.
class AddedMetrics {
 public:
  explicit AddedMetrics(const std::vector<MetricDef>& defs) {
    for (const auto& d : defs) {
      add_metric(d);
      keys_.push_back(d.key);
    }
  }
  ~AddedMetrics() {
    for (const auto& k : keys_) remove_metric(k);
  }

 private:
  std::vector<std::string> keys_;
};

// Adding a metric is one entry and its function (metric_table.h): two toy metrics appear in every
// report (table.md, table.csv, results.json with its per-utterance values and intervals, the CLI
// summary) and in the experiment table over seeds, with values that can be checked exactly.
//   frames_seen: the utterance's scored frames (pooled over utterances: their mean)
//   MVE_again:   MVE computed a second time by its own function (pooled over frames: equals MVE)
TEST_F(EvaluatorTest, AToyMetricIsOneEntryAndItsFunction) {
  MetricDef frames;
  frames.key = frames.title = frames.csv = "frames_seen";
  frames.unit = MetricUnit::kRatio;
  frames.better = MetricBetter::kNone;
  frames.pooling = MetricPooling::kSequences;
  frames.per_sequence = "frames_seen";
  frames.shown =
      kMetricEvalTable | kMetricCsv | kMetricJson | kMetricInterval | kMetricSummary | kMetricExperiment;
  frames.compute = [](const torch::Tensor& gt, const torch::Tensor&, const MetricRegions&) {
    return static_cast<double>(gt.size(0));
  };
  MetricDef mve = frames;
  mve.key = mve.title = mve.csv = mve.per_sequence = "MVE_again";
  mve.unit = MetricUnit::kLength;
  mve.better = MetricBetter::kLower;
  mve.pooling = MetricPooling::kFrames;
  mve.compute = [](const torch::Tensor& gt, const torch::Tensor& preds, const MetricRegions& regions) {
    // Σ over frames of the mean over vertices of ‖gt − sample 0‖ (float64).
    const torch::Tensor d =
        (gt.to(torch::kFloat64) - preds[0].to(torch::kFloat64)).view({gt.size(0), regions.num_vertices, 3});
    return d.norm(2, -1).mean(1).sum().item<double>();
  };
  const AddedMetrics added({frames, mve});
  EXPECT_THROW(add_metric(frames), ConfigError);    // a key is taken once
  EXPECT_THROW(remove_metric("MVE"), ConfigError);  // built-ins stay

  EvaluateOptions o = options("toy_metric");
  const EvaluationResult r = evaluate(*cfg_, o);
  const auto j = nlohmann::json::parse(test::read_file(o.out + "/results.json"));
  for (const auto& mr : r.methods) {
    const nlohmann::json& e = j["methods"][mr.name];
    double sum = 0;
    for (const auto& s : mr.sequences) {
      EXPECT_EQ(e["per_sequence"][s.id]["frames_seen"].get<double>(), static_cast<double>(s.frames)) << s.id;
      sum += static_cast<double>(s.frames);
    }
    EXPECT_DOUBLE_EQ(e["frames_seen"].get<double>(), sum / static_cast<double>(mr.sequences.size()))
        << mr.name;
    EXPECT_NEAR(e["MVE_again"].get<double>(), mr.metrics.MVE, 1e-9 * mr.metrics.MVE) << mr.name;
    ASSERT_TRUE(e["intervals_95"].contains("MVE_again")) << mr.name;
    EXPECT_LE(e["intervals_95"]["MVE_again"][0].get<double>(), e["MVE_again"].get<double>());
    EXPECT_GE(e["intervals_95"]["MVE_again"][1].get<double>(), e["MVE_again"].get<double>());
    EXPECT_TRUE(r.summary["methods"][mr.name].contains("MVE_again"));
  }
  const std::string md = test::read_file(o.out + "/table.md");
  EXPECT_NE(md.find("| frames_seen |"), std::string::npos) << md;
  EXPECT_NE(md.find("| MVE_again (mm) |"), std::string::npos) << md;
  const std::string csv = test::read_file(o.out + "/table.csv");
  EXPECT_NE(csv.find(",frames_seen,"), std::string::npos) << csv;
  EXPECT_NE(csv.find(",MVE_again_mm,"), std::string::npos) << csv;

  // The experiment table rebuilds it per utterance like the built-ins (and checks it adds up).
  const ExperimentTable t = aggregate_seeds({SeedEvaluation{0, j, o.out + "/results.json"}}, "phoneme_mean");
  const MethodSummary* zero = t.find("zero");
  ASSERT_NE(zero, nullptr);
  ASSERT_TRUE(zero->metrics.count("MVE_again"));
  EXPECT_NEAR(zero->metrics.at("MVE_again").spread.mean, zero->metrics.at("MVE").spread.mean, 1e-6);
  EXPECT_TRUE(zero->metrics.at("MVE_again").compared);
  EXPECT_NE(experiment_table_markdown(t).find("MVE_again (mm)"), std::string::npos);
  EXPECT_NE(experiment_table_csv(t).find("zero,frames_seen,"), std::string::npos);
  bool described = false;
  for (const auto& m : experiment_metrics_json("mm", LipError::kMaxSquared))
    described = described || (m["key"] == "MVE_again" && m["unit"] == "mm" && m["better"] == "lower");
  EXPECT_TRUE(described);
}

// The table itself: unique keys, and every metric that is resampled or rebuilt has what that needs.
TEST(MetricTable, EntriesAreCompleteAndUnique) {
  std::set<std::string> keys, experiment;
  for (const MetricDef& d : metric_table()) {
    EXPECT_TRUE(keys.insert(d.key).second) << d.key;
    if (d.shown & kMetricExperiment) {
      EXPECT_TRUE(experiment.insert(experiment_key(d)).second) << d.key;
      EXPECT_FALSE(d.per_sequence.empty()) << d.key << ": the experiment rebuilds it per utterance";
    }
    if (d.shown & kMetricInterval) {
      EXPECT_NE(d.pooling, MetricPooling::kSummary) << d.key;
    }
    if (d.pooling == MetricPooling::kSpans) {
      EXPECT_TRUE(d.lip_piece != nullptr) << d.key;
    }
    EXPECT_FALSE(d.title.empty()) << d.key;
  }
  for (const char* k : {"MVE", "LVE", "FDD", "Div", "MEE", "CE", "closure_rate", "correlation"})
    EXPECT_NE(find_metric(k), nullptr) << k;
  EXPECT_EQ(experiment_key(*find_metric("closure_rate")), "closure");
  // Units: the lip error is squared with the default LVE and a length with MeshTalk's.
  EXPECT_EQ(metric_scale(MetricUnit::kLipError, LipError::kMaxSquared, 10, "mm", true).factor, 100);
  EXPECT_EQ(metric_scale(MetricUnit::kLipError, LipError::kMeshTalk, 10, "mm", true).name, "mm");
  EXPECT_EQ(metric_scale(MetricUnit::kShare, LipError::kMaxSquared, 10, "mm", true).factor, 100);
  EXPECT_EQ(metric_scale(MetricUnit::kShare, LipError::kMaxSquared, 10, "mm", false).factor, 1);
  MetricDef empty;
  empty.key = "nothing";
  EXPECT_THROW(add_metric(empty), ConfigError);  // neither compute nor value
  MetricDef unplaced = empty;
  unplaced.compute = [](const torch::Tensor&, const torch::Tensor&, const MetricRegions&) { return 1.0; };
  unplaced.shown = kMetricExperiment;
  EXPECT_THROW(add_metric(unplaced), ConfigError);  // resampled, but no per-utterance key
  EXPECT_EQ(find_metric("nothing"), nullptr);
}

}  // namespace test_evaluator_detail
}  // namespace phonemenet
