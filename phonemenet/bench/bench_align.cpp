// `phonemenet bench align`: cross-voice accuracy of the DTW forced aligner on warped flite speech.
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <string>
#include <vector>

#include "datasets/synthetic/corpus_writer.h"
#include "phonemenet/bench/bench.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/text/align.h"
#include "phonemenet/text/phones.h"
#include "phonemenet/text/speech.h"

namespace phonemenet::bench {

namespace bench_align_detail {

std::string speaker_of(const std::string& voice) {
  return voice == "kal16" ? "kal" : voice;
}

// Errors in ms → median, 95th percentile, share within 20/50/100 ms, count.
nlohmann::json error_stats(std::vector<double> ms) {
  nlohmann::json j;
  j["count"] = ms.size();
  if (ms.empty()) return j;
  std::sort(ms.begin(), ms.end());
  auto q = [&](double f) {
    return ms[std::min(ms.size() - 1, static_cast<size_t>(f * (ms.size() - 1) + 0.5))];
  };
  auto within = [&](double t) {
    return static_cast<double>(std::upper_bound(ms.begin(), ms.end(), t) - ms.begin()) / ms.size();
  };
  double mean = 0;
  for (double v : ms) mean += v;
  j["median_ms"] = q(0.5);
  j["p95_ms"] = q(0.95);
  j["mean_ms"] = mean / ms.size();
  j["max_ms"] = ms.back();
  j["within_20ms"] = within(20);
  j["within_50ms"] = within(50);
  j["within_100ms"] = within(100);
  return j;
}

nlohmann::json cost_stats(std::vector<double> c) {
  nlohmann::json j;
  if (c.empty()) return j;
  std::sort(c.begin(), c.end());
  j["min"] = c.front();
  j["median"] = c[c.size() / 2];
  j["max"] = c.back();
  return j;
}

std::string sequence(const G2pResult& t) {
  std::string k;
  for (const G2pPhone& p : t.phones) {
    if (!is_silence_phone(p.phone)) k += strip_stress(p.phone) + " ";
  }
  return k;
}

}  // namespace bench_align_detail

nlohmann::json bench_align(const AlignBenchOptions& o) {
  using namespace bench_align_detail;
  set_threads(o.threads);
  if (o.sentences < 2) throw ConfigError("bench align: --sentences must be at least 2");
  for (const auto& v : o.test_voices) {
    if (std::find(flite_voices().begin(), flite_voices().end(), v) == flite_voices().end()) {
      throw ConfigError("bench align: unknown test voice " + quote(v) +
                        " (known: " + join(flite_voices(), ", ") + ")");
    }
  }
  const std::vector<std::string> sentences = synth::corpus_sentences(o.sentences, o.seed);
  const std::vector<std::string> pool = {"kal16", "rms", "slt", "awb"};
  nlohmann::json out;
  out["sentences"] = o.sentences;
  out["seed"] = o.seed;
  out["max_speed"] = o.max_speed;
  out["stretch"] = o.stretch;
  out["snr_db"] = o.snr_db;
  std::vector<double> all_words, all_phones, all_match, all_mismatch;
  nlohmann::json worst = nlohmann::json::array();     // words off by more than 100 ms
  std::vector<bool> match_refused, mismatch_refused;  // by the default thresholds
  double audio_seconds = 0, align_seconds = 0;
  int refused_matches = 0;
  for (const std::string& test : o.test_voices) {
    AlignOptions ao;
    ao.max_cost = 0;  // measure, do not refuse
    if (!o.aligner_voices.empty()) {
      ao.voices = o.aligner_voices;
    } else {
      const size_t count = ao.voices.size();
      std::vector<std::string> chosen;
      for (const auto& v : ao.voices) {
        if (speaker_of(v) != speaker_of(test)) chosen.push_back(v);
      }
      for (const auto& v : pool) {
        if (chosen.size() >= count) break;
        if (speaker_of(v) != speaker_of(test) && std::find(chosen.begin(), chosen.end(), v) == chosen.end()) {
          chosen.push_back(v);
        }
      }
      ao.voices = chosen;
    }
    for (const auto& v : ao.voices) {
      if (speaker_of(v) == speaker_of(test)) {
        spdlog::warn("bench align: aligner voice {} is the test voice's speaker: not cross-voice", v);
      }
    }
    std::vector<double> words, phones, match, mismatch;
    int phone_sentences = 0;
    std::vector<torch::Tensor> recordings;
    SplitMix64 rng(derive_seed(o.seed, {std::hash<std::string>{}(test)}));
    for (size_t s = 0; s < sentences.size(); ++s) {
      const double stretch = std::exp(rng.uniform(-std::log(o.stretch), std::log(o.stretch)));
      SpokenText spoken = speak_text(sentences[s], test, stretch);
      WarpedSpeech w = time_warp(spoken.audio.samples, spoken.timing, o.max_speed, rng.next());
      if (o.snr_db > 0) {
        const double rms = std::sqrt(w.samples.pow(2).mean().item<double>());
        torch::Generator gen = at::detail::createCPUGenerator(rng.next());
        w.samples = w.samples + torch::randn(w.samples.sizes(), gen) * (rms * std::pow(10.0, -o.snr_db / 20));
      }
      const auto t0 = std::chrono::steady_clock::now();
      const ForcedAlignment a = align_transcript(w.samples, sentences[s], ao, test + ":" + std::to_string(s));
      align_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      audio_seconds += w.timing.total_seconds;
      match.push_back(a.cost);
      match_refused.push_back(a.cost > AlignOptions().max_cost ||
                              a.disagreement > AlignOptions().max_disagreement);
      if (a.timing.words.size() != w.timing.words.size()) {
        throw DataError("bench align: sentence " + std::to_string(s) + " has " +
                        std::to_string(w.timing.words.size()) + " words for " + test + " and " +
                        std::to_string(a.timing.words.size()) + " aligned");
      }
      for (size_t k = 0; k < a.timing.words.size(); ++k) {
        const double es = 1000 * std::abs(a.timing.words[k].start - w.timing.words[k].start);
        const double ee = 1000 * std::abs(a.timing.words[k].end - w.timing.words[k].end);
        words.push_back(es);
        words.push_back(ee);
        const double e = std::max(es, ee);
        if (e > 100) {
          worst.push_back({{"voice", test},
                           {"sentence", s},
                           {"text", sentences[s]},
                           {"word", a.timing.words[k].text},
                           {"index", k},
                           {"error_ms", e},
                           {"true", {w.timing.words[k].start, w.timing.words[k].end}},
                           {"aligned", {a.timing.words[k].start, a.timing.words[k].end}}});
        }
      }
      // Phone boundaries: the starts of the non-silence phones and the ends of the phones before a silence.
      if (sequence(a.timing) == sequence(w.timing)) {
        ++phone_sentences;
        auto bounds = [](const G2pResult& t) {
          std::vector<double> b;
          for (size_t k = 0; k < t.phones.size(); ++k) {
            if (is_silence_phone(t.phones[k].phone)) continue;
            b.push_back(t.phones[k].start);
            if (k + 1 == t.phones.size() || is_silence_phone(t.phones[k + 1].phone))
              b.push_back(t.phones[k].end);
          }
          return b;
        };
        const auto pa = bounds(a.timing), pw = bounds(w.timing);
        for (size_t k = 0; k < pa.size() && k < pw.size(); ++k)
          phones.push_back(1000 * std::abs(pa[k] - pw[k]));
      }
      recordings.push_back(w.samples);
    }
    for (size_t s = 0; s < sentences.size(); ++s) {
      const std::string& other = sentences[(s + 1) % sentences.size()];
      try {
        const ForcedAlignment m = align_transcript(recordings[s], other, ao, "mismatch");
        mismatch.push_back(m.cost);
        mismatch_refused.push_back(m.cost > AlignOptions().max_cost ||
                                   m.disagreement > AlignOptions().max_disagreement);
      } catch (const DataError& e) {
        mismatch.push_back(std::numeric_limits<double>::infinity());  // refused before the cost (length)
        mismatch_refused.push_back(true);
      }
    }
    nlohmann::json v;
    v["aligner_voices"] = ao.voices;
    v["words"] = error_stats(words);
    v["phones"] = error_stats(phones);
    v["phone_sentences"] = phone_sentences;
    v["cost_match"] = cost_stats(match);
    v["cost_mismatch"] = cost_stats(mismatch);
    out["voices"][test] = v;
    spdlog::info(
        "bench align: {} (aligned with {}): words median {:.1f} ms, p95 {:.1f} ms, {:.1f} % within 100 ms; "
        "phones median {:.1f} ms; cost {:.3f} (mismatch {:.3f})",
        test, join(ao.voices, ","), v["words"]["median_ms"].get<double>(), v["words"]["p95_ms"].get<double>(),
        100 * v["words"]["within_100ms"].get<double>(), v["phones"].value("median_ms", 0.0),
        v["cost_match"]["median"].get<double>(), v["cost_mismatch"]["median"].get<double>());
    all_words.insert(all_words.end(), words.begin(), words.end());
    all_phones.insert(all_phones.end(), phones.begin(), phones.end());
    all_match.insert(all_match.end(), match.begin(), match.end());
    all_mismatch.insert(all_mismatch.end(), mismatch.begin(), mismatch.end());
  }
  const AlignOptions defaults;
  refused_matches = static_cast<int>(std::count(match_refused.begin(), match_refused.end(), true));
  const auto accepted_mismatch =
      static_cast<int>(std::count(mismatch_refused.begin(), mismatch_refused.end(), false));
  out["words"] = error_stats(all_words);
  out["phones"] = error_stats(all_phones);
  out["cost_match"] = cost_stats(all_match);
  out["cost_mismatch"] = cost_stats(all_mismatch);
  out["max_cost"] = defaults.max_cost;
  out["max_disagreement"] = defaults.max_disagreement;
  out["mismatches"] = mismatch_refused.size();
  out["matches_refused"] = refused_matches;
  out["mismatches_accepted"] = accepted_mismatch;
  out["real_time_factor"] = audio_seconds > 0 ? align_seconds / audio_seconds : 0.0;
  std::sort(worst.begin(), worst.end(), [](const nlohmann::json& a, const nlohmann::json& b) {
    return a["error_ms"].get<double>() > b["error_ms"].get<double>();
  });
  if (worst.size() > 20) worst.erase(worst.begin() + 20, worst.end());
  out["worst_words"] = worst;
  out["target_met"] =
      out["words"]["median_ms"].get<double>() <= 30 && out["words"]["within_100ms"].get<double>() >= 0.95;
  return out;
}

}  // namespace phonemenet::bench
