#include "evaluation/metrics.h"

#include <ATen/Parallel.h>
#include <c10/util/Exception.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/rng.h"

namespace phonemenet {

namespace metrics_detail {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// Lip error of one frame from gathered lip coordinates (|L| * 3 doubles each).
double lip_error(const double* g, const double* p, int64_t n, LipError mode) {
  if (mode == LipError::kMaxSquared) {
    double best = 0;
    for (int64_t i = 0; i < n; ++i) {
      const double dx = g[3 * i] - p[3 * i], dy = g[3 * i + 1] - p[3 * i + 1],
                   dz = g[3 * i + 2] - p[3 * i + 2];
      best = std::max(best, dx * dx + dy * dy + dz * dz);
    }
    return best;
  }
  double cg[3] = {0, 0, 0}, cp[3] = {0, 0, 0};
  for (int64_t i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      cg[c] += g[3 * i + c];
      cp[c] += p[3 * i + c];
    }
  for (int c = 0; c < 3; ++c) {
    cg[c] /= static_cast<double>(n);
    cp[c] /= static_cast<double>(n);
  }
  double best = 0;
  for (int64_t i = 0; i < n; ++i) {
    double s = 0;
    for (int c = 0; c < 3; ++c) {
      const double d = (g[3 * i + c] - cg[c]) - (p[3 * i + c] - cp[c]);
      s += d * d;
    }
    best = std::max(best, s);
  }
  return std::sqrt(best);
}

/// Σ over the V vertices of ‖a_v − b_v‖₂ straight from two float rows (x0 y0 z0 x1 ...), in float64:
/// cheaper than to_soa + sum_soa_distance when each row is used once.
double sum_row_distance(const float* a, const float* b, int64_t v) {
  double total = 0;
  for (int64_t i = 0; i < v; ++i) {
    const double dx = static_cast<double>(a[3 * i]) - b[3 * i];
    const double dy = static_cast<double>(a[3 * i + 1]) - b[3 * i + 1];
    const double dz = static_cast<double>(a[3 * i + 2]) - b[3 * i + 2];
    total += std::sqrt(dx * dx + dy * dy + dz * dz);
  }
  return total;
}

/// Structure-of-arrays copy of one frame row (x0 y0 z0 x1 ...) as float64: x[V], y[V], z[V].
void to_soa(const float* row, int64_t v, double* out) {
  double* x = out;
  double* y = out + v;
  double* z = out + 2 * v;
  for (int64_t i = 0; i < v; ++i) {
    x[i] = row[3 * i];
    y[i] = row[3 * i + 1];
    z[i] = row[3 * i + 2];
  }
}

/// Σ over the V vertices of ‖a_v − b_v‖₂, a and b in the to_soa layout. SSE2 (baseline on x86-64)
/// takes two square roots per instruction; the scalar loop is the portable fallback.
double sum_soa_distance(const double* a, const double* b, int64_t v) {
  const double *ax = a, *ay = a + v, *az = a + 2 * v, *bx = b, *by = b + v, *bz = b + 2 * v;
  double total = 0;
  int64_t i = 0;
#if defined(__SSE2__)
  __m128d acc0 = _mm_setzero_pd(), acc1 = _mm_setzero_pd();
  for (; i + 4 <= v; i += 4) {
    const __m128d dx0 = _mm_sub_pd(_mm_loadu_pd(ax + i), _mm_loadu_pd(bx + i));
    const __m128d dy0 = _mm_sub_pd(_mm_loadu_pd(ay + i), _mm_loadu_pd(by + i));
    const __m128d dz0 = _mm_sub_pd(_mm_loadu_pd(az + i), _mm_loadu_pd(bz + i));
    const __m128d dx1 = _mm_sub_pd(_mm_loadu_pd(ax + i + 2), _mm_loadu_pd(bx + i + 2));
    const __m128d dy1 = _mm_sub_pd(_mm_loadu_pd(ay + i + 2), _mm_loadu_pd(by + i + 2));
    const __m128d dz1 = _mm_sub_pd(_mm_loadu_pd(az + i + 2), _mm_loadu_pd(bz + i + 2));
    const __m128d s0 =
        _mm_add_pd(_mm_add_pd(_mm_mul_pd(dx0, dx0), _mm_mul_pd(dy0, dy0)), _mm_mul_pd(dz0, dz0));
    const __m128d s1 =
        _mm_add_pd(_mm_add_pd(_mm_mul_pd(dx1, dx1), _mm_mul_pd(dy1, dy1)), _mm_mul_pd(dz1, dz1));
    acc0 = _mm_add_pd(acc0, _mm_sqrt_pd(s0));
    acc1 = _mm_add_pd(acc1, _mm_sqrt_pd(s1));
  }
  double lanes[2];
  _mm_storeu_pd(lanes, _mm_add_pd(acc0, acc1));
  total = lanes[0] + lanes[1];
#endif
  for (; i < v; ++i) {
    const double dx = ax[i] - bx[i], dy = ay[i] - by[i], dz = az[i] - bz[i];
    total += std::sqrt(dx * dx + dy * dy + dz * dz);
  }
  return total;
}

/// Mean over `upper` vertices of the population std over T frames of ‖m_tv‖² (m rows of V*3,
/// row stride `stride` floats).
double upper_dynamics(const float* m, int64_t t_len, int64_t stride, const std::vector<int64_t>& upper) {
  std::vector<double> sigma(upper.size());
  at::parallel_for(0, static_cast<int64_t>(upper.size()), 64, [&](int64_t b, int64_t e) {
    std::vector<double> q(static_cast<size_t>(t_len));
    for (int64_t u = b; u < e; ++u) {
      const int64_t v = upper[static_cast<size_t>(u)];
      double mean = 0;
      for (int64_t t = 0; t < t_len; ++t) {
        const float* r = m + t * stride + 3 * v;
        const double x = r[0], y = r[1], z = r[2];
        q[static_cast<size_t>(t)] = x * x + y * y + z * z;
        mean += q[static_cast<size_t>(t)];
      }
      mean /= static_cast<double>(t_len);
      double var = 0;
      for (int64_t t = 0; t < t_len; ++t) {
        const double d = q[static_cast<size_t>(t)] - mean;
        var += d * d;
      }
      sigma[static_cast<size_t>(u)] = std::sqrt(var / static_cast<double>(t_len));
    }
  });
  double total = 0;
  for (double s : sigma) total += s;
  return total / static_cast<double>(upper.size());
}

}  // namespace metrics_detail

std::string lip_error_name(LipError e) {
  return e == LipError::kMeshTalk ? "meshtalk" : "max_squared";
}

LipError parse_lip_error(const std::string& name) {
  if (name == "max_squared") return LipError::kMaxSquared;
  if (name == "meshtalk") return LipError::kMeshTalk;
  throw ConfigError("unknown lip error " + quote(name) + " (expected max_squared or meshtalk)");
}

std::string averaging_name(Averaging a) {
  return a == Averaging::kPerSequence ? "sequences" : "frames";
}

Averaging parse_averaging(const std::string& name) {
  if (name == "frames") return Averaging::kPooledFrames;
  if (name == "sequences") return Averaging::kPerSequence;
  throw ConfigError("unknown averaging " + quote(name) + " (expected frames or sequences)");
}

std::vector<int64_t> diversity_order(const std::string& id, int64_t k, uint64_t seed) {
  std::vector<int64_t> order(static_cast<size_t>(k));
  std::iota(order.begin(), order.end(), 0);
  SplitMix64 rng(derive_seed(seed, {fnv1a_64(id)}));
  for (int64_t i = k - 1; i > 0; --i) {
    const auto j = static_cast<int64_t>(rng.below(static_cast<uint64_t>(i + 1)));
    std::swap(order[static_cast<size_t>(i)], order[static_cast<size_t>(j)]);
  }
  return order;
}

void check_diversity_samples(int64_t k, const MetricOptions& options, const std::string& what) {
  if (k > 1 && k != 2 * options.diversity_pairs)
    throw ConfigError(what + ": " + std::to_string(k) + " samples do not split into " +
                      std::to_string(options.diversity_pairs) + "/" +
                      std::to_string(options.diversity_pairs) + " pairs for the paired Diversity (need K = " +
                      std::to_string(2 * options.diversity_pairs) + " or K = 1)");
}

SequenceMetrics sequence_metrics(const std::string& id, const torch::Tensor& gt_in,
                                 const torch::Tensor& preds_in, const MetricRegions& regions,
                                 const MetricOptions& options) {
  using metrics_detail::kNaN;
  TORCH_CHECK(gt_in.dim() == 2, id, ": ground truth must be [T, V*3], got ", gt_in.sizes());
  torch::Tensor preds = preds_in.dim() == 2 ? preds_in.unsqueeze(0) : preds_in;
  TORCH_CHECK(preds.dim() == 3, id, ": predictions must be [K, T, V*3], got ", preds_in.sizes());
  const int64_t V = regions.num_vertices, D = 3 * V;
  TORCH_CHECK(gt_in.size(1) == D && preds.size(2) == D, id, ": expected ", D, " values per frame (", V,
              " vertices), ground truth ", gt_in.sizes(), ", predictions ", preds.sizes());
  TORCH_CHECK(!regions.lips.empty() && !regions.upper_face.empty(), id,
              ": empty lip or upper-face vertex set");
  for (const auto* set : {&regions.lips, &regions.upper_face})
    for (int64_t v : *set)
      TORCH_CHECK(v >= 0 && v < V, id, ": region vertex ", v, " out of range [0, ", V, ")");
  const int64_t K = preds.size(0);
  const int64_t T = std::min(gt_in.size(0), preds.size(1));
  TORCH_CHECK(T > 0 && K > 0, id, ": no frames to compare (ground truth ", gt_in.sizes(), ", predictions ",
              preds.sizes(), ")");
  const torch::Tensor gt = gt_in.narrow(0, 0, T).to(torch::kFloat).contiguous();
  preds = preds.narrow(1, 0, T).to(torch::kFloat).contiguous();
  const float* g = gt.data_ptr<float>();
  const float* p = preds.data_ptr<float>();
  const int64_t sample_stride = T * D;

  SequenceMetrics s;
  s.id = id;
  s.frames = T;
  s.samples = K;
  const bool paired = K > 1 && K == 2 * options.diversity_pairs;
  if (paired) s.diversity_order = diversity_order(id, K, options.seed);
  std::vector<std::pair<int64_t, int64_t>> pairs, all_pairs;
  if (paired)
    for (int64_t i = 0; i < options.diversity_pairs; ++i)
      pairs.emplace_back(s.diversity_order[static_cast<size_t>(i)],
                         s.diversity_order[static_cast<size_t>(i + options.diversity_pairs)]);
  if (K > 1 && options.diversity_all_pairs)
    for (int64_t i = 0; i < K; ++i)
      for (int64_t j = i + 1; j < K; ++j) all_pairs.emplace_back(i, j);

  // Per-frame quantities, written by frame (deterministic whatever the thread count).
  const auto L = static_cast<int64_t>(regions.lips.size());
  std::vector<double> mve(static_cast<size_t>(T)), mee(static_cast<size_t>(T)), div(static_cast<size_t>(T)),
      div_all(static_cast<size_t>(T));
  std::vector<double> lve(static_cast<size_t>(K * T));  // [K, T]
  at::parallel_for(0, T, 1, [&](int64_t b, int64_t e) {
    std::vector<double> gl(static_cast<size_t>(3 * L)), pl(static_cast<size_t>(3 * L)),
        ml(static_cast<size_t>(3 * L));
    // For the all-pairs Diversity (each sample reused K − 1 times) frame t of every sample as
    // float64 x/y/z arrays; otherwise the distances read the float rows directly.
    const bool soa_needed = !all_pairs.empty();
    std::vector<double> soa(soa_needed ? static_cast<size_t>(K * D) : 0);
    auto soa_of = [&](int64_t k) { return soa.data() + k * D; };
    auto row_of = [&](int64_t k, int64_t t) { return p + k * sample_stride + t * D; };
    for (int64_t t = b; t < e; ++t) {
      if (soa_needed)
        for (int64_t k = 0; k < K; ++k) metrics_detail::to_soa(row_of(k, t), V, soa_of(k));
      const float* gt_row = g + t * D;
      for (int64_t i = 0; i < L; ++i)
        for (int c = 0; c < 3; ++c)
          gl[static_cast<size_t>(3 * i + c)] = gt_row[3 * regions.lips[static_cast<size_t>(i)] + c];
      std::fill(ml.begin(), ml.end(), 0.0);
      for (int64_t k = 0; k < K; ++k) {
        const float* row = p + k * sample_stride + t * D;
        for (int64_t i = 0; i < L; ++i)
          for (int c = 0; c < 3; ++c) {
            const double x = row[3 * regions.lips[static_cast<size_t>(i)] + c];
            pl[static_cast<size_t>(3 * i + c)] = x;
            ml[static_cast<size_t>(3 * i + c)] += x;
          }
        lve[static_cast<size_t>(k * T + t)] =
            metrics_detail::lip_error(gl.data(), pl.data(), L, options.lip_error);
      }
      for (double& x : ml) x /= static_cast<double>(K);
      mee[static_cast<size_t>(t)] = metrics_detail::lip_error(gl.data(), ml.data(), L, options.lip_error);
      mve[static_cast<size_t>(t)] =
          metrics_detail::sum_row_distance(gt_row, row_of(0, t), V) / static_cast<double>(V);
      double dsum = 0;
      for (const auto& [a, c] : pairs)
        dsum += soa_needed ? metrics_detail::sum_soa_distance(soa_of(a), soa_of(c), V)
                           : metrics_detail::sum_row_distance(row_of(a, t), row_of(c, t), V);
      div[static_cast<size_t>(t)] = dsum;
      double asum = 0;
      for (const auto& [a, c] : all_pairs) asum += metrics_detail::sum_soa_distance(soa_of(a), soa_of(c), V);
      div_all[static_cast<size_t>(t)] = asum;
    }
  });

  // Serial reductions in frame order.
  std::vector<double> lve_total(static_cast<size_t>(K), 0.0);
  for (int64_t k = 0; k < K; ++k)
    for (int64_t t = 0; t < T; ++t) lve_total[static_cast<size_t>(k)] += lve[static_cast<size_t>(k * T + t)];
  for (int64_t k = 1; k < K; ++k)
    if (lve_total[static_cast<size_t>(k)] < lve_total[static_cast<size_t>(s.best_sample)]) s.best_sample = k;
  s.lve_per_frame.assign(lve.begin(), lve.begin() + T);
  for (int64_t t = 0; t < T; ++t) {
    s.mve_sum += mve[static_cast<size_t>(t)];
    s.mee_sum += mee[static_cast<size_t>(t)];
  }
  s.lve_sum = lve_total[0];
  s.ce_sum = lve_total[static_cast<size_t>(s.best_sample)];
  const double per_pair = static_cast<double>(T) * static_cast<double>(V);
  s.div = kNaN;
  if (paired) {
    double d = 0;
    for (double x : div) d += x;
    s.div = d / (per_pair * static_cast<double>(pairs.size()));
  }
  s.div_all = kNaN;
  if (!all_pairs.empty()) {
    double d = 0;
    for (double x : div_all) d += x;
    s.div_all = d / (per_pair * static_cast<double>(all_pairs.size()));
  }
  s.fdd = metrics_detail::upper_dynamics(g, T, D, regions.upper_face) -
          metrics_detail::upper_dynamics(p, T, D, regions.upper_face);
  return s;
}

double condition_diversity(const torch::Tensor& predictions, int64_t num_vertices) {
  TORCH_CHECK(predictions.dim() == 3 && predictions.size(0) >= 2 && predictions.size(2) == 3 * num_vertices,
              "condition_diversity: expected [n >= 2, T, ", 3 * num_vertices, "], got ", predictions.sizes());
  const torch::Tensor p = predictions.to(torch::kFloat).contiguous();
  const int64_t n = p.size(0), T = p.size(1), V = num_vertices, D = 3 * V;
  TORCH_CHECK(T > 0, "condition_diversity: no frames");
  const float* data = p.data_ptr<float>();
  std::vector<double> per_frame(static_cast<size_t>(T));
  at::parallel_for(0, T, 1, [&](int64_t b, int64_t e) {
    std::vector<double> soa(static_cast<size_t>(n * D));
    for (int64_t t = b; t < e; ++t) {
      for (int64_t k = 0; k < n; ++k) metrics_detail::to_soa(data + k * T * D + t * D, V, soa.data() + k * D);
      double sum = 0;
      for (int64_t i = 0; i < n; ++i)
        for (int64_t j = i + 1; j < n; ++j)
          sum += metrics_detail::sum_soa_distance(soa.data() + i * D, soa.data() + j * D, V);
      per_frame[static_cast<size_t>(t)] = sum;
    }
  });
  double total = 0;
  for (double x : per_frame) total += x;
  return total / (static_cast<double>(n * (n - 1) / 2) * static_cast<double>(T) * static_cast<double>(V));
}

void MetricAccumulator::add(const SequenceMetrics& s) {
  const double norm = averaging_ == Averaging::kPerSequence ? static_cast<double>(s.frames) : 1.0;
  ++n_;
  frames_ += s.frames;
  samples_ = std::max(samples_, s.samples);
  mve_ += s.mve_sum / norm;
  lve_ += s.lve_sum / norm;
  mee_ += s.mee_sum / norm;
  ce_ += s.ce_sum / norm;
  fdd_ += s.fdd;
  fdd_abs_ += std::abs(s.fdd);
  if (!std::isnan(s.div)) {
    div_ += s.div;
    ++div_n_;
  }
  if (!std::isnan(s.div_all)) {
    div_all_ += s.div_all;
    ++div_all_n_;
  }
}

MethodMetrics MetricAccumulator::result() const {
  using metrics_detail::kNaN;
  MethodMetrics m;
  m.sequences = n_;
  m.frames = frames_;
  m.samples = samples_;
  if (n_ == 0) {
    m.MVE = m.LVE = m.FDD = m.FDD_abs = m.MEE = m.CE = m.Div = m.DivAll = kNaN;
    return m;
  }
  const double denom =
      averaging_ == Averaging::kPerSequence ? static_cast<double>(n_) : static_cast<double>(frames_);
  m.MVE = mve_ / denom;
  m.LVE = lve_ / denom;
  m.MEE = samples_ > 1 ? mee_ / denom : kNaN;
  m.CE = samples_ > 1 ? ce_ / denom : kNaN;
  m.FDD = fdd_ / static_cast<double>(n_);
  m.FDD_abs = fdd_abs_ / static_cast<double>(n_);
  m.Div = samples_ > 1 && div_n_ > 0 ? div_ / static_cast<double>(div_n_) : kNaN;
  m.DivAll = samples_ > 1 && div_all_n_ > 0 ? div_all_ / static_cast<double>(div_all_n_) : kNaN;
  return m;
}

double code_accuracy(const torch::Tensor& predicted, const torch::Tensor& truth) {
  TORCH_CHECK(predicted.dim() >= 1 && truth.dim() >= 1 && predicted.size(-1) == truth.size(-1),
              "code_accuracy: predicted ", predicted.sizes(), " vs truth ", truth.sizes());
  if (predicted.numel() == 0) return std::numeric_limits<double>::quiet_NaN();
  return predicted.eq(truth.to(predicted.device())).to(torch::kFloat64).mean().item<double>();
}

}  // namespace phonemenet
