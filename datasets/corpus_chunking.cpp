// Chunking: cutting a sample into pieces of at most data.max_frames frames at word boundaries.
#include <algorithm>

#include "datasets/corpus.h"

namespace phonemenet {

Sample slice_sample(const Sample& sample, int64_t s, int64_t c, int64_t chunk) {
  const int64_t T = sample.num_frames();
  TORCH_CHECK(0 <= s && s <= c && c <= T, "slice_sample: bad range [", s, ", ", c, ") of ", T, " frames");
  std::vector<int64_t> bounds{0};
  for (int64_t d : sample.durations) bounds.push_back(bounds.back() + d);
  Sample ch;
  ch.subject = sample.subject;
  ch.utterance = sample.utterance;
  ch.chunk = chunk;
  ch.text = sample.text;
  ch.phones_from_words = sample.phones_from_words;
  ch.fps = sample.fps;
  for (size_t k = 0; k < sample.durations.size(); ++k) {
    const int64_t a = bounds[k], b = bounds[k + 1];
    int64_t d = 0;
    bool take = false;
    if (b > a) {
      d = std::min(b, c) - std::max(a, s);
      take = d > 0;
    } else {
      take = (a >= s && a < c) || (a == T && c == T);
    }
    if (!take) continue;
    ch.phones.push_back(sample.phones[k]);
    if (k < sample.phone_ids.size()) ch.phone_ids.push_back(sample.phone_ids[k]);
    ch.durations.push_back(d);
  }
  for (const auto& w : sample.words) {
    const bool take = w.end > w.start ? (w.end > s && w.start < c) : (w.start >= s && w.start < c);
    if (take) ch.words.push_back({w.text, std::max(w.start, s) - s, std::min(w.end, c) - s});
  }
  if (sample.weights.defined()) ch.weights = sample.weights.narrow(0, s, c - s);
  if (sample.deltas.defined()) ch.deltas = sample.deltas.narrow(0, s, c - s);
  if (sample.valid.defined()) {
    ch.valid = sample.valid.narrow(0, s, c - s);
    if (ch.valid.all().item<bool>()) ch.valid = torch::Tensor();
  }
  return ch;
}

std::vector<Sample> chunk_sample(const Sample& sample, int64_t max_frames,
                                 std::vector<PhoneSplitWord>* phone_split) {
  TORCH_CHECK(max_frames > 0, "chunk_sample: max_frames must be positive");
  const int64_t T = sample.num_frames();
  if (T <= max_frames) {
    Sample s = sample;
    s.chunk = 0;
    return {s};
  }
  // Phone boundaries (frames).
  std::vector<int64_t> bounds{0};
  for (int64_t d : sample.durations) bounds.push_back(bounds.back() + d);
  TORCH_CHECK(sample.durations.empty() || bounds.back() == T, "chunk_sample: durations sum to ",
              bounds.back(), " but the sample has ", T, " frames");
  auto inside_word = [&](int64_t p) -> const WordSpan* {
    for (const auto& w : sample.words)
      if (w.start < p && p < w.end) return &w;
    return nullptr;
  };
  std::vector<int64_t> cuts;  // chunk ends
  int64_t s = 0;
  while (s < T) {
    int64_t c = -1;
    if (T - s <= max_frames) {
      c = T;
    } else if (!sample.durations.empty()) {
      for (int64_t b : bounds)
        if (b > s && b <= s + max_frames && !inside_word(b)) c = std::max(c, b);
      // The segment after the best whole-word cut must itself fit a chunk; when it does not (a word
      // longer than the limit follows), fill this chunk up to the limit at phone boundaries instead.
      int64_t next = T;
      for (int64_t b : bounds)
        if (b > c && !inside_word(b)) {
          next = b;
          break;
        }
      if (c < 0 || next - c > max_frames) {
        c = -1;
        for (int64_t b : bounds)
          if (b > s && b <= s + max_frames) c = std::max(c, b);
      }
    }
    if (c < 0) c = s + max_frames;
    if (const WordSpan* w = inside_word(c); w && phone_split)
      phone_split->push_back({sample.utterance, w->text, w->end - w->start});
    cuts.push_back(c);
    s = c;
  }
  std::vector<Sample> out;
  s = 0;
  for (size_t i = 0; i < cuts.size(); ++i) {
    out.push_back(slice_sample(sample, s, cuts[i], static_cast<int64_t>(i)));
    s = cuts[i];
  }
  return out;
}

}  // namespace phonemenet
