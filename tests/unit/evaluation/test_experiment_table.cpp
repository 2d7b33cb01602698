// The experiment table over seeds (evaluation/experiment_table.h) on hand-built results.json files
// whose statistics are worked out by hand below.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <string>
#include <vector>

#include "evaluation/experiment_table.h"
#include "phonemenet/core/errors.h"

namespace phonemenet {
namespace {

/// A results.json with deterministic methods, per-sequence MVE / LVE / FDD over two utterances of
/// two frames each (pooled-frame averaging): method value = (2·u1 + 2·u2) / 4.
nlohmann::json results(const std::vector<std::pair<std::string, std::pair<double, double>>>& methods) {
  nlohmann::json r;
  r["protocol"] = {{"averaging", "frames"}};
  r["units"] = {{"length", "mm"}, {"mm_per_unit", 1.0}};
  for (const auto& [name, mve] : methods) {
    nlohmann::json m;
    m["deterministic"] = true;
    const double value = (2 * mve.first + 2 * mve.second) / 4;
    m["MVE"] = value;
    m["LVE"] = 10 * value;
    m["FDD"] = (mve.first + mve.second) / 2;
    m["per_sequence"]["u1"] = {
        {"frames", 2}, {"MVE", mve.first}, {"LVE", 10 * mve.first}, {"FDD", mve.first}};
    m["per_sequence"]["u2"] = {
        {"frames", 2}, {"MVE", mve.second}, {"LVE", 10 * mve.second}, {"FDD", mve.second}};
    r["methods"][name] = m;
  }
  return r;
}

std::vector<SeedEvaluation> two_seeds() {
  // Seed 0: A = (1, 3) → 2.0, B = A + 1 → 3.0.  Seed 1: A = (2, 3) → 2.5, B = (3, 4) → 3.5.
  return {{0, results({{"A", {1, 3}}, {"B", {2, 4}}}), "seed_0.json"},
          {1, results({{"A", {2, 3}}, {"B", {3, 4}}}), "seed_1.json"}};
}

TEST(ExperimentTable, MeanStdIntervalAndPairedComparisonByHand) {
  const ExperimentTable t = aggregate_seeds(two_seeds(), "A", {"B", "A"});
  ASSERT_EQ(t.methods.size(), 2u);
  EXPECT_EQ(t.methods[0].name, "B");  // the requested order
  const MethodSummary* a = t.find("A");
  ASSERT_NE(a, nullptr);
  const MetricSummary& mve = a->metrics.at("MVE");
  ASSERT_EQ(mve.per_seed.size(), 2u);
  EXPECT_DOUBLE_EQ(mve.per_seed[0], 2.0);
  EXPECT_DOUBLE_EQ(mve.per_seed[1], 2.5);
  EXPECT_DOUBLE_EQ(mve.spread.mean, 2.25);
  EXPECT_NEAR(mve.spread.std, std::sqrt(2 * 0.25 * 0.25), 1e-12);  // sample std, n − 1 = 1
  // Resampling the two utterances (both seeds together): {u1,u1} → (2+4)/4 = 1.5 (p = 1/4),
  // {u1,u2} → 2.25 (1/2), {u2,u2} → (6+6)/4 = 3.0 (1/4): the 2.5 % / 97.5 % quantiles are 1.5 and 3.
  EXPECT_DOUBLE_EQ(mve.interval.lo, 1.5);
  EXPECT_DOUBLE_EQ(mve.interval.hi, 3.0);
  EXPECT_FALSE(mve.compared);  // the reference itself
  // B − A is +1 on every utterance and seed: the difference is exactly 1 in every resample.
  const MetricSummary& b = t.find("B")->metrics.at("MVE");
  ASSERT_TRUE(b.compared);
  EXPECT_DOUBLE_EQ(b.vs_reference.difference, 1.0);
  EXPECT_DOUBLE_EQ(b.vs_reference.lo, 1.0);
  EXPECT_DOUBLE_EQ(b.vs_reference.hi, 1.0);
  EXPECT_TRUE(b.vs_reference.significant);
  EXPECT_DOUBLE_EQ(b.vs_reference.p_value, 0.0);
  EXPECT_DOUBLE_EQ(t.find("B")->metrics.at("LVE").vs_reference.difference, 10.0);
  // FDD is a mean over utterances: A = ((1+3)/2, (2+3)/2) = (2, 2.5).
  EXPECT_DOUBLE_EQ(a->metrics.at("FDD").spread.mean, 2.25);
  // Deterministic methods have no Div / MEE / CE; no lip sync here.
  EXPECT_EQ(a->metrics.count("Div"), 0u);
  EXPECT_EQ(a->metrics.count("closure"), 0u);

  const std::string md = experiment_table_markdown(t);
  EXPECT_NE(md.find("| B | 3.25 ± 0.35 †"), std::string::npos) << md;
  EXPECT_NE(md.find("| A | **2.25 ± 0.35**"), std::string::npos) << md;
  EXPECT_NE(md.find("+1 [1, 1] p < 0.0005 *"), std::string::npos) << md;
  const nlohmann::json j = experiment_table_json(t);
  EXPECT_EQ(j["B"]["metrics"]["MVE"]["per_seed"].size(), 2u);
  EXPECT_TRUE(j["B"]["metrics"]["MVE"]["vs_reference"]["significant"].get<bool>());
  const std::string csv = experiment_table_csv(t);
  EXPECT_NE(csv.find("B,MVE,mm,3.25,"), std::string::npos) << csv;
}

TEST(ExperimentTable, LipSyncClosureRebuiltWithTheSeedsTau) {
  std::vector<SeedEvaluation> seeds = two_seeds();
  for (auto& s : seeds) {
    s.results["lipsync"]["tau"] = 0.5;
    auto& a = s.results["methods"]["A"];
    // u1: gaps 0.2 (closed) and 0.9 (open); u2: 0.4 (closed): 2 of 3 spans closed.
    a["per_sequence"]["u1"]["lipsync"] = {{"min_gap", {0.2, 0.9}}, {"correlation", 0.5}};
    a["per_sequence"]["u2"]["lipsync"] = {{"min_gap", {0.4}}, {"correlation", 0.7}};
    a["lipsync"] = {{"closure_rate", 2.0 / 3.0}, {"correlation", 0.6}};
  }
  const ExperimentTable t = aggregate_seeds(seeds, "A");
  EXPECT_NEAR(t.find("A")->metrics.at("closure").spread.mean, 100.0 * 2 / 3, 1e-9);
  EXPECT_NEAR(t.find("A")->metrics.at("opening_r").spread.mean, 0.6, 1e-12);
  EXPECT_EQ(t.find("B")->metrics.count("closure"), 0u);
}

TEST(ExperimentTable, RefusesSeedsThatDoNotAgree) {
  // A per-utterance value that no longer adds up to the method value.
  std::vector<SeedEvaluation> edited = two_seeds();
  edited[1].results["methods"]["A"]["MVE"] = 2.6;
  try {
    aggregate_seeds(edited, "A");
    FAIL() << "an edited results.json was accepted";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("seed_1.json: method 'A': MVE rebuilt"), std::string::npos)
        << e.what();
  }
  // Another test set.
  std::vector<SeedEvaluation> other = two_seeds();
  other[1].results["methods"]["A"]["per_sequence"].erase("u2");
  other[1].results["methods"]["A"]["per_sequence"]["u3"] =
      other[0].results["methods"]["A"]["per_sequence"]["u1"];
  EXPECT_THROW(aggregate_seeds(other, "A"), DataError);
  // A method missing from one seed.
  std::vector<SeedEvaluation> missing = two_seeds();
  missing[1].results["methods"].erase("B");
  EXPECT_THROW(aggregate_seeds(missing, "A"), DataError);
  // A NaN where the method defines the metric.
  std::vector<SeedEvaluation> nan = two_seeds();
  nan[0].results["methods"]["A"]["per_sequence"]["u1"]["MVE"] = nullptr;
  EXPECT_THROW(aggregate_seeds(nan, "A"), DataError);
  // An unknown reference.
  EXPECT_THROW(aggregate_seeds(two_seeds(), "C"), ConfigError);
}

}  // namespace
}  // namespace phonemenet
