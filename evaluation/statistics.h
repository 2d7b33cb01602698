#pragma once
/// Statistics a reviewer asks for: intervals over test utterances, the spread over seeds, and a
/// paired comparison of two methods on the same utterances and seeds. Numbers in, numbers out.
///
/// Every test-set metric here is a ratio of sums over units: MVE = Σ_u Σ_t e / Σ_u T_u (frame
/// pooled), FDD = Σ_u fdd_u / Σ_u 1 (per sequence). A RatioSamples holds, per seed s and utterance u,
/// the numerator n[s][u] and the denominator d[s][u]; the statistic is Σ_s Σ_u n / Σ_s Σ_u d.
///
/// Bootstrap (percentile): B resamples of the U utterances with replacement, the same resample for
/// every seed (utterances are the sampling unit; seeds are repeated measurements of each). The
/// interval is the (1 − level)/2 and (1 + level)/2 quantiles of the resampled statistic, linearly
/// interpolated. The resamples come from a SplitMix64 stream seeded with `seed`, so an interval is
/// a pure function of its inputs and its seed.
///
/// Paired comparison of A against B on the same units: the difference D = stat(A) − stat(B) and,
/// with one resample shared by A and B each time, its bootstrap interval and a two-sided p-value
/// p = min(1, 2 · min(#{D* ≤ 0}, #{D* ≥ 0}) / B'), B' the resamples with a defined D* (all of them
/// unless a resample's denominator is 0). `significant` means the interval excludes 0.
#include <cstdint>
#include <limits>
#include <vector>

namespace phonemenet {

/// Numerators and denominators [seeds][utterances] (every seed has the same utterances).
struct RatioSamples {
  std::vector<std::vector<double>> num, den;
};

struct Interval {
  double value = std::numeric_limits<double>::quiet_NaN();  ///< the statistic on the data
  double lo = std::numeric_limits<double>::quiet_NaN(), hi = std::numeric_limits<double>::quiet_NaN();
};

struct PairedComparison {
  double difference = std::numeric_limits<double>::quiet_NaN();  ///< stat(A) − stat(B)
  double lo = std::numeric_limits<double>::quiet_NaN(), hi = std::numeric_limits<double>::quiet_NaN();
  double p_value = std::numeric_limits<double>::quiet_NaN();
  bool significant = false;
};

struct SeedSpread {
  double mean = std::numeric_limits<double>::quiet_NaN();
  double std = std::numeric_limits<double>::quiet_NaN();  ///< sample std (n − 1); NaN for one seed
  int64_t n = 0;
};

/// Σ num / Σ den over every seed and utterance (NaN when Σ den is 0).
double ratio_statistic(const RatioSamples& x);

/// Percentile bootstrap interval (file comment). c10::Error for ragged or mismatched inputs,
/// B < 1 or a level outside (0, 1); NaN bounds when there is no utterance or a non-finite value.
Interval bootstrap_interval(const RatioSamples& x, int64_t resamples = 2000, uint64_t seed = 0,
                            double level = 0.95);

/// Paired bootstrap of A − B (file comment); A and B must have the same seeds × utterances.
PairedComparison paired_bootstrap(const RatioSamples& a, const RatioSamples& b, int64_t resamples = 2000,
                                  uint64_t seed = 0, double level = 0.95);

/// Mean and sample standard deviation of per-seed values (NaN entries are an error: c10::Error).
SeedSpread seed_spread(const std::vector<double>& per_seed);

/// Linear-interpolated quantile (q in [0, 1]) of the values; NaN for an empty list.
double percentile(std::vector<double> values, double q);

}  // namespace phonemenet
