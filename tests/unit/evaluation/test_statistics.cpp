// Statistics (evaluation/statistics.h): bootstrap intervals and the paired comparison on cases
// whose answers can be worked out by hand.
#include <c10/util/Exception.h>
#include <gtest/gtest.h>

#include <cmath>

#include "evaluation/statistics.h"
#include "tests/support.h"

namespace phonemenet {
namespace test_statistics_detail {

RatioSamples per_sequence(const std::vector<std::vector<double>>& values) {
  RatioSamples x;
  x.num = values;
  for (const auto& s : values) x.den.emplace_back(s.size(), 1.0);
  return x;
}

TEST(Statistics, RatioStatisticPoolsFramesAndSeeds) {
  // Frame-pooled: utterances of 2 and 3 frames with error sums 10 and 30: 40 / 5 = 8 (not (5 + 10) / 2).
  RatioSamples frames;
  frames.num = {{10, 30}};
  frames.den = {{2, 3}};
  EXPECT_DOUBLE_EQ(ratio_statistic(frames), 8.0);
  // Two seeds of two per-sequence values: (1 + 2 + 3 + 4) / 4.
  EXPECT_DOUBLE_EQ(ratio_statistic(per_sequence({{1, 2}, {3, 4}})), 2.5);
  EXPECT_TRUE(std::isnan(ratio_statistic(RatioSamples{})));
}

// Two utterances with values 1 and 3: a resample is {1,1}, {1,3}, {3,1} or {3,3}, so the resampled
// mean is 1 with probability 1/4, 2 with 1/2 and 3 with 1/4. The 2.5 % and 97.5 % quantiles of
// that distribution are 1 and 3.
TEST(Statistics, BootstrapIntervalOfTwoUtterances) {
  const Interval i = bootstrap_interval(per_sequence({{1, 3}}), 4000, 7);
  EXPECT_DOUBLE_EQ(i.value, 2.0);
  EXPECT_DOUBLE_EQ(i.lo, 1.0);
  EXPECT_DOUBLE_EQ(i.hi, 3.0);
  // Constant data: the interval is the point. The same seed gives the same interval.
  const Interval c = bootstrap_interval(per_sequence({{5, 5, 5}, {5, 5, 5}}), 500, 1);
  EXPECT_DOUBLE_EQ(c.lo, 5.0);
  EXPECT_DOUBLE_EQ(c.hi, 5.0);
  const RatioSamples x = per_sequence({{0, 1, 5, 2, 9, 4}});
  const Interval a = bootstrap_interval(x, 1000, 3), b = bootstrap_interval(x, 1000, 3);
  EXPECT_EQ(a.lo, b.lo);
  EXPECT_EQ(a.hi, b.hi);
  EXPECT_LT(a.lo, a.value);
  EXPECT_GT(a.hi, a.value);
  EXPECT_GE(a.lo, 0.0);  // never outside what a resample can give
  EXPECT_LE(a.hi, 9.0);
  // A NaN input gives NaN bounds, never a number.
  const Interval n = bootstrap_interval(per_sequence({{1, NAN}}), 100, 0);
  EXPECT_TRUE(std::isnan(n.lo) && std::isnan(n.hi));
}

TEST(Statistics, PairedComparisonByHand) {
  // A = B + 1 on every utterance: the difference is 1 in every resample.
  const RatioSamples b = per_sequence({{2, 5, 3}, {4, 1, 6}});
  RatioSamples a = b;
  for (auto& s : a.num)
    for (double& v : s) v += 1;
  PairedComparison p = paired_bootstrap(a, b, 1000, 5);
  EXPECT_DOUBLE_EQ(p.difference, 1.0);
  EXPECT_DOUBLE_EQ(p.lo, 1.0);
  EXPECT_DOUBLE_EQ(p.hi, 1.0);
  EXPECT_DOUBLE_EQ(p.p_value, 0.0);
  EXPECT_TRUE(p.significant);
  // Against itself: 0, p = 1, not significant.
  p = paired_bootstrap(b, b, 1000, 5);
  EXPECT_DOUBLE_EQ(p.difference, 0.0);
  EXPECT_DOUBLE_EQ(p.p_value, 1.0);
  EXPECT_FALSE(p.significant);
  // Differences +1 and −1 on two utterances: the resampled mean difference is −1, 0 or +1 with
  // probabilities 1/4, 1/2, 1/4: interval [−1, 1]; #{D ≤ 0} and #{D ≥ 0} are each ~3/4 of the
  // resamples, so p = min(1, 2 · 3/4) = 1.
  p = paired_bootstrap(per_sequence({{2, 0}}), per_sequence({{1, 1}}), 4000, 9);
  EXPECT_DOUBLE_EQ(p.difference, 0.0);
  EXPECT_DOUBLE_EQ(p.lo, -1.0);
  EXPECT_DOUBLE_EQ(p.hi, 1.0);
  EXPECT_DOUBLE_EQ(p.p_value, 1.0);
  EXPECT_FALSE(p.significant);
  // Frame-pooled and paired: A's error sums exceed B's by exactly one per frame (utterances of 1 and
  // 3 frames), so every resample's difference of pooled means is exactly 1.
  RatioSamples fa, fb;
  fa.num = {{2, 12}};
  fa.den = {{1, 3}};
  fb.num = {{1, 9}};
  fb.den = {{1, 3}};
  p = paired_bootstrap(fa, fb, 500, 2);
  EXPECT_DOUBLE_EQ(p.difference, 1.0);
  EXPECT_DOUBLE_EQ(p.lo, 1.0);
  EXPECT_DOUBLE_EQ(p.hi, 1.0);
  PN_EXPECT_THROW_WITH(paired_bootstrap(per_sequence({{1, 2}}), per_sequence({{1, 2, 3}}), 10, 0), c10::Error,
                       "must have the same seeds and utterances");
  PN_EXPECT_THROW_WITH(bootstrap_interval(per_sequence({{1}}), 0, 0), c10::Error, "resamples must be >= 1");
}

TEST(Statistics, SpreadOverSeeds) {
  const SeedSpread s = seed_spread({1, 2, 3});
  EXPECT_DOUBLE_EQ(s.mean, 2.0);
  EXPECT_DOUBLE_EQ(s.std, 1.0);  // sample std: sqrt((1 + 0 + 1) / 2)
  EXPECT_EQ(s.n, 3);
  EXPECT_TRUE(std::isnan(seed_spread({4}).std));
  PN_EXPECT_THROW_WITH(seed_spread({1, NAN}), c10::Error, "not finite");
  EXPECT_DOUBLE_EQ(percentile({4, 1, 3, 2}, 0.5), 2.5);
}

}  // namespace test_statistics_detail
}  // namespace phonemenet
