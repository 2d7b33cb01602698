// Forced alignment by DTW against flite speech (aeneas-style): features, banded DTW, boundary transfer.
#include "phonemenet/text/align.h"

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/modules/audio_frontend.h"
#include "phonemenet/text/phones.h"
#include "phonemenet/text/speech.h"

namespace phonemenet {

namespace align_detail {

constexpr int kRate = 16000;
constexpr int kHop = 160;               // 10 ms
constexpr double kFrameSeconds = 0.01;  // kHop / kRate
constexpr int kCoefficients = 5;        // c1..c5 beside c0: the coarse spectral envelope, which
                                        // voices share (more coefficients add the speaker; measured)
constexpr float kLevelWeight = 3.0f;    // weight of c0 and its delta after normalisation
constexpr double kMinGap = 0.01;        // smallest phone after transfer (one frame)
constexpr double kMaxLengthRatio = 4.0;

std::string fmt(double v, int digits = 3) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

// DCT-II (orthonormal) basis [n, k]: column k is cos(pi k (i + 0.5) / n) scaled.
torch::Tensor dct_basis(int64_t n, int64_t k) {
  torch::Tensor out = torch::empty({n, k}, torch::kFloat32);
  auto a = out.accessor<float, 2>();
  for (int64_t i = 0; i < n; ++i) {
    for (int64_t c = 0; c < k; ++c) {
      const double scale = c == 0 ? std::sqrt(1.0 / n) : std::sqrt(2.0 / n);
      a[i][c] = static_cast<float>(scale * std::cos(M_PI * c * (i + 0.5) / n));
    }
  }
  return out;
}

// Regression deltas over ±2 frames, edges replicated. x [T, D].
torch::Tensor deltas(const torch::Tensor& x) {
  const int64_t t = x.size(0);
  const torch::Tensor p =
      torch::cat({x.slice(0, 0, 1).expand({2, x.size(1)}), x, x.slice(0, t - 1, t).expand({2, x.size(1)})});
  return (p.slice(0, 3, t + 3) - p.slice(0, 1, t + 1) + 2 * (p.slice(0, 4, t + 4) - p.slice(0, 0, t))) / 10.0;
}

// Frame levels in dBFS (RMS of 25 ms frames every 10 ms, centred like the features).
std::vector<double> frame_levels(const float* x, int64_t n) {
  std::vector<double> out;
  for (int64_t c = 0; c <= n / kHop; ++c) {
    const int64_t lo = std::max<int64_t>(0, c * kHop - 200), hi = std::min<int64_t>(n, c * kHop + 200);
    double s = 0;
    for (int64_t i = lo; i < hi; ++i) s += static_cast<double>(x[i]) * x[i];
    const double rms = hi > lo ? std::sqrt(s / static_cast<double>(hi - lo)) : 0.0;
    out.push_back(20.0 * std::log10(std::max(rms, 1e-10)));
  }
  return out;
}

// The warping path as, per reference frame i, the recording frames it matched: [jmin[i], jmax[i]].
struct Path {
  std::vector<int64_t> jmin, jmax;
  double cost = 0;         // total / (n + m): the mean step distance
  double speech_cost = 0;  // mean distance of the path's cells on recording frames marked speech
};

// Banded symmetric DTW between X [n, d] and Y [m, d] (contiguous float32); `speech` [m] marks the
// recording frames whose cells count in speech_cost.
Path dtw(const torch::Tensor& X, const torch::Tensor& Y, int64_t band, const std::vector<uint8_t>& speech) {
  const int64_t n = X.size(0), m = Y.size(0), d = X.size(1);
  const float* x = X.data_ptr<float>();
  const float* y = Y.data_ptr<float>();
  std::vector<int64_t> lo(static_cast<size_t>(n)), hi(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    const int64_t c = n > 1 ? (i * (m - 1) + (n - 1) / 2) / (n - 1) : 0;
    lo[static_cast<size_t>(i)] = std::max<int64_t>(0, c - band);
    hi[static_cast<size_t>(i)] = std::min<int64_t>(m - 1, c + band);
  }
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> prev, cur;
  std::vector<std::vector<uint8_t>> step(static_cast<size_t>(n));  // 0 diag, 1 from (i-1, j), 2 from (i, j-1)
  for (int64_t i = 0; i < n; ++i) {
    const int64_t l = lo[static_cast<size_t>(i)], h = hi[static_cast<size_t>(i)];
    cur.assign(static_cast<size_t>(h - l + 1), inf);
    auto& st = step[static_cast<size_t>(i)];
    st.assign(static_cast<size_t>(h - l + 1), 0);
    const int64_t pl = i > 0 ? lo[static_cast<size_t>(i - 1)] : 0,
                  ph = i > 0 ? hi[static_cast<size_t>(i - 1)] : -1;
    const float* xi = x + i * d;
    for (int64_t j = l; j <= h; ++j) {
      const float* yj = y + j * d;
      double s = 0;
      for (int64_t k = 0; k < d; ++k) {
        const double e = static_cast<double>(xi[k]) - yj[k];
        s += e * e;
      }
      const double dist = std::sqrt(s);
      double best = inf;
      uint8_t how = 0;
      if (i == 0 && j == 0) best = dist;
      if (i > 0 && j > 0 && j - 1 >= pl && j - 1 <= ph) {
        const double v = prev[static_cast<size_t>(j - 1 - pl)] + 2 * dist;
        if (v < best) best = v, how = 0;
      }
      if (i > 0 && j >= pl && j <= ph) {
        const double v = prev[static_cast<size_t>(j - pl)] + dist;
        if (v < best) best = v, how = 1;
      }
      if (j > l) {
        const double v = cur[static_cast<size_t>(j - 1 - l)] + dist;
        if (v < best) best = v, how = 2;
      }
      cur[static_cast<size_t>(j - l)] = best;
      st[static_cast<size_t>(j - l)] = how;
    }
    prev.swap(cur);
  }
  Path p;
  const double total = prev.empty() ? inf : prev.back();
  if (!std::isfinite(total)) throw DataError("alignment: the warping path left its band (internal error)");
  p.cost = total / static_cast<double>(n + m);
  p.jmin.assign(static_cast<size_t>(n), m);
  p.jmax.assign(static_cast<size_t>(n), -1);
  int64_t i = n - 1, j = m - 1;
  double speech_sum = 0;
  int64_t speech_cells = 0;
  while (true) {
    p.jmin[static_cast<size_t>(i)] = std::min(p.jmin[static_cast<size_t>(i)], j);
    p.jmax[static_cast<size_t>(i)] = std::max(p.jmax[static_cast<size_t>(i)], j);
    if (speech[static_cast<size_t>(j)]) {
      double s = 0;
      for (int64_t k = 0; k < d; ++k) {
        const double e = static_cast<double>(x[i * d + k]) - y[j * d + k];
        s += e * e;
      }
      speech_sum += std::sqrt(s);
      ++speech_cells;
    }
    if (i == 0 && j == 0) break;
    const uint8_t how = step[static_cast<size_t>(i)][static_cast<size_t>(j - lo[static_cast<size_t>(i)])];
    if (how == 0) {
      --i, --j;
    } else if (how == 1) {
      --i;
    } else {
      --j;
    }
  }
  p.speech_cost = speech_cells > 0 ? speech_sum / static_cast<double>(speech_cells) : p.cost;
  return p;
}

// Reference time (s) → recording time (s) along the path: reference frame i spans
// [i − 0.5, i + 0.5) frames and maps linearly onto [jmin − 0.5, jmax + 0.5).
double transfer(const Path& p, double seconds) {
  const auto n = static_cast<int64_t>(p.jmin.size());
  const double u = seconds / kFrameSeconds;
  const int64_t i = std::clamp<int64_t>(static_cast<int64_t>(std::floor(u + 0.5)), 0, n - 1);
  const double frac = std::clamp(u - (static_cast<double>(i) - 0.5), 0.0, 1.0);
  const double a = static_cast<double>(p.jmin[static_cast<size_t>(i)]) - 0.5;
  const double b = static_cast<double>(p.jmax[static_cast<size_t>(i)]) + 0.5;
  return (a + frac * (b - a)) * kFrameSeconds;
}

std::string phone_key(const G2pResult& t) {
  std::string k;
  for (const G2pPhone& p : t.phones) k += strip_stress(p.phone) + " ";
  return k;
}

}  // namespace align_detail

torch::Tensor alignment_features(const torch::Tensor& samples) {
  using namespace align_detail;
  torch::NoGradGuard no_grad;
  torch::Tensor x = samples.reshape({-1}).to(torch::kFloat32).contiguous();
  // White dither (fixed seed) at −70 dBFS RMS, so digital silence has the flat spectrum of a quiet room.
  torch::Generator gen = at::detail::createCPUGenerator(0x5eed);
  x = x + torch::randn({x.size(0)}, gen) * 3.16e-4f;
  const torch::Tensor emphasised = torch::cat({x.slice(0, 0, 1), x.slice(0, 1) - 0.97f * x.slice(0, 0, -1)});
  LogMel mel(AudioFrontendOptions().n_fft(400).hop(kHop).n_mels(40).f_min(60).f_max(7600));
  const torch::Tensor logmel = mel->forward(emphasised.unsqueeze(0))[0];      // [T, 40]
  const torch::Tensor cep = logmel.matmul(dct_basis(40, kCoefficients + 1));  // c0..c5
  torch::Tensor f = torch::cat({cep, deltas(cep)}, 1);
  f = (f - f.mean(0, true)) / (f.std(0, false, true) + 1e-5);
  f.select(1, 0).mul_(kLevelWeight);  // c0 and its delta: speech against silence
  f.select(1, kCoefficients + 1).mul_(kLevelWeight);
  return f.contiguous();
}

ForcedAlignment align_transcript(const torch::Tensor& samples, const std::string& transcript,
                                 const AlignOptions& options, const std::string& name) {
  using namespace align_detail;
  if (options.voices.empty()) throw ConfigError("align: no reference voices");
  if (!(options.band_seconds > 0) || !(options.max_band_seconds >= options.band_seconds)) {
    throw ConfigError("align: band_seconds must be > 0 and <= max_band_seconds");
  }
  if (!(options.max_cost >= 0)) throw ConfigError("align: max_cost must be >= 0 (0 = never refuse)");
  if (!(options.max_disagreement > 0)) throw ConfigError("align: max_disagreement must be > 0 seconds");
  torch::Tensor x = samples.reshape({-1}).to(torch::kFloat32).contiguous();
  const int64_t n_samples = x.size(0);
  const double seconds = static_cast<double>(n_samples) / kRate;
  if (!torch::isfinite(x).all().item<bool>()) throw DataError(name + ": the audio has non-finite samples");
  if (seconds < 0.1)
    throw DataError(name + ": the audio is " + fmt(seconds) + " s long; at least 0.1 s is needed");

  ForcedAlignment out;
  const std::vector<double> levels = frame_levels(x.data_ptr<float>(), n_samples);
  out.peak_dbfs = *std::max_element(levels.begin(), levels.end());
  if (out.peak_dbfs < options.silence_dbfs) {
    throw DataError(name + ": no speech: the loudest 25 ms frame is at " + fmt(out.peak_dbfs, 1) +
                    " dBFS (silence level " + fmt(options.silence_dbfs, 1) + " dBFS)");
  }
  const double floor = std::max(options.silence_dbfs, out.peak_dbfs - 35.0);
  out.speech_seconds =
      static_cast<double>(std::count_if(levels.begin(), levels.end(), [&](double l) { return l > floor; })) *
      kFrameSeconds;

  const torch::Tensor rec = alignment_features(x);
  std::vector<uint8_t> speech(static_cast<size_t>(rec.size(0)), 0);
  for (size_t j = 0; j < speech.size() && j < levels.size(); ++j) speech[j] = levels[j] > floor ? 1 : 0;
  std::vector<G2pResult> timings;
  std::vector<std::vector<double>> ends;  // per used voice: transferred end of every phone
  for (const std::string& voice : options.voices) {
    SpokenText spoken = speak_text(transcript, voice);
    if (!timings.empty() && phone_key(spoken.timing) != phone_key(timings.front()))
      continue;  // differing postlex
    const double ratio = seconds / spoken.timing.total_seconds;
    if (ratio > kMaxLengthRatio || ratio < 1.0 / kMaxLengthRatio) {
      throw DataError(name + ": the audio is " + fmt(seconds, 2) + " s, the transcript spoken is " +
                      fmt(spoken.timing.total_seconds, 2) + " s: more than " + fmt(kMaxLengthRatio, 0) +
                      "x apart, so the transcript does not belong to this audio");
    }
    const torch::Tensor ref = alignment_features(spoken.audio.samples);
    const int64_t n = ref.size(0), m = rec.size(0);
    const double band_s = std::clamp(std::max(0.25 * static_cast<double>(std::max(n, m)) * kFrameSeconds,
                                              static_cast<double>(std::abs(m - n)) * kFrameSeconds + 0.5),
                                     options.band_seconds, options.max_band_seconds);
    const int64_t band = static_cast<int64_t>(std::ceil(band_s / kFrameSeconds));
    const Path path = dtw(ref, rec, band, speech);
    // The same voice played backwards has the same sounds in the wrong order: the ratio of the two
    // path costs says how much better the transcript's order explains the recording (1 = not at all).
    const Path null_path = dtw(alignment_features(spoken.audio.samples.flip({-1})), rec, band, speech);
    const double cost = path.speech_cost / std::max(null_path.speech_cost, 1e-9);
    std::vector<double> e;
    for (const G2pPhone& p : spoken.timing.phones)
      e.push_back(std::clamp(transfer(path, p.end), 0.0, seconds));
    out.voices.push_back(voice);
    out.voice_costs.push_back(cost);
    ends.push_back(std::move(e));
    timings.push_back(std::move(spoken.timing));
  }
  for (double c : out.voice_costs) out.cost += c / static_cast<double>(out.voice_costs.size());
  if (ends.size() > 1) {  // how far apart the voices put each boundary: the median range
    std::vector<double> range;
    for (size_t p = 0; p + 1 < ends[0].size(); ++p) {
      double lo = ends[0][p], hi = ends[0][p];
      for (const auto& e : ends) lo = std::min(lo, e[p]), hi = std::max(hi, e[p]);
      range.push_back(hi - lo);
    }
    if (!range.empty()) {
      std::nth_element(range.begin(), range.begin() + static_cast<std::ptrdiff_t>(range.size() / 2),
                       range.end());
      out.disagreement = range[range.size() / 2];
    }
  }
  if (options.max_cost > 0 && (out.cost > options.max_cost || out.disagreement > options.max_disagreement)) {
    const bool by_cost = out.cost > options.max_cost;
    throw DataError(name + ": the transcript does not match the audio: " +
                    (by_cost ? "alignment cost " + fmt(out.cost) + " > " + fmt(options.max_cost)
                             : "the reference voices put its boundaries " + fmt(1000 * out.disagreement, 0) +
                                   " ms apart (median; more than " + fmt(1000 * options.max_disagreement, 0) +
                                   " ms), alignment cost " + fmt(out.cost)) +
                    " (the cost is the path cost over that of the voices played backwards: about 0.82 for "
                    "matching speech, 1 for none; --max-cost / data.align_max_cost, 0 = never refuse; see "
                    "docs/alignment.md)");
  }

  // Median boundary over the voices, then strictly increasing by at least one frame where room allows.
  G2pResult t = timings.front();
  const size_t k = t.phones.size();
  std::vector<double> b(k);
  for (size_t p = 0; p < k; ++p) {
    std::vector<double> v;
    for (const auto& e : ends) v.push_back(e[p]);
    std::sort(v.begin(), v.end());
    b[p] = v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
  }
  b[k - 1] = seconds;
  for (size_t p = 0; p + 1 < k; ++p) b[p] = std::max(b[p], (p ? b[p - 1] : 0.0) + kMinGap);
  for (size_t p = k - 1; p-- > 0;) b[p] = std::min(b[p], b[p + 1] - kMinGap);
  double start = 0;
  std::vector<double> durations;
  for (size_t p = 0; p < k; ++p) {
    t.phones[p].start = start;
    t.phones[p].end = std::max(start, b[p]);
    start = t.phones[p].end;
    durations.push_back(t.phones[p].end - t.phones[p].start);
  }
  for (G2pWord& w : t.words) {
    if (w.num_phones <= 0) continue;
    w.start = t.phones[static_cast<size_t>(w.first_phone)].start;
    w.end = t.phones[static_cast<size_t>(w.first_phone + w.num_phones - 1)].end;
  }
  t.total_seconds = seconds;
  t.frames = durations_to_frames(durations, t.fps);
  out.timing = std::move(t);
  return out;
}

WarpedSpeech time_warp(const torch::Tensor& samples, const G2pResult& timing, double max_speed,
                       uint64_t seed) {
  using namespace align_detail;
  if (!(max_speed > 1)) throw ConfigError("time_warp: max_speed must be > 1");
  const torch::Tensor x = samples.reshape({-1}).to(torch::kFloat32).contiguous();
  const float* src = x.data_ptr<float>();
  const int64_t n = x.size(0);
  SplitMix64 rng(seed);
  double freq[3], phase[3];
  for (int k = 0; k < 3; ++k) {
    freq[k] = 0.2 + rng.uniform() * 1.0;
    phase[k] = rng.uniform() * 2 * M_PI;
  }
  const double amplitude = std::log(max_speed) / 3.0;
  // tau[i]: source position (samples) read at output sample i.
  std::vector<double> tau;
  double pos = 0;
  while (pos < static_cast<double>(n - 1)) {
    tau.push_back(pos);
    const double t = static_cast<double>(tau.size()) / kRate;
    double log_speed = 0;
    for (int k = 0; k < 3; ++k) log_speed += std::sin(2 * M_PI * freq[k] * t + phase[k]);
    pos += std::exp(amplitude * log_speed);
  }
  tau.push_back(static_cast<double>(n - 1));
  WarpedSpeech out;
  out.samples = torch::empty({1, static_cast<int64_t>(tau.size())}, torch::kFloat32);
  float* dst = out.samples.data_ptr<float>();
  for (size_t i = 0; i < tau.size(); ++i) {
    const auto a = static_cast<int64_t>(std::floor(tau[i]));
    const int64_t b = std::min(a + 1, n - 1);
    const double f = tau[i] - static_cast<double>(a);
    dst[i] = static_cast<float>((1 - f) * src[a] + f * src[b]);
  }
  // Source seconds → output seconds: the first output sample that reads at or past it.
  auto map = [&](double s) {
    const double p = s * kRate;
    const auto it = std::lower_bound(tau.begin(), tau.end(), p);
    return static_cast<double>(it - tau.begin()) / kRate;
  };
  out.timing = timing;
  std::vector<double> durations;
  for (G2pPhone& p : out.timing.phones) {
    p.start = map(p.start);
    p.end = map(p.end);
  }
  out.timing.phones.back().end = static_cast<double>(tau.size()) / kRate;
  for (size_t i = 0; i < out.timing.phones.size(); ++i) {
    if (i > 0) out.timing.phones[i].start = out.timing.phones[i - 1].end;
    durations.push_back(out.timing.phones[i].end - out.timing.phones[i].start);
  }
  for (G2pWord& w : out.timing.words) {
    if (w.num_phones <= 0) continue;
    w.start = out.timing.phones[static_cast<size_t>(w.first_phone)].start;
    w.end = out.timing.phones[static_cast<size_t>(w.first_phone + w.num_phones - 1)].end;
  }
  out.timing.total_seconds = out.timing.phones.back().end;
  out.timing.frames = durations_to_frames(durations, out.timing.fps);
  return out;
}

}  // namespace phonemenet
