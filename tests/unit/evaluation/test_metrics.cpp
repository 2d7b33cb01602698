// Metrics: hand-computed cases and the NumPy oracle (tests/reference/metrics_oracle.py).
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <set>

#include "evaluation/metrics.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/npy.h"
#include "tests/support.h"

namespace phonemenet {
namespace test_metrics_detail {

using test::TempDir;

MetricRegions regions_of(int64_t v, std::vector<int64_t> lips, std::vector<int64_t> upper) {
  MetricRegions r;
  r.num_vertices = v;
  r.lips = std::move(lips);
  r.upper_face = std::move(upper);
  return r;
}

/// Dyadic values (exact in float32) so offsets add without rounding.
torch::Tensor dyadic(std::vector<int64_t> shape, int64_t seed) {
  torch::manual_seed(seed);
  return torch::randint(-64, 64, shape, torch::kFloat) / 16.0;
}

double rel(double a, double b) {
  return std::abs(a - b) / std::max({std::abs(a), std::abs(b), 1e-300});
}

// Code accuracy on a hand-built case: 2 frames x 2 code slots, 3 of 4 codes right; two samples
// against one truth pool their positions; empty is NaN, not 0.
TEST(Metrics, CodeAccuracyIsTheShareOfMatchingCodes) {
  const torch::Tensor truth = torch::tensor({5, 7, 1, 1}, torch::kInt64);
  EXPECT_DOUBLE_EQ(code_accuracy(torch::tensor({5, 7, 2, 1}, torch::kInt64), truth), 0.75);
  const torch::Tensor two = torch::tensor({{5, 7, 1, 1}, {0, 0, 0, 1}}, torch::kInt64);
  EXPECT_DOUBLE_EQ(code_accuracy(two, truth.unsqueeze(0)), 5.0 / 8.0);
  EXPECT_TRUE(std::isnan(code_accuracy(torch::zeros({0}, torch::kInt64), torch::zeros({0}, torch::kInt64))));
  EXPECT_THROW(code_accuracy(truth, torch::tensor({1, 2}, torch::kInt64)), c10::Error);
}

TEST(Metrics, ConstantOffsetGivesNormAndSquaredNorm) {
  // 6 vertices, 5 frames; every vertex of every frame of every sample is moved by δ = (0.5, -0.25, 1).
  const int64_t V = 6, T = 5;
  const torch::Tensor gt = dyadic({T, V * 3}, 1);
  const torch::Tensor delta = torch::tensor({0.5f, -0.25f, 1.0f}).repeat({V});
  const torch::Tensor pred = (gt + delta).unsqueeze(0).repeat({10, 1, 1});
  const double norm2 = 0.25 + 0.0625 + 1.0;  // 1.3125
  MetricOptions all;
  all.diversity_all_pairs = true;
  const SequenceMetrics s = sequence_metrics("a/b", gt, pred, regions_of(V, {1, 2}, {4, 5}), all);
  EXPECT_EQ(s.frames, T);
  EXPECT_EQ(s.samples, 10);
  EXPECT_NEAR(s.mve_sum / T, std::sqrt(norm2), 1e-12);
  EXPECT_NEAR(s.lve_sum / T, norm2, 1e-12);
  EXPECT_NEAR(s.mee_sum / T, norm2, 1e-12);
  EXPECT_NEAR(s.ce_sum / T, norm2, 1e-12);
  EXPECT_EQ(s.best_sample, 0);  // all equal: the first minimum wins
  EXPECT_NEAR(s.div, 0.0, 1e-15);
  EXPECT_NEAR(s.div_all, 0.0, 1e-15);
  // The same offset on GT and prediction (a template-relative test) leaves FDD at zero.
  const SequenceMetrics same = sequence_metrics("a/b", gt, gt.unsqueeze(0), regions_of(V, {1}, {4, 5}), {});
  EXPECT_EQ(same.fdd, 0.0);
  EXPECT_EQ(same.mve_sum, 0.0);
  EXPECT_TRUE(std::isnan(same.div));  // K = 1
}

TEST(Metrics, FddIsSignedStdOfSquaredDisplacement) {
  // Upper vertices 0 and 1. Vertex 0 moves x = 0, 2 (q = 0, 4: population std 2); vertex 1 stays at
  // (1, 0, 0) (q = 1, 1: std 0). D = (2 + 0) / 2 = 1 for GT; the prediction is still: D̂ = 0.
  torch::Tensor gt = torch::zeros({2, 3 * 3});
  gt[1][0] = 2.0f;
  gt[0][3] = 1.0f;
  gt[1][3] = 1.0f;
  const torch::Tensor still = torch::zeros({1, 2, 9});
  const auto r = regions_of(3, {2}, {0, 1});
  EXPECT_NEAR(sequence_metrics("s", gt, still, r, {}).fdd, 1.0, 1e-15);
  // Swapped roles: the prediction moves more than GT -> negative.
  EXPECT_NEAR(sequence_metrics("s", still[0], gt.unsqueeze(0), r, {}).fdd, -1.0, 1e-15);
  MetricAccumulator acc;
  acc.add(sequence_metrics("s", gt, still, r, {}));
  acc.add(sequence_metrics("t", still[0], gt.unsqueeze(0), r, {}));
  const MethodMetrics m = acc.result();
  EXPECT_NEAR(m.FDD, 0.0, 1e-15);
  EXPECT_NEAR(m.FDD_abs, 1.0, 1e-15);
}

TEST(Metrics, MeeCeAndDiversityOfOpposedSamples) {
  // K = 2 samples at +δ and −δ: their mean is GT (MEE = 0), each has LVE |δ|² (CE = |δ|²), the
  // pair is 2|δ| apart everywhere (Div = 2|δ| with one pair).
  const int64_t V = 4, T = 3;
  const torch::Tensor gt = dyadic({T, V * 3}, 2);
  const torch::Tensor delta = torch::tensor({0.0f, 0.75f, 0.0f}).repeat({V});
  const torch::Tensor pred = torch::stack({gt + delta, gt - delta});
  MetricOptions o;
  o.diversity_pairs = 1;
  o.diversity_all_pairs = true;
  const SequenceMetrics s = sequence_metrics("x", gt, pred, regions_of(V, {0, 3}, {1}), o);
  EXPECT_NEAR(s.mee_sum, 0.0, 1e-15);
  EXPECT_NEAR(s.ce_sum / T, 0.5625, 1e-12);
  EXPECT_NEAR(s.div, 1.5, 1e-12);
  EXPECT_NEAR(s.div_all, 1.5, 1e-12);
  // A better second sample is chosen by CE (per sequence, by total LVE).
  const torch::Tensor pred2 = torch::stack({gt + delta, gt + 0.5 * delta});
  const SequenceMetrics s2 = sequence_metrics("x", gt, pred2, regions_of(V, {0, 3}, {1}), o);
  EXPECT_EQ(s2.best_sample, 1);
  EXPECT_NEAR(s2.ce_sum / T, 0.5625 / 4, 1e-12);
  EXPECT_NEAR(s2.lve_sum / T, 0.5625, 1e-12);
}

TEST(Metrics, TruncatesToTheShorterSequence) {
  const int64_t V = 3;
  const torch::Tensor gt = dyadic({8, V * 3}, 3);
  torch::Tensor pred = torch::zeros({1, 12, V * 3});
  pred.narrow(1, 0, 8).copy_(gt.unsqueeze(0));
  pred.narrow(1, 8, 4).fill_(100.0f);  // beyond GT: ignored
  const auto r = regions_of(V, {0}, {1});
  const SequenceMetrics longer = sequence_metrics("t", gt, pred, r, {});
  EXPECT_EQ(longer.frames, 8);
  EXPECT_EQ(longer.mve_sum, 0.0);
  const SequenceMetrics shorter = sequence_metrics("t", gt, gt.narrow(0, 0, 5).unsqueeze(0), r, {});
  EXPECT_EQ(shorter.frames, 5);
  EXPECT_EQ(shorter.lve_per_frame.size(), 5U);
}

TEST(Metrics, PooledAndPerSequenceAveraging) {
  // Sequence a: 1 frame with LVE 4; sequence b: 3 frames with LVE 0. Pooled: 4/4 = 1; per sequence: 2.
  const auto r = regions_of(1, {0}, {0});
  const SequenceMetrics a =
      sequence_metrics("a", torch::tensor({{2.0f, 0.0f, 0.0f}}), torch::zeros({1, 1, 3}), r, {});
  const SequenceMetrics b = sequence_metrics("b", torch::zeros({3, 3}), torch::zeros({1, 3, 3}), r, {});
  MetricAccumulator pooled(Averaging::kPooledFrames), per(Averaging::kPerSequence);
  for (const auto* s : {&a, &b}) {
    pooled.add(*s);
    per.add(*s);
  }
  EXPECT_DOUBLE_EQ(pooled.result().LVE, 1.0);
  EXPECT_DOUBLE_EQ(per.result().LVE, 2.0);
  EXPECT_TRUE(std::isnan(pooled.result().MEE));  // deterministic: N/A
  EXPECT_TRUE(std::isnan(pooled.result().Div));
}

TEST(Metrics, DiversityOrderIsASeededPermutation) {
  const auto o = diversity_order("subj/utt1", 10, 7);
  EXPECT_EQ(o, diversity_order("subj/utt1", 10, 7));
  std::vector<int64_t> sorted = o;
  std::sort(sorted.begin(), sorted.end());
  std::vector<int64_t> iota(10);
  std::iota(iota.begin(), iota.end(), 0);
  EXPECT_EQ(sorted, iota);
  std::set<std::vector<int64_t>> distinct;
  for (uint64_t seed = 0; seed < 8; ++seed) distinct.insert(diversity_order("subj/utt1", 10, seed));
  EXPECT_GT(distinct.size(), 6U);
  EXPECT_NE(diversity_order("subj/utt1", 10, 0), diversity_order("subj/utt2", 10, 0));
}

TEST(Metrics, ConditionDiversityIsTheAllPairsMean) {
  // Three conditions of 2 frames, 2 vertices: offsets 0, δ, 2δ with |δ| = 0.5 -> pair distances
  // 0.5, 1, 0.5 -> mean 2/3.
  const torch::Tensor base = dyadic({2, 6}, 4);
  const torch::Tensor d = torch::tensor({0.0f, 0.5f, 0.0f, 0.0f, 0.5f, 0.0f});
  EXPECT_NEAR(condition_diversity(torch::stack({base, base + d, base + 2 * d}), 2), 2.0 / 3.0, 1e-12);
  EXPECT_THROW(condition_diversity(base.unsqueeze(0), 2), c10::Error);
}

TEST(Metrics, BadInput) {
  MetricOptions o;
  EXPECT_NO_THROW(check_diversity_samples(1, o, "m"));
  EXPECT_NO_THROW(check_diversity_samples(10, o, "m"));
  PN_EXPECT_THROW_WITH(check_diversity_samples(4, o, "preds/method.yaml"), ConfigError,
                       "preds/method.yaml: 4 samples do not split into 5/5 pairs");
  const auto r = regions_of(3, {0}, {1});
  PN_EXPECT_THROW_WITH(sequence_metrics("s", torch::zeros({4, 9}), torch::zeros({1, 4, 12}), r, {}),
                       c10::Error, "expected 9 values per frame");
  PN_EXPECT_THROW_WITH(
      sequence_metrics("s", torch::zeros({4, 9}), torch::zeros({1, 4, 9}), regions_of(3, {5}, {1}), {}),
      c10::Error, "region vertex 5 out of range");
  EXPECT_THROW(parse_lip_error("max"), ConfigError);
  EXPECT_EQ(parse_averaging("sequences"), Averaging::kPerSequence);
}

// ---------------------------------------------------------------- NumPy oracle

int run_oracle(const std::string& dir) {
  const std::string py = test::env_or("PHONEMENET_PYTHON", "/usr/bin/python3");
  const std::string src = test::env_or("PHONEMENET_SOURCE_DIR", test::test_data() + "/../..");
  if (!std::filesystem::exists(py)) return -1;
  const std::string cmd =
      py + " " + src + "/tests/reference/metrics_oracle.py " + dir + " > " + dir + "/oracle.log 2>&1";
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : 128;
}

void check_against_oracle(LipError lip) {
  TempDir dir("oracle");
  torch::manual_seed(11);
  const int64_t V = 40, K = 10;
  std::vector<int64_t> lips, upper;
  for (int64_t v = 0; v < V; ++v) (v % 3 == 0 ? lips : upper).push_back(v);
  upper.resize(15);
  MetricRegions r = regions_of(V, lips, upper);
  MetricOptions o;
  o.lip_error = lip;
  o.seed = 5;
  o.diversity_all_pairs = true;
  MetricOptions paired_only = o;  // the paired Diversity without the all-pairs buffers (other code path)
  paired_only.diversity_all_pairs = false;
  nlohmann::json seqs = nlohmann::json::array();
  std::vector<SequenceMetrics> mine;
  const std::vector<std::pair<int64_t, int64_t>> lengths = {{17, 17}, {23, 20}, {9, 14}};
  for (size_t i = 0; i < lengths.size(); ++i) {
    const torch::Tensor gt = torch::randn({lengths[i].first, V * 3});
    const torch::Tensor pred = torch::randn({K, lengths[i].second, V * 3}) * 0.5 + 0.3;
    const std::string id = "subject" + std::to_string(i) + "/utt";
    write_npy(dir.file("gt" + std::to_string(i) + ".npy"), gt);
    write_npy(dir.file("pred" + std::to_string(i) + ".npy"), pred);
    mine.push_back(sequence_metrics(id, gt, pred, r, o));
    const SequenceMetrics p = sequence_metrics(id, gt, pred, r, paired_only);
    EXPECT_TRUE(std::isnan(p.div_all));
    EXPECT_LT(rel(p.div, mine.back().div), 1e-12);
    EXPECT_EQ(p.mve_sum, mine.back().mve_sum);
    seqs.push_back({{"gt", "gt" + std::to_string(i) + ".npy"},
                    {"pred", "pred" + std::to_string(i) + ".npy"},
                    {"order", mine.back().diversity_order}});
  }
  nlohmann::json c = {{"sequences", seqs},
                      {"lips", lips},
                      {"upper", upper},
                      {"pairs", 5},
                      {"lip_error", lip_error_name(lip)}};
  test::write_file(dir.file("case.json"), c.dump());
  const int rc = run_oracle(dir.path().string());
  if (rc == -1 || rc == 77) PN_SKIP_MISSING_DEPENDENCY("no /usr/bin/python3 with numpy");
  ASSERT_EQ(rc, 0) << test::read_file(dir.file("oracle.log"));
  const nlohmann::json ref = nlohmann::json::parse(test::read_file(dir.file("oracle.json")));
  for (size_t i = 0; i < mine.size(); ++i) {
    const auto& e = ref["sequences"][i];
    const SequenceMetrics& s = mine[i];
    const double T = static_cast<double>(s.frames);
    EXPECT_EQ(e["frames"].get<int64_t>(), s.frames);
    EXPECT_LT(rel(e["MVE"].get<double>(), s.mve_sum / T), 1e-9) << i;
    EXPECT_LT(rel(e["LVE"].get<double>(), s.lve_sum / T), 1e-9) << i;
    EXPECT_LT(rel(e["MEE"].get<double>(), s.mee_sum / T), 1e-9) << i;
    EXPECT_LT(rel(e["CE"].get<double>(), s.ce_sum / T), 1e-9) << i;
    EXPECT_LT(rel(e["FDD"].get<double>(), s.fdd), 1e-9) << i;
    EXPECT_LT(rel(e["Div"].get<double>(), s.div), 1e-9) << i;
    EXPECT_LT(rel(e["DivAll"].get<double>(), s.div_all), 1e-9) << i;
    EXPECT_EQ(e["best"].get<int64_t>(), s.best_sample) << i;
  }
  MetricAccumulator pooled(Averaging::kPooledFrames), per(Averaging::kPerSequence);
  for (const auto& s : mine) {
    pooled.add(s);
    per.add(s);
  }
  const MethodMetrics p = pooled.result(), q = per.result();
  EXPECT_LT(rel(ref["pooled"]["MVE"].get<double>(), p.MVE), 1e-9);
  EXPECT_LT(rel(ref["pooled"]["LVE"].get<double>(), p.LVE), 1e-9);
  EXPECT_LT(rel(ref["pooled"]["MEE"].get<double>(), p.MEE), 1e-9);
  EXPECT_LT(rel(ref["pooled"]["CE"].get<double>(), p.CE), 1e-9);
  EXPECT_LT(rel(ref["per_sequence_mean"]["LVE"].get<double>(), q.LVE), 1e-9);
  EXPECT_LT(rel(ref["per_sequence_mean"]["MVE"].get<double>(), q.MVE), 1e-9);
  EXPECT_LT(rel(ref["FDD"].get<double>(), p.FDD), 1e-9);
  EXPECT_LT(rel(ref["FDD_abs"].get<double>(), p.FDD_abs), 1e-9);
  EXPECT_LT(rel(ref["Div"].get<double>(), p.Div), 1e-9);
  EXPECT_LT(rel(ref["DivAll"].get<double>(), p.DivAll), 1e-9);
}

TEST(MetricsOracle, MatchesNumpyMaxSquared) {
  check_against_oracle(LipError::kMaxSquared);
}
TEST(MetricsOracle, MatchesNumpyMeshTalk) {
  check_against_oracle(LipError::kMeshTalk);
}

}  // namespace test_metrics_detail
}  // namespace phonemenet
