#include "evaluation/lipsync.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "phonemenet/text/phones.h"

namespace phonemenet {

namespace lipsync_detail {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// Mean position [T, 3] (float64) of a vertex set, positions = tpl + deltas.
torch::Tensor mean_position(const torch::Tensor& deltas, const torch::Tensor& tpl,
                            const std::vector<int64_t>& set, const char* what) {
  TORCH_CHECK(deltas.dim() == 2 && deltas.size(1) % 3 == 0, "lip-sync curves: deltas must be [T, V*3], got ",
              deltas.sizes());
  const int64_t V = deltas.size(1) / 3;
  TORCH_CHECK(tpl.dim() == 2 && tpl.size(0) == V && tpl.size(1) == 3, "lip-sync curves: template must be [",
              V, ", 3], got ", tpl.sizes());
  TORCH_CHECK(!set.empty(), "lip-sync curves: the ", what, " vertex set is empty");
  for (int64_t v : set)
    TORCH_CHECK(v >= 0 && v < V, "lip-sync curves: ", what, " vertex ", v, " is not in [0, ", V, ")");
  const torch::Tensor idx = torch::tensor(set, torch::kInt64);
  const int64_t T = deltas.size(0);
  const torch::Tensor d = deltas.reshape({T, V, 3}).index_select(1, idx).to(torch::kFloat64);
  const torch::Tensor t = tpl.index_select(0, idx).to(torch::kFloat64).unsqueeze(0);
  return (d + t).mean(1);  // [T, 3]
}

std::vector<double> to_vector(const torch::Tensor& x) {
  const torch::Tensor c = x.to(torch::kFloat64).contiguous();
  return std::vector<double>(c.data_ptr<double>(), c.data_ptr<double>() + c.numel());
}

}  // namespace lipsync_detail

std::vector<double> lip_gap_curve(const torch::Tensor& deltas, const torch::Tensor& tpl,
                                  const LipSyncRegions& regions) {
  using namespace lipsync_detail;
  TORCH_CHECK(regions.axis >= 0 && regions.axis < 3, "lip-sync: vertical axis ", regions.axis,
              " is not 0, 1 or 2");
  const torch::Tensor up = mean_position(deltas, tpl, regions.upper, "upper inner-lip");
  const torch::Tensor lo = mean_position(deltas, tpl, regions.lower, "lower inner-lip");
  return to_vector((up - lo).select(1, regions.axis) * regions.up);
}

std::vector<double> mouth_width_curve(const torch::Tensor& deltas, const torch::Tensor& tpl,
                                      const LipSyncRegions& regions) {
  using namespace lipsync_detail;
  const torch::Tensor l = mean_position(deltas, tpl, regions.corner_left, "left mouth-corner");
  const torch::Tensor r = mean_position(deltas, tpl, regions.corner_right, "right mouth-corner");
  return to_vector((l - r).pow(2).sum(1).sqrt());
}

bool is_bilabial(const std::string& phone) {
  const std::string p = strip_stress(phone);
  return p == "P" || p == "B" || p == "M";
}
bool is_rounded(const std::string& phone) {
  const std::string p = strip_stress(phone);
  return p == "UW" || p == "OW" || p == "W";
}
bool is_open_vowel(const std::string& phone) {
  const std::string p = strip_stress(phone);
  return p == "AA" || p == "AE" || p == "AH" || p == "AO" || p == "AW" || p == "AY";
}

std::vector<FrameSpan> phone_spans(const std::vector<std::string>& phones,
                                   const std::vector<int64_t>& durations, bool (*keep)(const std::string&)) {
  TORCH_CHECK(phones.size() == durations.size(), "phone_spans: ", phones.size(), " phones but ",
              durations.size(), " durations");
  std::vector<FrameSpan> out;
  int64_t t = 0;
  for (size_t i = 0; i < phones.size(); ++i) {
    TORCH_CHECK(durations[i] >= 0, "phone_spans: phone ", i, " (", phones[i], ") has duration ",
                durations[i]);
    if (durations[i] > 0 && keep(phones[i])) out.push_back({phones[i], t, t + durations[i]});
    t += durations[i];
  }
  return out;
}

double pearson(const std::vector<double>& a, const std::vector<double>& b) {
  const size_t n = std::min(a.size(), b.size());
  double sa = 0, sb = 0;
  size_t m = 0;
  for (size_t i = 0; i < n; ++i)
    if (std::isfinite(a[i]) && std::isfinite(b[i])) {
      sa += a[i];
      sb += b[i];
      ++m;
    }
  if (m < 3) return lipsync_detail::kNaN;
  const double ma = sa / static_cast<double>(m), mb = sb / static_cast<double>(m);
  double saa = 0, sbb = 0, sab = 0;
  for (size_t i = 0; i < n; ++i)
    if (std::isfinite(a[i]) && std::isfinite(b[i])) {
      const double x = a[i] - ma, y = b[i] - mb;
      saa += x * x;
      sbb += y * y;
      sab += x * y;
    }
  // Constant within rounding: a curve whose spread is ~1e-12 of its level carries no timing.
  const double tiny = 1e-24 * static_cast<double>(m) * (1 + ma * ma + mb * mb);
  if (saa <= tiny || sbb <= tiny) return lipsync_detail::kNaN;
  return sab / std::sqrt(saa * sbb);
}

double best_lag(const std::vector<double>& a, const std::vector<double>& b, int64_t max_lag) {
  const auto T = static_cast<int64_t>(std::min(a.size(), b.size()));
  const int64_t L = std::max<int64_t>(0, std::min(max_lag, T / 3));
  double best = -2;
  double lag = lipsync_detail::kNaN;
  // Order 0, +1, −1, +2, −2, ...: a strict improvement is needed, so ties keep the smaller |l|.
  for (int64_t k = 0; k <= 2 * L; ++k) {
    const int64_t l = (k % 2 == 1) ? (k + 1) / 2 : -(k / 2);
    // a[t] against b[t + l], t and t + l both in [0, T).
    const int64_t t0 = std::max<int64_t>(0, -l), t1 = std::min(T, T - l);
    if (t1 - t0 < 3) continue;
    const std::vector<double> x(a.begin() + t0, a.begin() + t1);
    const std::vector<double> y(b.begin() + t0 + l, b.begin() + t1 + l);
    const double r = pearson(x, y);
    if (std::isfinite(r) && r > best + 1e-12) {
      best = r;
      lag = static_cast<double>(l);
    }
  }
  return lag;
}

SequenceLipSync sequence_lipsync(const std::string& id, const std::vector<double>& gap_gt,
                                 const std::vector<double>& gap, const std::vector<double>& width_gt,
                                 const std::vector<double>& width, double neutral_gap, double neutral_width,
                                 const std::vector<FrameSpan>& bilabials,
                                 const std::vector<FrameSpan>& rounded,
                                 const std::vector<FrameSpan>& open_vowels, const LipSyncOptions& options) {
  SequenceLipSync s;
  s.id = id;
  s.neutral_gap = neutral_gap;
  const auto T = static_cast<int64_t>(std::min({gap_gt.size(), gap.size(), width_gt.size(), width.size()}));
  auto measured = [&](int64_t t) { return std::isfinite(gap_gt[static_cast<size_t>(t)]); };
  for (const FrameSpan& b : bilabials) {
    const int64_t t0 = std::max<int64_t>(0, b.begin - options.pad), t1 = std::min(T, b.end + options.pad);
    double mg = INFINITY, mp = INFINITY;
    for (int64_t t = t0; t < t1; ++t) {
      if (!measured(t)) continue;
      mg = std::min(mg, gap_gt[static_cast<size_t>(t)]);
      mp = std::min(mp, gap[static_cast<size_t>(t)]);
    }
    if (!std::isfinite(mg)) continue;  // no measured frame in the span
    s.bilabial_phones.push_back(b.phone);
    s.bilabial_frames.push_back(b.begin);
    s.min_gap_gt.push_back(mg);
    s.min_gap.push_back(mp);
  }
  for (const FrameSpan& o : open_vowels)
    for (int64_t t = o.begin; t < std::min(T, o.end); ++t)
      if (measured(t)) s.open_gap_gt.push_back(gap_gt[static_cast<size_t>(t)]);
  for (const FrameSpan& r : rounded)
    for (int64_t t = r.begin; t < std::min(T, r.end); ++t) {
      const auto i = static_cast<size_t>(t);
      if (!measured(t) || !std::isfinite(width_gt[i])) continue;
      ++s.rounding_frames;
      s.width_sum += width[i];
      s.width_gt_sum += width_gt[i];
      s.narrowing_sum += neutral_width - width[i];
      s.narrowing_gt_sum += neutral_width - width_gt[i];
    }
  for (int64_t t = 0; t < T; ++t)
    if (measured(t)) {
      s.gap_floor_gt = std::min(s.gap_floor_gt, gap_gt[static_cast<size_t>(t)]);
      s.gap.push_back(gap[static_cast<size_t>(t)]);
    }
  const std::vector<double> g(gap_gt.begin(), gap_gt.begin() + T), p(gap.begin(), gap.begin() + T);
  s.correlation = pearson(g, p);
  // The lag needs a contiguous curve: unmeasured GT frames are filled by linear interpolation
  // between their measured neighbours (held at the ends) for this search only.
  std::vector<double> gf = g;
  int64_t last = -1;
  for (int64_t t = 0; t < T; ++t) {
    if (!std::isfinite(gf[static_cast<size_t>(t)])) continue;
    for (int64_t u = last + 1; u < t; ++u)
      gf[static_cast<size_t>(u)] =
          last < 0 ? gf[static_cast<size_t>(t)]
                   : gf[static_cast<size_t>(last)] +
                         (gf[static_cast<size_t>(t)] - gf[static_cast<size_t>(last)]) *
                             static_cast<double>(u - last) / static_cast<double>(t - last);
    last = t;
  }
  if (last >= 0)
    for (int64_t u = last + 1; u < T; ++u) gf[static_cast<size_t>(u)] = gf[static_cast<size_t>(last)];
  const double lag = best_lag(gf, p, options.max_lag);
  s.lag_ms = lag * 1000.0 / options.fps;
  return s;
}

double closure_threshold(const std::vector<SequenceLipSync>& gt_sequences, double fraction) {
  std::vector<double> open, closed;
  for (const auto& s : gt_sequences) {
    open.insert(open.end(), s.open_gap_gt.begin(), s.open_gap_gt.end());
    closed.insert(closed.end(), s.min_gap_gt.begin(), s.min_gap_gt.end());
  }
  if (open.empty() || closed.empty()) return lipsync_detail::kNaN;
  const double c = percentile(closed, 0.5);
  return c + fraction * (percentile(open, 0.5) - c);
}

double pass_through_floor(const std::vector<SequenceLipSync>& gt_sequences, double tau) {
  std::vector<double> closed;
  double floor = INFINITY;
  for (const auto& s : gt_sequences) {
    closed.insert(closed.end(), s.min_gap_gt.begin(), s.min_gap_gt.end());
    floor = std::min(floor, s.gap_floor_gt);
  }
  if (!std::isfinite(tau) || closed.empty() || !std::isfinite(floor)) return lipsync_detail::kNaN;
  return floor - (tau - percentile(closed, 0.5));
}

LipSyncMetrics reduce_lipsync(const std::vector<SequenceLipSync>& sequences, double tau, double pass_floor) {
  LipSyncMetrics m;
  m.tau = tau;
  m.pass_floor = pass_floor;
  int64_t below = 0;
  m.sequences = static_cast<int64_t>(sequences.size());
  int64_t closed = 0;
  double abs_err = 0, r_sum = 0, w = 0, wg = 0, n = 0, ng = 0;
  std::vector<double> lags;
  for (const auto& s : sequences) {
    for (size_t b = 0; b < s.min_gap.size(); ++b) {
      ++m.bilabials;
      if (s.min_gap[b] <= tau) ++closed;
      abs_err += std::abs(s.min_gap[b] - s.min_gap_gt[b]);
    }
    if (std::isfinite(s.correlation)) {
      ++m.correlated;
      r_sum += s.correlation;
    }
    if (std::isfinite(s.lag_ms)) lags.push_back(s.lag_ms);
    m.frames += static_cast<int64_t>(s.gap.size());
    for (double g : s.gap) below += g < pass_floor ? 1 : 0;
    m.rounding_frames += s.rounding_frames;
    w += s.width_sum;
    wg += s.width_gt_sum;
    n += s.narrowing_sum;
    ng += s.narrowing_gt_sum;
  }
  if (m.bilabials > 0) {
    if (std::isfinite(tau)) m.closure_rate = static_cast<double>(closed) / static_cast<double>(m.bilabials);
    m.gap_mae = abs_err / static_cast<double>(m.bilabials);
  }
  if (m.correlated > 0) m.correlation = r_sum / static_cast<double>(m.correlated);
  m.lagged = static_cast<int64_t>(lags.size());
  if (!lags.empty()) {
    m.lag_median_ms = percentile(lags, 0.5);
    m.lag_p25_ms = percentile(lags, 0.25);
    m.lag_p75_ms = percentile(lags, 0.75);
    double a = 0;
    for (double l : lags) a += std::abs(l);
    m.lag_mean_abs_ms = a / static_cast<double>(lags.size());
  }
  if (m.rounding_frames > 0 && wg > 0) m.width_ratio = w / wg;
  if (m.rounding_frames > 0 && ng > 0) m.narrowing = n / ng;
  if (m.frames > 0 && std::isfinite(pass_floor))
    m.pass_through = static_cast<double>(below) / static_cast<double>(m.frames);
  return m;
}

}  // namespace phonemenet
