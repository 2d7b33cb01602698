// Flite G2P, durations, cumulative frame rounding, bad input, the `g2p` command.
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <cmath>
#include <thread>

#include "phonemenet/core/errors.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/text/phones.h"
#include "phonemenet/text/speech.h"
#include "phonemenet/text/tokenizer.h"
#include "tests/support.h"

namespace phonemenet {

namespace test_g2p_detail {

// Invariants every G2pResult satisfies.
void expect_well_formed(const G2pResult& r) {
  ASSERT_FALSE(r.phones.empty());
  ASSERT_EQ(r.frames.size(), r.phones.size());
  EXPECT_DOUBLE_EQ(r.phones.front().start, 0.0);
  EXPECT_DOUBLE_EQ(r.phones.back().end, r.total_seconds);
  int64_t sum = 0;
  for (size_t i = 0; i < r.phones.size(); ++i) {
    const auto& p = r.phones[i];
    EXPECT_TRUE(is_arpabet(p.phone)) << p.phone;
    EXPECT_GE(p.end, p.start);
    if (i > 0) {
      EXPECT_DOUBLE_EQ(p.start, r.phones[i - 1].end);
    }
    EXPECT_EQ(p.word < 0, p.phone == kSilence) << i;
    EXPECT_GE(r.frames[i], 0);
    sum += r.frames[i];
  }
  EXPECT_EQ(sum, std::llround(r.total_seconds * r.fps));
  int next = 0;
  for (size_t w = 0; w < r.words.size(); ++w) {
    const auto& word = r.words[w];
    ASSERT_GT(word.num_phones, 0);
    EXPECT_GE(word.first_phone, next);
    next = word.first_phone + word.num_phones;
    for (int k = word.first_phone; k < next; ++k) EXPECT_EQ(r.phones[k].word, static_cast<int>(w));
    EXPECT_DOUBLE_EQ(word.start, r.phones[word.first_phone].start);
    EXPECT_DOUBLE_EQ(word.end, r.phones[next - 1].end);
  }
}

std::vector<std::string> word_phones(const G2pResult& r, size_t w) {
  std::vector<std::string> out;
  for (int k = 0; k < r.words[w].num_phones; ++k) out.push_back(r.phones[r.words[w].first_phone + k].phone);
  return out;
}

}  // namespace test_g2p_detail

using G2pStrings = std::vector<std::string>;

TEST(G2p, WordToPhonesUsesLexiconAndLetterToSound) {
  EXPECT_EQ(word_to_phones("cat"), (G2pStrings{"K", "AE1", "T"}));
  EXPECT_EQ(word_to_phones("Hello"), (G2pStrings{"HH", "AH0", "L", "OW1"}));
  EXPECT_EQ(word_to_phones("don't"), word_to_phones("DON'T"));
  const auto oov = word_to_phones("zyxqwv");  // not a word: letter-to-sound
  EXPECT_FALSE(oov.empty());
  for (const auto& p : oov) EXPECT_TRUE(is_arpabet(p)) << p;
  EXPECT_EQ(word_to_phones("cat-cat").size(), 6u);
  PN_EXPECT_THROW_WITH(word_to_phones("c4t"), DataError, "'c4t'");
  PN_EXPECT_THROW_WITH(word_to_phones(""), DataError, "empty");
}

TEST(G2p, SentenceHasStressedPhonesAndWords) {
  const G2pResult r = text_to_phones("The cat sat.");
  test_g2p_detail::expect_well_formed(r);
  ASSERT_EQ(r.words.size(), 3u);
  EXPECT_EQ(r.words[1].text, "cat");
  EXPECT_EQ(test_g2p_detail::word_phones(r, 1), (G2pStrings{"K", "AE1", "T"}));
  EXPECT_EQ(test_g2p_detail::word_phones(r, 0), (G2pStrings{"DH", "AH0"}));
  EXPECT_EQ(r.phones.front().phone, kSilence);  // flite's leading and trailing pauses
  EXPECT_EQ(r.phones.back().phone, kSilence);
  for (const auto& p : r.phones) EXPECT_GT(p.end - p.start, 0.0) << p.phone;
}

TEST(G2p, NumbersAbbreviationsAndPunctuation) {
  const G2pResult r = text_to_phones("The quick brown fox, 42 times.");
  test_g2p_detail::expect_well_formed(r);
  G2pStrings words;
  for (const auto& w : r.words) words.push_back(w.text);
  EXPECT_EQ(words, (G2pStrings{"the", "quick", "brown", "fox", "forty", "two", "times"}));
  EXPECT_EQ(r.words[4].token, "42");
  // A pause at the comma: a silence between "fox" and "forty".
  EXPECT_EQ(r.phones[r.words[4].first_phone - 1].phone, kSilence);
  const G2pResult dr = text_to_phones("Dr. Smith & 2nd son");
  G2pStrings dr_words;
  for (const auto& w : dr.words) dr_words.push_back(w.text);
  EXPECT_EQ(dr_words, (G2pStrings{"doctor", "smith", "and", "second", "son"}));
}

TEST(G2p, PauseAndEdgeSilenceOptions) {
  G2pOptions o;
  o.edge_silences = false;
  const G2pResult r = text_to_phones("Hello, world.", o);
  test_g2p_detail::expect_well_formed(r);
  EXPECT_NE(r.phones.front().phone, kSilence);
  EXPECT_NE(r.phones.back().phone, kSilence);
  o.pauses_at_punctuation = false;
  const G2pResult q = text_to_phones("Hello, world.", o);
  test_g2p_detail::expect_well_formed(q);
  for (const auto& p : q.phones) EXPECT_NE(p.phone, kSilence);
  EXPECT_LT(q.total_seconds, r.total_seconds);
}

TEST(G2p, SpeakingRateScalesDurations) {
  const G2pResult slow = text_to_phones("Speak faster please.");
  G2pOptions o;
  o.speaking_rate = 2.0;
  const G2pResult fast = text_to_phones("Speak faster please.", o);
  test_g2p_detail::expect_well_formed(fast);
  ASSERT_EQ(fast.phone_symbols(), slow.phone_symbols());
  EXPECT_NEAR(fast.total_seconds, slow.total_seconds / 2, 1e-4 * slow.total_seconds);
  for (size_t i = 0; i < fast.phones.size(); ++i) {
    EXPECT_NEAR(fast.phones[i].end, slow.phones[i].end / 2, 1e-4);
  }
  o.speaking_rate = 0;
  PN_EXPECT_THROW_WITH(text_to_phones("hi", o), ConfigError, "speaking_rate");
  o.speaking_rate = 1;
  o.fps = 0;
  PN_EXPECT_THROW_WITH(text_to_phones("hi", o), ConfigError, "fps");
}

TEST(G2p, FpsChangesFramesNotSeconds) {
  G2pOptions o;
  o.fps = 60;
  const G2pResult r60 = text_to_phones("Frames at sixty.", o);
  const G2pResult r30 = text_to_phones("Frames at sixty.");
  test_g2p_detail::expect_well_formed(r60);
  EXPECT_EQ(r60.fps, 60);
  EXPECT_DOUBLE_EQ(r60.total_seconds, r30.total_seconds);
}

TEST(G2p, CumulativeRoundingKeepsTheTotal) {
  // Per-phone rounding would give 1+1+1 = 3 frames; the total is round(0.06*30) = 2.
  EXPECT_EQ(durations_to_frames({0.02, 0.02, 0.02}, 30), (std::vector<int64_t>{1, 0, 1}));
  EXPECT_EQ(durations_to_frames({0.1, 0.2, 0.0, 0.31}, 30), (std::vector<int64_t>{3, 6, 0, 9}));
  EXPECT_TRUE(durations_to_frames({}, 30).empty());
  // Property on seeded pseudo-random durations (LCG, no global state).
  uint64_t state = 12345;
  for (int trial = 0; trial < 50; ++trial) {
    std::vector<double> d;
    double total = 0;
    for (int i = 0; i < 1 + trial % 17; ++i) {
      state = state * 6364136223846793005ULL + 1442695040888963407ULL;
      d.push_back(static_cast<double>(state >> 40) / static_cast<double>(1ULL << 24) * 0.2);
      total += d.back();
    }
    for (int fps : {25, 30, 60}) {
      const auto f = durations_to_frames(d, fps);
      int64_t sum = 0;
      for (auto x : f) {
        EXPECT_GE(x, 0);
        sum += x;
      }
      EXPECT_EQ(sum, std::llround(total * fps));
    }
  }
  PN_EXPECT_THROW_WITH(durations_to_frames({0.1, -0.01}, 30), DataError, "duration 1");
  PN_EXPECT_THROW_WITH(durations_to_frames({NAN}, 30), DataError, "duration 0");
  PN_EXPECT_THROW_WITH(durations_to_frames({0.1}, 0), ConfigError, "fps");
}

TEST(G2p, RelativeDurationsFromTheDurationModel) {
  const auto d = relative_phone_durations({"K", "AE1", "T"});
  ASSERT_EQ(d.size(), 3u);
  for (double x : d) EXPECT_GT(x, 0.0);
  const auto s = relative_phone_durations({"sil", "HH", "AH0", "L", "OW1", "sil", "W", "ER1", "L", "D"});
  ASSERT_EQ(s.size(), 10u);
  for (double x : s) EXPECT_GT(x, 0.0);
  EXPECT_TRUE(relative_phone_durations({}).empty());
  PN_EXPECT_THROW_WITH(relative_phone_durations({"K", "QQ"}), DataError, "'QQ'");
}

TEST(G2p, BadInputIsOneClearError) {
  PN_EXPECT_THROW_WITH(text_to_phones(""), DataError, "empty");
  PN_EXPECT_THROW_WITH(text_to_phones("  \n\t "), DataError, "empty");
  PN_EXPECT_THROW_WITH(text_to_phones("!!! ... ?"), DataError, "no pronounceable word");
  PN_EXPECT_THROW_WITH(text_to_phones("hello\x07there"), DataError,
                       "control character (U+0007) at position 5");
  PN_EXPECT_THROW_WITH(text_to_phones("Привет"), DataError, "'П' (U+041F) at position 0");
  PN_EXPECT_THROW_WITH(text_to_phones("hi 你好"), DataError, "(U+4F60) at position 3");
  PN_EXPECT_THROW_WITH(text_to_phones("ok \xF0\x9F\x98\x80"), DataError, "(U+1F600) at position 3");
  PN_EXPECT_THROW_WITH(text_to_phones("bad \xff byte"), DataError, "invalid UTF-8 at byte 4");
}

TEST(G2p, UnicodePunctuationAndAccentsAreNormalised) {
  EXPECT_EQ(text_to_phones("don\u2019t \u201cstop\u201d").phone_symbols(),
            text_to_phones("don't \"stop\"").phone_symbols());
  EXPECT_EQ(text_to_phones("caf\u00e9 na\u00efve").phone_symbols(),
            text_to_phones("cafe naive").phone_symbols());
  const G2pResult dash = text_to_phones("wait\u2014now\u2026");
  test_g2p_detail::expect_well_formed(dash);
  ASSERT_EQ(dash.words.size(), 2u);
  EXPECT_EQ(dash.words[1].text, "now");
}

TEST(G2p, ConcurrentCallsAreSerialisedAndEqual) {
  const G2pStrings expected = text_to_phones("Threads take turns.").phone_symbols();
  std::vector<G2pStrings> got(4);
  std::vector<std::thread> threads;
  for (size_t i = 0; i < got.size(); ++i) {
    threads.emplace_back([&got, i] { got[i] = text_to_phones("Threads take turns.").phone_symbols(); });
  }
  for (auto& t : threads) t.join();
  for (const auto& g : got) EXPECT_EQ(g, expected);
}

TEST(G2p, OutputTokenizesWithBothTables) {
  const G2pStrings phones = text_to_phones("Every phone has an id, in both tables!").phone_symbols();
  for (SymbolTable t : {SymbolTable::kSpeechBrain, SymbolTable::kEspnet}) {
    Tokenizer tok(t);
    const auto ids = tok.encode(phones);
    ASSERT_EQ(ids.size(), phones.size());
    for (auto id : ids) {
      EXPECT_GE(id, 0);
      EXPECT_LT(id, tok.size());
      EXPECT_NE(id, tok.pad_id());
    }
  }
}

TEST(G2pCli, JsonOutput) {
  const auto r = test::run_cli({"g2p", "The quick brown fox, 42 times.", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j.at("fps"), 30);
  const double total = j.at("total_seconds");
  int64_t sum = 0;
  bool stressed = false;
  for (const auto& p : j.at("phones")) {
    sum += p.at("frames").get<int64_t>();
    EXPECT_GT(p.at("seconds").get<double>(), 0.0);
    stressed |= p.at("phone").get<std::string>() == "IH1";
  }
  EXPECT_TRUE(stressed);  // "quick" = K W IH1 K
  EXPECT_EQ(sum, std::llround(total * 30));
  EXPECT_EQ(j.at("total_frames"), sum);
  EXPECT_EQ(j.at("words").size(), 7u);
  EXPECT_EQ(j.at("words")[4].at("text"), "forty");
}

TEST(G2pCli, TableRateAndFps) {
  const auto r = test::run_cli({"g2p", "Hello world", "--rate", "1.5", "--fps", "60"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("at 60 fps"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("hello"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("OW1"), std::string::npos) << r.out;
  const auto bad = test::run_cli({"g2p", "\u4f60\u597d"});
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.err.find("error: "), std::string::npos);
  EXPECT_NE(bad.err.find("U+4F60"), std::string::npos) << bad.err;
  EXPECT_EQ(test::run_cli({"g2p", "hi", "--rate", "-1"}).code, 2);
}

}  // namespace phonemenet

namespace phonemenet {

namespace test_g2p_detail {

double rms(const torch::Tensor& samples, double from, double to, int rate) {
  const auto a = static_cast<int64_t>(from * rate), b = static_cast<int64_t>(to * rate);
  return samples.index({0, torch::indexing::Slice(a, b)}).pow(2).mean().sqrt().item<double>();
}

}  // namespace test_g2p_detail

TEST(Speech, FollowsTheGivenTiming) {
  const G2pResult r = text_to_phones("Hello world.");
  const Audio a = synthesize_speech(r);
  EXPECT_EQ(a.sample_rate, 16000);
  ASSERT_EQ(a.samples.dim(), 2);
  EXPECT_EQ(a.samples.size(0), 1);
  EXPECT_EQ(a.samples.size(1), std::llround(r.total_seconds * 16000));
  EXPECT_LE(a.samples.abs().max().item<float>(), 1.0f);
  // Speech where the words are, (near) silence in the leading pause.
  const auto& words = r.words;
  const double speech = test_g2p_detail::rms(a.samples, words.front().start, words.back().end, 16000);
  const double lead = test_g2p_detail::rms(a.samples, 0.0, r.phones.front().end - 0.03, 16000);
  EXPECT_GT(speech, 0.01);
  EXPECT_LT(lead, 0.1 * speech);

  // Stretch the second word to 1 s: the audio grows by the same amount.
  G2pResult slow = r;
  const double extra = 1.0 - (slow.words[1].end - slow.words[1].start);
  const int first = slow.words[1].first_phone, n = slow.words[1].num_phones;
  for (size_t i = static_cast<size_t>(first); i < slow.phones.size(); ++i) {
    const int k = static_cast<int>(i) - first;
    const double shift_start = k <= 0 ? 0 : k >= n ? extra : extra * k / n;
    const double shift_end = k + 1 >= n ? extra : extra * (k + 1) / n;
    slow.phones[i].start += shift_start;
    slow.phones[i].end += shift_end;
  }
  slow.total_seconds += extra;
  const Audio b = synthesize_speech(slow);
  EXPECT_EQ(b.samples.size(1), std::llround(slow.total_seconds * 16000));
  EXPECT_GT(test_g2p_detail::rms(b.samples, slow.phones[first].start, slow.phones[first + n - 1].end, 16000),
            0.01);
}

TEST(Speech, WithoutEdgeSilencesAndZeroLengthPhones) {
  G2pOptions o;
  o.edge_silences = false;
  G2pResult r = text_to_phones("Quick test", o);
  r.phones[1].end = r.phones[1].start;  // a zero-length phone
  r.phones[2].start = r.phones[1].end;
  const Audio a = synthesize_speech(r);
  EXPECT_EQ(a.samples.size(1), std::llround(r.total_seconds * 16000));
}

TEST(Speech, BadTimingIsAnError) {
  G2pResult empty;
  PN_EXPECT_THROW_WITH(synthesize_speech(empty), DataError, "no phones");
  G2pResult r = text_to_phones("cat");
  G2pResult gap = r;
  gap.phones[2].start += 0.05;
  PN_EXPECT_THROW_WITH(synthesize_speech(gap), DataError, "contiguous");
  G2pResult bad = r;
  bad.phones[1].phone = "XX";
  PN_EXPECT_THROW_WITH(synthesize_speech(bad), DataError, "'XX' is not an ARPAbet phone");
}

}  // namespace phonemenet
