// Flite speech with forced phone timing.
#include "phonemenet/text/speech.h"

#include <torch/types.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>
#include <vector>

#include "phonemenet/core/errors.h"
#include "phonemenet/text/flite_internal.h"
#include "phonemenet/text/phones.h"

namespace phonemenet {

namespace speech_detail {

constexpr int kOutputRate = 16000;
// Pause added before and after the utterance inside flite (cut off again): the diphone voice
// needs a pause at both edges.
constexpr double kEdgePad = 0.05;
// Smallest segment flite gets; shorter (e.g. zero-length) phones borrow time from the next.
constexpr double kMinSegment = 0.004;

// Band-limited resampling, polyphase: Hann-windowed sinc with 16 zero crossings each side,
// one precomputed kernel per output phase (rate_out / gcd phases).
std::vector<float> resample(const std::vector<float>& x, int rate_in, int rate_out) {
  if (rate_in == rate_out) return x;
  const int64_t g = std::gcd(rate_in, rate_out);
  const int64_t up = rate_out / g, down = rate_in / g;
  if (up > 4096)
    throw DataError("synthesize_speech: cannot resample " + std::to_string(rate_in) + " Hz to " +
                    std::to_string(rate_out) + " Hz");
  const double cutoff = std::min(1.0, static_cast<double>(up) / down);  // of the input Nyquist
  const int half = 16;
  const auto reach = static_cast<int64_t>(std::ceil(half / cutoff));
  const int64_t taps = 2 * reach + 1;
  std::vector<float> kernels(static_cast<size_t>(up * taps));
  for (int64_t phase = 0; phase < up; ++phase) {
    const double frac = static_cast<double>(phase) / up;  // output time - base input index
    for (int64_t j = 0; j < taps; ++j) {
      const double d = (frac - (j - reach)) * cutoff;
      const double sinc = d == 0 ? 1.0 : std::sin(M_PI * d) / (M_PI * d);
      const double win = std::abs(d) >= half ? 0.0 : 0.5 + 0.5 * std::cos(M_PI * d / half);
      kernels[static_cast<size_t>(phase * taps + j)] = static_cast<float>(sinc * win * cutoff);
    }
  }
  const auto n_in = static_cast<int64_t>(x.size());
  const int64_t n_out = n_in * up / down;
  std::vector<float> y(static_cast<size_t>(n_out));
  for (int64_t n = 0; n < n_out; ++n) {
    const int64_t base = n * down / up, phase = n * down % up;
    const float* k = kernels.data() + phase * taps;
    double acc = 0;
    for (int64_t j = std::max<int64_t>(0, reach - base); j < taps && base + j - reach < n_in; ++j) {
      acc += static_cast<double>(k[j]) * x[static_cast<size_t>(base + j - reach)];
    }
    y[static_cast<size_t>(n)] = static_cast<float>(acc);
  }
  return y;
}

void check_timing(const G2pResult& timing) {
  if (timing.phones.empty()) throw DataError("synthesize_speech: the timing has no phones");
  double prev = 0;
  for (size_t i = 0; i < timing.phones.size(); ++i) {
    const auto& p = timing.phones[i];
    const std::string at = "synthesize_speech: phone " + std::to_string(i) + " " + quote(p.phone);
    if (!is_arpabet(p.phone) && !is_silence_phone(p.phone)) {
      throw DataError(at + " is not an ARPAbet phone");
    }
    if (!std::isfinite(p.start) || !std::isfinite(p.end) || p.end < p.start) {
      throw DataError(at + ": bad times " + std::to_string(p.start) + ".." + std::to_string(p.end));
    }
    if (std::abs(p.start - prev) > 1e-6) {
      throw DataError(at + " starts at " + std::to_string(p.start) + " s, expected " + std::to_string(prev) +
                      " s (phones must be contiguous from 0)");
    }
    prev = p.end;
  }
}

}  // namespace speech_detail

Audio synthesize_speech(const G2pResult& timing) {
  speech_detail::check_timing(timing);
  // Pieces: runs of phones of one word; every silence is its own pause.
  std::vector<flite_detail::ForcedPiece> pieces;
  std::vector<double> ends;  // forced end time of each flite segment (edge pads included)
  pieces.push_back({"", {}});
  ends.push_back(speech_detail::kEdgePad);
  int current_word = -2;
  for (const auto& p : timing.phones) {
    const bool silent = p.word < 0 || is_silence_phone(p.phone);
    if (silent) {
      pieces.push_back({"", {}});
      current_word = -2;
    } else {
      if (p.word != current_word) {
        std::string name = "word";
        if (p.word < static_cast<int>(timing.words.size())) {
          std::string letters;
          for (char c : timing.words[static_cast<size_t>(p.word)].text) {
            if (std::isalpha(static_cast<unsigned char>(c)) || c == '\'') letters += c;
          }
          if (!letters.empty()) name = letters;
        }
        pieces.push_back({name, {}});
        current_word = p.word;
      }
      pieces.back().phones.push_back(p.phone);
    }
    ends.push_back(speech_detail::kEdgePad + p.end);
  }
  pieces.push_back({"", {}});
  ends.push_back(2 * speech_detail::kEdgePad + timing.total_seconds);

  std::vector<float> samples;
  int rate = 0;
  {
    std::lock_guard<std::mutex> lock(flite_detail::flite_mutex());
    auto u = flite_detail::build_forced_utterance(pieces);
    size_t k = 0;
    double prev = 0;
    for (cst_item* s = relation_head(utt_relation(u.get(), "Segment")); s; s = item_next(s), ++k) {
      if (k >= ends.size()) throw DataError("synthesize_speech: flite made more segments than phones");
      prev = std::max(ends[k], prev + speech_detail::kMinSegment);
      item_set_float(s, "end", static_cast<float>(prev));
    }
    if (k != ends.size()) throw DataError("synthesize_speech: flite made fewer segments than phones");
    static const cst_synth_module kWave[] = {
        {"f0_model_func", nullptr}, {"wave_synth_func", nullptr}, {nullptr, nullptr}};
    if (apply_synth_method(u.get(), kWave) == nullptr) {
      throw DataError("synthesize_speech: flite waveform synthesis failed");
    }
    const cst_wave* w = utt_wave(u.get());
    if (w == nullptr || w->num_channels != 1 || w->sample_rate <= 0) {
      throw DataError("synthesize_speech: flite produced no mono waveform");
    }
    rate = w->sample_rate;
    samples.resize(static_cast<size_t>(w->num_samples));
    for (int i = 0; i < w->num_samples; ++i) samples[static_cast<size_t>(i)] = w->samples[i] / 32768.0f;
  }
  std::vector<float> y = speech_detail::resample(samples, rate, speech_detail::kOutputRate);
  const auto offset = static_cast<size_t>(std::llround(speech_detail::kEdgePad * speech_detail::kOutputRate));
  const auto n = static_cast<int64_t>(std::llround(timing.total_seconds * speech_detail::kOutputRate));
  torch::Tensor out = torch::zeros({1, n}, torch::kFloat32);
  float* dst = out.data_ptr<float>();
  for (int64_t i = 0; i < n; ++i) {
    const size_t src = offset + static_cast<size_t>(i);
    if (src < y.size()) dst[i] = std::clamp(y[src], -1.0f, 1.0f);
  }
  Audio audio;
  audio.samples = out;
  audio.sample_rate = speech_detail::kOutputRate;
  return audio;
}

const std::vector<std::string>& flite_voices() {
  static const std::vector<std::string> kVoices = {"kal", "kal16", "awb", "rms", "slt"};
  return kVoices;
}

SpokenText speak_text(const std::string& text, const std::string& voice, double stretch) {
  if (!(stretch > 0) || !std::isfinite(stretch)) {
    throw ConfigError("speak_text: stretch must be a positive number, got " + std::to_string(stretch));
  }
  const std::string ascii = flite_detail::flite_text(text);
  SpokenText out;
  out.voice = voice;
  std::vector<float> samples;
  int rate = 0;
  {
    std::lock_guard<std::mutex> lock(flite_detail::flite_mutex());
    cst_voice* v = flite_detail::named_voice(voice);
    flite_detail::UttPtr u(new_utterance());
    utt_set_input_text(u.get(), ascii.c_str());
    utt_init(u.get(), v);
    feat_set_float(u->features, "duration_stretch", static_cast<float>(stretch));
    if (utt_synth(u.get()) == nullptr)
      throw DataError("speak_text: flite synthesis failed for " + quote(text));
    const cst_wave* w = utt_wave(u.get());
    if (w == nullptr || w->num_channels != 1 || w->sample_rate <= 0 || w->num_samples <= 0) {
      throw DataError("speak_text: flite produced no mono waveform for " + quote(text));
    }
    rate = w->sample_rate;
    samples.resize(static_cast<size_t>(w->num_samples));
    for (int i = 0; i < w->num_samples; ++i) samples[static_cast<size_t>(i)] = w->samples[i] / 32768.0f;
    std::vector<double> seconds;
    double prev = 0;
    for (cst_item* seg = relation_head(utt_relation(u.get(), "Segment")); seg; seg = item_next(seg)) {
      const double end = item_feat_float(seg, "end");
      seconds.push_back(std::max(0.0, end - prev));
      prev = std::max(prev, end);
    }
    out.timing = flite_detail::utterance_timing(u.get(), seconds, G2pOptions(), text);
  }
  std::vector<float> y = speech_detail::resample(samples, rate, speech_detail::kOutputRate);
  // The timing is the truth; the wave ends within a frame of the last segment (pad or cut to it).
  const auto n = static_cast<int64_t>(std::llround(out.timing.total_seconds * speech_detail::kOutputRate));
  torch::Tensor t = torch::zeros({1, n}, torch::kFloat32);
  float* dst = t.data_ptr<float>();
  for (int64_t i = 0; i < n && static_cast<size_t>(i) < y.size(); ++i)
    dst[i] = std::clamp(y[static_cast<size_t>(i)], -1.0f, 1.0f);
  out.audio.samples = t;
  out.audio.sample_rate = speech_detail::kOutputRate;
  return out;
}

}  // namespace phonemenet
