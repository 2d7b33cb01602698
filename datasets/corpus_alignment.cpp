// Alignments (TextGrid -> words, phones, frame durations), transcripts and resampling on the time axis.
#include <algorithm>
#include <cctype>
#include <cmath>

#include "datasets/corpus.h"
#include "datasets/corpus_files.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/core/timing.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/text/phones.h"

namespace phonemenet {

namespace corpus_detail {

int64_t snap_to_boundary(double t, const std::vector<double>& times, const std::vector<int64_t>& frames) {
  auto it = std::lower_bound(times.begin(), times.end(), t);
  size_t k = static_cast<size_t>(it - times.begin());
  if (k == times.size()) return frames.back();
  if (k > 0 && std::abs(times[k - 1] - t) <= std::abs(times[k] - t)) --k;
  return frames[k];
}

std::string join_words(const std::vector<WordSpan>& words) {
  std::string s;
  for (const auto& w : words) s += (s.empty() ? "" : " ") + w.text;
  return s;
}

/// Vertices [V, 3] of a template / neutral file (.obj/.ply/.off or .npy [V, 3] / [V*3]).
}  // namespace corpus_detail

int64_t resampled_frame_count(int64_t num_samples, double source_fps, int fps) {
  TORCH_CHECK(source_fps > 0 && fps > 0, "resampled_frame_count: rates must be positive");
  return static_cast<int64_t>(std::llround(static_cast<double>(num_samples) * fps / source_fps));
}

torch::Tensor resample_linear(const torch::Tensor& values, const std::vector<double>& source_times,
                              int64_t frames, int fps) {
  TORCH_CHECK(values.dim() == 2, "resample_linear: values must be [N, D], got ", values.sizes());
  const int64_t n = values.size(0);
  TORCH_CHECK(n > 0 && static_cast<int64_t>(source_times.size()) == n,
              "resample_linear: need one time per row (", n, " rows, ", source_times.size(), " times)");
  TORCH_CHECK(frames >= 0 && fps > 0, "resample_linear: bad frame count or fps");
  std::vector<int64_t> i0(frames), i1(frames);
  std::vector<float> alpha(frames);
  const double t0 = source_times[0];
  int64_t j = 0;
  for (int64_t t = 0; t < frames; ++t) {
    const double x = static_cast<double>(t) / fps;
    while (j + 1 < n && source_times[j + 1] - t0 <= x + 1e-9) ++j;
    const double a = source_times[j] - t0, b = j + 1 < n ? source_times[j + 1] - t0 : a;
    if (j + 1 >= n || x - a <= 1e-9) {
      i0[t] = i1[t] = j;
      alpha[t] = 0;
    } else {
      i0[t] = j;
      i1[t] = j + 1;
      alpha[t] = static_cast<float>(std::clamp((x - a) / (b - a), 0.0, 1.0));
    }
  }
  const torch::Tensor v = values.to(torch::kFloat).contiguous();
  const auto opts = torch::TensorOptions().dtype(torch::kLong);
  torch::Tensor lo = v.index_select(0, torch::tensor(i0, opts));
  torch::Tensor hi = v.index_select(0, torch::tensor(i1, opts));
  torch::Tensor a = torch::tensor(alpha).unsqueeze(1);
  return (lo + (hi - lo) * a).contiguous();
}

torch::Tensor resample_linear(const torch::Tensor& values, double source_fps, int64_t frames, int fps) {
  TORCH_CHECK(source_fps > 0, "resample_linear: source_fps must be positive");
  std::vector<double> times(values.size(0));
  for (size_t i = 0; i < times.size(); ++i) times[i] = static_cast<double>(i) / source_fps;
  return resample_linear(values, times, frames, fps);
}

std::string normalize_transcript(const std::string& text) {
  std::string out;
  bool space = false;
  for (unsigned char c : text) {
    const bool keep = std::isalnum(c) || c == '\'' || c >= 0x80;
    if (!keep) {
      space = !out.empty();
      continue;
    }
    if (space) out += ' ';
    space = false;
    out += static_cast<char>(c >= 'A' && c <= 'Z' ? c - 'A' + 'a' : c);
  }
  return out;
}

int64_t Alignment::num_frames() const {
  int64_t s = 0;
  for (int64_t d : durations) s += d;
  return s;
}

Alignment alignment_from_textgrid(const TextGrid& tg, int fps, const std::string& name) {
  const TextGridTier* ph = tg.find_tier("phones");
  const TextGridTier* wt = tg.find_tier("words");
  if (ph && !ph->is_interval) ph = nullptr;
  if (wt && !wt->is_interval) wt = nullptr;
  if (!ph && !wt) {
    std::string names;
    for (const auto& t : tg.tiers) names += (names.empty() ? "" : ", ") + quote(t.name);
    throw DataError(
        name + ": no 'words' or 'phones' interval tier (tiers: " + (names.empty() ? "none" : names) + ")");
  }
  struct Seg {
    std::string phone;
    double t0, t1;
  };
  std::vector<Seg> segs;
  auto push = [&](const std::string& phone, double t0, double t1) {
    if (phone == kSilence && !segs.empty() && segs.back().phone == kSilence) {
      segs.back().t1 = t1;
      return;
    }
    segs.push_back({phone, t0, t1});
  };
  Alignment al;
  if (ph) {
    bool arpabet = true;
    for (const auto& iv : ph->intervals) {
      const std::string l = trim(iv.text);
      if (!is_silence_label(l) && !is_arpabet(l)) arpabet = false;
    }
    for (size_t i = 0; i < ph->intervals.size(); ++i) {
      const auto& iv = ph->intervals[i];
      const std::string l = trim(iv.text);
      if (is_silence_label(l)) {
        push(kSilence, iv.xmin, iv.xmax);
        continue;
      }
      std::vector<std::string> phones =
          arpabet
              ? std::vector<std::string>{l}
              : ipa_to_arpabet(l, name + ": tier " + quote(ph->name) + " interval " + std::to_string(i + 1));
      for (size_t k = 0; k < phones.size(); ++k) {
        const double a = iv.xmin + (iv.xmax - iv.xmin) * static_cast<double>(k) / phones.size();
        const double b = iv.xmin + (iv.xmax - iv.xmin) * static_cast<double>(k + 1) / phones.size();
        push(is_silence_phone(phones[k]) ? kSilence : phones[k], a, b);
      }
    }
  } else {
    al.phones_from_words = true;
    for (size_t i = 0; i < wt->intervals.size(); ++i) {
      const auto& iv = wt->intervals[i];
      const std::string w = trim(iv.text);
      if (is_silence_label(w)) {
        push(kSilence, iv.xmin, iv.xmax);
        continue;
      }
      std::vector<std::string> phones;
      std::vector<double> rel;
      try {
        std::string letters;
        for (char c : w)
          if (std::isalpha(static_cast<unsigned char>(c)) || c == '\'' || c == '-' ||
              static_cast<unsigned char>(c) >= 0x80)
            letters += c;
        phones = word_to_phones(letters.empty() ? w : letters);
        rel = relative_phone_durations(phones);
      } catch (const Error& e) {
        throw DataError(name + ": word " + quote(w) + " (interval " + std::to_string(i + 1) +
                        "): " + describe_exception(e));
      }
      double total = 0;
      for (double r : rel) total += r;
      double acc = 0;
      for (size_t k = 0; k < phones.size(); ++k) {
        const double a =
            iv.xmin + (iv.xmax - iv.xmin) * (total > 0 ? acc / total : double(k) / phones.size());
        acc += rel[k];
        const double b =
            k + 1 == phones.size()
                ? iv.xmax
                : iv.xmin + (iv.xmax - iv.xmin) * (total > 0 ? acc / total : double(k + 1) / phones.size());
        push(phones[k], a, b);
      }
    }
  }
  // Cover [tg.xmin, tg.xmax] exactly.
  if (segs.empty()) throw DataError(name + ": the alignment has no intervals");
  if (segs.front().t0 > tg.xmin + 1e-6) segs.insert(segs.begin(), {kSilence, tg.xmin, segs.front().t0});
  if (segs.back().t1 < tg.xmax - 1e-6) push(kSilence, segs.back().t1, tg.xmax);
  std::vector<double> seconds;
  for (const auto& s : segs) {
    al.phones.push_back(s.phone);
    seconds.push_back(std::max(0.0, s.t1 - s.t0));
  }
  al.durations = durations_to_frames(seconds, fps);
  // Phone boundary times and frames, to snap word edges onto.
  std::vector<double> btimes{segs.front().t0};
  std::vector<int64_t> bframes{0};
  for (size_t k = 0; k < segs.size(); ++k) {
    btimes.push_back(segs[k].t1);
    bframes.push_back(bframes.back() + al.durations[k]);
  }
  if (wt) {
    for (const auto& iv : wt->intervals) {
      const std::string w = trim(iv.text);
      if (is_silence_label(w)) continue;
      WordSpan span{w, corpus_detail::snap_to_boundary(iv.xmin, btimes, bframes),
                    corpus_detail::snap_to_boundary(iv.xmax, btimes, bframes)};
      span.end = std::max(span.end, span.start);
      al.words.push_back(span);
    }
  }
  return al;
}

}  // namespace phonemenet
