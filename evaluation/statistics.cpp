#include "evaluation/statistics.h"

#include <c10/util/Exception.h>

#include <algorithm>
#include <cmath>

#include "phonemenet/core/rng.h"

namespace phonemenet {

namespace statistics_detail {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// Number of utterances; checks the shape (every seed the same utterances, num and den alike).
size_t check_shape(const RatioSamples& x, const char* what) {
  TORCH_CHECK(x.num.size() == x.den.size(), what, ": ", x.num.size(), " seeds of numerators but ",
              x.den.size(), " of denominators");
  const size_t U = x.num.empty() ? 0 : x.num[0].size();
  for (size_t s = 0; s < x.num.size(); ++s)
    TORCH_CHECK(x.num[s].size() == U && x.den[s].size() == U, what, ": seed ", s, " has ", x.num[s].size(),
                "/", x.den[s].size(), " utterances, seed 0 has ", U);
  return U;
}

bool all_finite(const RatioSamples& x) {
  for (size_t s = 0; s < x.num.size(); ++s)
    for (size_t u = 0; u < x.num[s].size(); ++u)
      if (!std::isfinite(x.num[s][u]) || !std::isfinite(x.den[s][u])) return false;
  return true;
}

/// Per utterance, the sums over seeds (the statistic only needs them once utterances are resampled).
void per_utterance(const RatioSamples& x, std::vector<double>& n, std::vector<double>& d) {
  const size_t U = x.num.empty() ? 0 : x.num[0].size();
  n.assign(U, 0);
  d.assign(U, 0);
  for (size_t s = 0; s < x.num.size(); ++s)
    for (size_t u = 0; u < U; ++u) {
      n[u] += x.num[s][u];
      d[u] += x.den[s][u];
    }
}

/// Resample counts: how often each of the U utterances is drawn in one resample.
void draw_counts(SplitMix64& rng, size_t U, std::vector<int64_t>& counts) {
  counts.assign(U, 0);
  for (size_t i = 0; i < U; ++i) ++counts[static_cast<size_t>(rng.below(static_cast<uint64_t>(U)))];
}

double weighted_ratio(const std::vector<double>& n, const std::vector<double>& d,
                      const std::vector<int64_t>& c) {
  double sn = 0, sd = 0;
  for (size_t u = 0; u < n.size(); ++u) {
    sn += static_cast<double>(c[u]) * n[u];
    sd += static_cast<double>(c[u]) * d[u];
  }
  return sd != 0 ? sn / sd : kNaN;
}

void check_options(int64_t resamples, double level) {
  TORCH_CHECK(resamples >= 1, "bootstrap: resamples must be >= 1, got ", resamples);
  TORCH_CHECK(level > 0 && level < 1, "bootstrap: level must be in (0, 1), got ", level);
}

/// The quantiles of the finite resampled values (NaN ones are resamples whose denominator was 0).
std::pair<double, double> bounds(std::vector<double> v, double level) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  return {percentile(v, (1 - level) / 2), percentile(v, (1 + level) / 2)};
}

}  // namespace statistics_detail

double percentile(std::vector<double> values, double q) {
  if (values.empty()) return statistics_detail::kNaN;
  std::sort(values.begin(), values.end());
  const double pos = q * static_cast<double>(values.size() - 1);
  const auto i = static_cast<size_t>(std::floor(pos));
  const size_t j = std::min(values.size() - 1, i + 1);
  return values[i] + (values[j] - values[i]) * (pos - static_cast<double>(i));
}

double ratio_statistic(const RatioSamples& x) {
  statistics_detail::check_shape(x, "ratio_statistic");
  double n = 0, d = 0;
  for (size_t s = 0; s < x.num.size(); ++s)
    for (size_t u = 0; u < x.num[s].size(); ++u) {
      n += x.num[s][u];
      d += x.den[s][u];
    }
  return d != 0 ? n / d : statistics_detail::kNaN;
}

Interval bootstrap_interval(const RatioSamples& x, int64_t resamples, uint64_t seed, double level) {
  namespace d = statistics_detail;
  d::check_options(resamples, level);
  const size_t U = d::check_shape(x, "bootstrap_interval");
  Interval out;
  out.value = ratio_statistic(x);
  if (U == 0 || !d::all_finite(x)) return out;
  std::vector<double> n, den;
  d::per_utterance(x, n, den);
  SplitMix64 rng(seed);
  std::vector<int64_t> counts;
  std::vector<double> stats;
  stats.reserve(static_cast<size_t>(resamples));
  for (int64_t b = 0; b < resamples; ++b) {
    d::draw_counts(rng, U, counts);
    stats.push_back(d::weighted_ratio(n, den, counts));
  }
  std::tie(out.lo, out.hi) = d::bounds(std::move(stats), level);
  return out;
}

PairedComparison paired_bootstrap(const RatioSamples& a, const RatioSamples& b, int64_t resamples,
                                  uint64_t seed, double level) {
  namespace d = statistics_detail;
  d::check_options(resamples, level);
  const size_t U = d::check_shape(a, "paired_bootstrap (A)");
  TORCH_CHECK(d::check_shape(b, "paired_bootstrap (B)") == U && a.num.size() == b.num.size(),
              "paired_bootstrap: A and B must have the same seeds and utterances (", a.num.size(), "x", U,
              " vs ", b.num.size(), "x", b.num.empty() ? 0 : b.num[0].size(), ")");
  PairedComparison out;
  out.difference = ratio_statistic(a) - ratio_statistic(b);
  if (U == 0 || !d::all_finite(a) || !d::all_finite(b)) return out;
  std::vector<double> na, da, nb, db;
  d::per_utterance(a, na, da);
  d::per_utterance(b, nb, db);
  SplitMix64 rng(seed);
  std::vector<int64_t> counts;
  std::vector<double> diffs;
  diffs.reserve(static_cast<size_t>(resamples));
  int64_t le = 0, ge = 0, n = 0;
  for (int64_t r = 0; r < resamples; ++r) {
    d::draw_counts(rng, U, counts);
    const double x = d::weighted_ratio(na, da, counts) - d::weighted_ratio(nb, db, counts);
    diffs.push_back(x);
    if (!std::isfinite(x)) continue;
    ++n;
    le += x <= 0 ? 1 : 0;
    ge += x >= 0 ? 1 : 0;
  }
  std::tie(out.lo, out.hi) = d::bounds(std::move(diffs), level);
  if (n > 0)
    out.p_value = std::min(1.0, 2.0 * static_cast<double>(std::min(le, ge)) / static_cast<double>(n));
  out.significant = std::isfinite(out.lo) && (out.lo > 0 || out.hi < 0);
  return out;
}

SeedSpread seed_spread(const std::vector<double>& v) {
  SeedSpread s;
  s.n = static_cast<int64_t>(v.size());
  if (v.empty()) return s;
  double sum = 0;
  for (double x : v) {
    TORCH_CHECK(std::isfinite(x), "seed_spread: a per-seed value is not finite (", x, ")");
    sum += x;
  }
  s.mean = sum / static_cast<double>(v.size());
  if (v.size() < 2) return s;
  double ss = 0;
  for (double x : v) ss += (x - s.mean) * (x - s.mean);
  s.std = std::sqrt(ss / static_cast<double>(v.size() - 1));
  return s;
}

}  // namespace phonemenet
