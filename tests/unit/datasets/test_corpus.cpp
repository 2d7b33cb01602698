// Corpus loaders: Live Link Face fixture, resampling, cumulative rounding, alignments, chunking,
// sentence-disjoint splits, cache round trip + invalidation, bad input, mesh and VOCASET corpora,
// the `data prepare` command, and epoch-order determinism of the torch dataset.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <cstring>
#include <filesystem>
#include <limits>
#include <set>

#include "datasets/cache.h"
#include "datasets/corpus.h"
#include "datasets/corpus_files.h"
#include "datasets/inspect.h"
#include "datasets/rig.h"
#include "datasets/synthetic/corpus_writer.h"
#include "datasets/torch_dataset.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/textgrid.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/text/phones.h"
#include "tests/support.h"

namespace phonemenet {
namespace corpus_test {

namespace fs = std::filesystem;
using test::TempDir;
using test::write_file;

/// A word of a test alignment: its label ("" = silence) and phones with durations in seconds.
struct WordSpec {
  std::string word;
  std::vector<std::pair<std::string, double>> phones;
};

TextGrid make_textgrid(const std::vector<WordSpec>& spec, bool with_phones = true) {
  TextGrid tg;
  TextGridTier words{"words", true, 0, 0, {}, {}};
  TextGridTier phones{"phones", true, 0, 0, {}, {}};
  double t = 0;
  for (const auto& w : spec) {
    const double a = t;
    for (const auto& [p, d] : w.phones) {
      phones.intervals.push_back({t, t + d, p});
      t += d;
    }
    words.intervals.push_back({a, t, w.word});
  }
  tg.xmax = words.xmax = phones.xmax = t;
  tg.tiers.push_back(words);
  if (with_phones) tg.tiers.push_back(phones);
  return tg;
}

double total_seconds(const std::vector<WordSpec>& spec) {
  double t = 0;
  for (const auto& w : spec)
    for (const auto& p : w.phones) t += p.second;
  return t;
}

/// "sil w1 sil w2 ... sil" where every word has three 0.1 s phones.
std::vector<WordSpec> sentence_spec(const std::vector<std::string>& words) {
  std::vector<WordSpec> s{{"", {{"", 0.1}}}};
  for (const auto& w : words) {
    s.push_back({w, {{"B", 0.1}, {"AH0", 0.1}, {"D", 0.1}}});
    s.push_back({"", {{"sp", 0.1}}});
  }
  return s;
}

/// Deterministic weights [n, 52] in [0, 1].
torch::Tensor pattern_weights(int64_t n) {
  torch::Tensor t = torch::arange(n, torch::kFloat).unsqueeze(1);
  torch::Tensor k = torch::arange(52, torch::kFloat).unsqueeze(0);
  return torch::remainder(t * 0.07 + k * 0.013, 1.0);
}

/// Writes an ARKit utterance (CSV at `fps` with round(seconds * fps) + extra rows, TextGrid, .txt).
void write_arkit_utt(const fs::path& root, const std::string& subject, const std::string& stem,
                     const std::vector<WordSpec>& spec, const std::string& text, double fps = 60,
                     int64_t extra_rows = 0, bool csv = true, bool tg = true) {
  const fs::path dir = root / "subjects" / subject;
  fs::create_directories(dir);
  const int64_t n = std::llround(total_seconds(spec) * fps) + extra_rows;
  if (csv) write_llf_csv((dir / (stem + ".csv")).string(), pattern_weights(n), fps);
  if (tg) write_textgrid((dir / (stem + ".TextGrid")).string(), make_textgrid(spec));
  if (!text.empty()) write_file((dir / (stem + ".txt")).string(), text + "\n");
}

DataConfig arkit_config(const std::string& root) {
  DataConfig d;
  d.root = root;
  d.format = "arkit";
  return d;
}

ExperimentConfig from_text(const std::string& text) {
  return experiment_from_source(load_config_string(text, "exp.yaml"));
}

// --------------------------------------------------------------------------------------------
// Config keys

TEST(CorpusConfig, DefaultsAndKeys) {
  ExperimentConfig c = from_text("data:\n  root: x\n");
  EXPECT_EQ(c.data.split_ratios, (std::vector<double>{0.85, 0.075, 0.075}));
  EXPECT_FALSE(c.data.skip_invalid);
  EXPECT_EQ(c.data.frame_tolerance, 3);
  EXPECT_EQ(c.data.cache_dir, "");
  EXPECT_EQ(c.data.source_fps, 0);
  EXPECT_EQ(c.data.timecode_fps, 0);  // corpus.yaml timecode_fps, else 60
  EXPECT_FALSE(c.data.swap_jaw_mouth_lr);
  EXPECT_TRUE(c.data.subjects.empty());
  EXPECT_EQ(c.data.split_file, "auto");
  EXPECT_FALSE(c.data.strict);
  EXPECT_DOUBLE_EQ(c.data.weight_tolerance, 0.1);
  EXPECT_EQ(c.data.max_gap_frames, 5);
  EXPECT_EQ(c.data.gap_policy, "split");
  EXPECT_NE(c.resolved_yaml.find("frame_tolerance: 3"), std::string::npos) << c.resolved_yaml;
  // The resolved config (written next to runs) reads back to the same values.
  EXPECT_EQ(from_text(c.resolved_yaml).resolved_yaml, c.resolved_yaml);
  c = from_text(
      "data:\n  root: x\n  split_ratios: [0.8, 0.1, 0.1]\n  split_file: s.yaml\n  split_seed: 4\n"
      "  skip_invalid: true\n  frame_tolerance: 0\n  cache_dir: /tmp/c\n  source_fps: 25\n"
      "  timecode_fps: 30\n  swap_jaw_mouth_lr: true\n  subjects: [S01, S02]\n");
  EXPECT_EQ(c.data.split_ratios, (std::vector<double>{0.8, 0.1, 0.1}));
  EXPECT_EQ(c.data.split_file, "s.yaml");
  EXPECT_EQ(c.data.split_seed, 4);
  EXPECT_TRUE(c.data.skip_invalid);
  EXPECT_EQ(c.data.frame_tolerance, 0);
  EXPECT_EQ(c.data.cache_dir, "/tmp/c");
  EXPECT_EQ(c.data.source_fps, 25);
  EXPECT_EQ(c.data.timecode_fps, 30);
  EXPECT_TRUE(c.data.swap_jaw_mouth_lr);
  EXPECT_EQ(c.data.subjects, (std::vector<std::string>{"S01", "S02"}));
  EXPECT_EQ(from_text(c.resolved_yaml).data.split_ratios, c.data.split_ratios);
}

TEST(CorpusConfig, RejectsBadValues) {
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  split_ratios: [0.5, 0.1, 0.1]\n"), ConfigError,
                       "exp.yaml:3: data.split_ratios: expected [train, val, test] fractions");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  split_ratios: [1.0]\n"), ConfigError,
                       "data.split_ratios");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  frame_tolerance: -1\n"), ConfigError,
                       "data.frame_tolerance: expected >= 0 frames, got -1");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  source_fps: -3\n"), ConfigError, "data.source_fps");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  skip_invalid: maybe\n"), ConfigError,
                       "data.skip_invalid");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  skip_invalids: true\n"), ConfigError,
                       "did you mean 'skip_invalid'?");
}

// --------------------------------------------------------------------------------------------
// Pure helpers

TEST(Resample, LinearRampAndFrameCountRule) {
  // 61 samples at 60 fps last 61/60 s -> round(30.5) = 31 frames; frame t is source sample 2t.
  EXPECT_EQ(resampled_frame_count(61, 60, 30), 31);
  EXPECT_EQ(resampled_frame_count(60, 60, 30), 30);
  EXPECT_EQ(resampled_frame_count(100, 25, 30), 120);
  torch::Tensor ramp = torch::arange(61, torch::kFloat).unsqueeze(1).repeat({1, 2});
  torch::Tensor out = resample_linear(ramp, 60.0, 31, 30);
  ASSERT_EQ(out.sizes(), (torch::IntArrayRef{31, 2}));
  EXPECT_TRUE(torch::equal(out, ramp.index({torch::indexing::Slice(0, torch::indexing::None, 2)})));
  // 25 fps ramp of its own time stamps: the 30 fps output is t / 30 wherever it lies inside the take,
  // and holds the last sample past the end.
  torch::Tensor t25 = (torch::arange(26, torch::kDouble) / 25).to(torch::kFloat).unsqueeze(1);
  torch::Tensor o = resample_linear(t25, 25.0, 32, 30);
  for (int64_t t = 0; t < 32; ++t) {
    const double want = std::min(t / 30.0, 1.0);
    EXPECT_NEAR(o[t][0].item<double>(), want, 1e-6) << t;
  }
  // Non-uniform time axis (a take's own timecodes).
  torch::Tensor v = torch::tensor({0.f, 10.f, 30.f}).unsqueeze(1);
  torch::Tensor r = resample_linear(v, std::vector<double>{5.0, 5.1, 5.3}, 4, 20);
  EXPECT_NEAR(r[1][0].item<double>(), 5.0, 1e-5);   // t = 0.05 s: halfway to 10
  EXPECT_NEAR(r[2][0].item<double>(), 10.0, 1e-5);  // t = 0.10 s
  EXPECT_NEAR(r[3][0].item<double>(), 15.0, 1e-5);  // t = 0.15 s: a quarter of 10 -> 30
}

TEST(Alignment, CumulativeRoundingOfPhoneBoundaries) {
  // Ten 40 ms phones = 1.2 frames each at 30 fps: boundaries 1.2, 2.4, ... round cumulatively to
  // 1 2 4 5 6 7 8 10 11 12, so durations sum to round(0.4 s * 30) = 12 (per-phone rounding gives 10).
  WordSpec w{"banana", {}};
  for (const char* p : {"B", "AH0", "N", "AE1", "N", "AH0", "B", "AH0", "N", "AE1"})
    w.phones.push_back({p, 0.04});
  Alignment al = alignment_from_textgrid(make_textgrid({w}), 30, "t.TextGrid");
  EXPECT_EQ(al.durations, (std::vector<int64_t>{1, 1, 2, 1, 1, 1, 1, 2, 1, 1}));
  EXPECT_EQ(al.num_frames(), 12);
  EXPECT_EQ(al.durations, durations_to_frames(std::vector<double>(10, 0.04), 30));
  ASSERT_EQ(al.words.size(), 1u);
  EXPECT_EQ(al.words[0].start, 0);
  EXPECT_EQ(al.words[0].end, 12);
  EXPECT_FALSE(al.phones_from_words);
}

TEST(Alignment, SilencesKeptAndIpaMapped) {
  // Silence labels "", "sp", "sil" all become "sil"; adjacent silences merge.
  Alignment al = alignment_from_textgrid(
      make_textgrid(
          {{"", {{"", 0.1}, {"sp", 0.1}}}, {"hi", {{"HH", 0.1}, {"AY1", 0.1}}}, {"", {{"sil", 0.2}}}}),
      30, "a.TextGrid");
  EXPECT_EQ(al.phones, (std::vector<std::string>{"sil", "HH", "AY1", "sil"}));
  EXPECT_EQ(al.durations, (std::vector<int64_t>{6, 3, 3, 6}));
  // IPA phones tier (MFA english_mfa): mapped to ARPAbet.
  Alignment ipa =
      alignment_from_textgrid(make_textgrid({{"hi", {{"h", 0.1}, {"aj", 0.2}}}}), 30, "i.TextGrid");
  ASSERT_FALSE(ipa.phones.empty());
  for (const auto& p : ipa.phones) EXPECT_TRUE(is_arpabet(p)) << p;
  EXPECT_EQ(ipa.num_frames(), 9);
  PN_EXPECT_THROW_WITH(alignment_from_textgrid(make_textgrid({{"x", {{"QQQ", 0.1}}}}), 30, "q.TextGrid"),
                       DataError, "QQQ");
  TextGrid none;
  none.xmax = 1;
  none.tiers.push_back({"speaker", true, 0, 1, {{0, 1, "x"}}, {}});
  PN_EXPECT_THROW_WITH(alignment_from_textgrid(none, 30, "n.TextGrid"), DataError,
                       "n.TextGrid: no 'words' or 'phones' interval tier (tiers: 'speaker')");
}

TEST(Alignment, WordsOnlyTextGridGetsDistributedPhones) {
  TextGrid tg =
      make_textgrid({{"", {{"", 0.2}}}, {"hello", {{"x", 0.5}}}, {"world", {{"x", 0.6}}}, {"", {{"", 0.2}}}},
                    /*with_phones=*/false);
  Alignment al = alignment_from_textgrid(tg, 30, "w.TextGrid");
  EXPECT_TRUE(al.phones_from_words);
  std::vector<std::string> want{"sil"};
  for (const char* w : {"hello", "world"})
    for (const auto& p : word_to_phones(w)) want.push_back(p);
  want.push_back("sil");
  EXPECT_EQ(al.phones, want);
  EXPECT_EQ(al.num_frames(), 45);  // round(1.5 s * 30)
  ASSERT_EQ(al.words.size(), 2u);
  EXPECT_EQ(al.words[0].start, 6);  // word edges stay on their TextGrid times
  EXPECT_EQ(al.words[0].end, 21);
  EXPECT_EQ(al.words[1].end, 39);
  // Inside a word the shares follow flite's relative durations.
  const auto rel = relative_phone_durations(word_to_phones("hello"));
  int64_t frames = 0;
  for (size_t k = 1; k <= rel.size(); ++k) frames += al.durations[k];
  EXPECT_EQ(frames, 15);
}

// --------------------------------------------------------------------------------------------
// Chunking

/// In-memory sample: words of `word_frames` frames each (phones of 10 frames), separated by
/// 5-frame silences, plus a leading silence.
Sample chunk_fixture(int words, int64_t word_frames) {
  Sample s;
  s.utterance = "S/u";
  s.text = "t";
  s.phones.push_back("sil");
  s.durations.push_back(5);
  int64_t t = 5;
  for (int w = 0; w < words; ++w) {
    const int64_t start = t;
    for (int64_t f = 0; f < word_frames; f += 10) {
      s.phones.push_back(f % 20 == 0 ? "B" : "AH0");
      s.durations.push_back(std::min<int64_t>(10, word_frames - f));
      t += std::min<int64_t>(10, word_frames - f);
    }
    s.words.push_back({"w" + std::to_string(w), start, t});
    s.phones.push_back("sil");
    s.durations.push_back(5);
    t += 5;
  }
  s.weights = torch::arange(t, torch::kFloat).unsqueeze(1).repeat({1, 52});
  return s;
}

TEST(Chunk, SplitsAtWordBoundariesAsManyWordsAsFit) {
  const Sample s = chunk_fixture(9, 40);  // 5 + 9 * 45 = 410 frames
  ASSERT_EQ(s.num_frames(), 410);
  std::vector<PhoneSplitWord> split;
  const auto chunks = chunk_sample(s, 150, &split);
  EXPECT_TRUE(split.empty());
  int64_t total = 0, start = 0, words = 0;
  for (size_t i = 0; i < chunks.size(); ++i) {
    const Sample& c = chunks[i];
    EXPECT_EQ(c.chunk, static_cast<int64_t>(i));
    EXPECT_LE(c.num_frames(), 150);
    int64_t d = 0;
    for (int64_t x : c.durations) d += x;
    EXPECT_EQ(d, c.num_frames());
    EXPECT_EQ(c.phones.size(), c.durations.size());
    // Motion is the right slice.
    EXPECT_EQ(c.weights[0][0].item<float>(), static_cast<float>(start));
    for (const auto& w : c.words) {
      EXPECT_GE(w.start, 0);
      EXPECT_LE(w.end, c.num_frames());
      EXPECT_EQ(w.end - w.start, 40) << "word " << w.text << " was cut";
    }
    words += static_cast<int64_t>(c.words.size());
    total += c.num_frames();
    start += c.num_frames();
  }
  EXPECT_EQ(total, 410);
  EXPECT_EQ(words, 9);
  // Greedy: 3 words (5 + 3*45 = 140) fit the first chunk, a 4th (185) does not.
  ASSERT_GE(chunks.size(), 3u);
  EXPECT_EQ(chunks[0].words.size(), 3u);
  EXPECT_EQ(chunks[0].num_frames(), 140);
  // Short samples are not split.
  EXPECT_EQ(chunk_sample(chunk_fixture(2, 40), 150).size(), 1u);
}

TEST(Chunk, LongWordSplitAtPhoneBoundariesAndReported) {
  const Sample s = chunk_fixture(1, 200);  // 5 + 200 + 5 = 210 frames; the word alone exceeds 150
  std::vector<PhoneSplitWord> split;
  const auto chunks = chunk_sample(s, 150, &split);
  ASSERT_EQ(chunks.size(), 2u);
  EXPECT_EQ(chunks[0].num_frames(), 145);  // last phone boundary <= 150: 5 + 14 * 10
  EXPECT_EQ(chunks[1].num_frames(), 65);
  ASSERT_EQ(split.size(), 1u);
  EXPECT_EQ(split[0].word, "w0");
  EXPECT_EQ(split[0].frames, 200);
  // The cut word appears (clipped) in both chunks.
  ASSERT_EQ(chunks[0].words.size(), 1u);
  ASSERT_EQ(chunks[1].words.size(), 1u);
  EXPECT_EQ(chunks[0].words[0].end, 145);
  EXPECT_EQ(chunks[1].words[0].start, 0);
  EXPECT_EQ(chunks[1].words[0].end, 60);
  // A single phone longer than the limit is cut at frames; no phones at all: every max_frames.
  Sample one;
  one.utterance = "S/one";
  one.phones = {"AA1"};
  one.durations = {400};
  one.words = {{"ah", 0, 400}};
  one.weights = torch::zeros({400, 52});
  const auto c1 = chunk_sample(one, 150);
  ASSERT_EQ(c1.size(), 3u);
  EXPECT_EQ(c1[0].durations, (std::vector<int64_t>{150}));
  EXPECT_EQ(c1[2].durations, (std::vector<int64_t>{100}));
  Sample bare;
  bare.deltas = torch::zeros({320, 6});
  const auto c2 = chunk_sample(bare, 150);
  ASSERT_EQ(c2.size(), 3u);
  EXPECT_EQ(c2[2].num_frames(), 20);
}

// --------------------------------------------------------------------------------------------
// Splits

TEST(Splits, DeterministicRatiosAndSentenceDisjoint) {
  std::vector<std::string> keys;
  for (int i = 0; i < 200; ++i) keys.push_back("sentence number " + std::to_string(i % 100));  // each twice
  const auto a = assign_splits(keys, {0.85, 0.075, 0.075}, 0);
  const auto b = assign_splits(keys, {0.85, 0.075, 0.075}, 0);
  const auto c = assign_splits(keys, {0.85, 0.075, 0.075}, 1);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  ASSERT_EQ(a.size(), 100u);
  int counts[3] = {0, 0, 0};
  for (const auto& [k, s] : a) ++counts[static_cast<int>(s)];
  EXPECT_EQ(counts[1], 8);  // round(7.5)
  EXPECT_EQ(counts[2], 8);
  EXPECT_EQ(counts[0], 84);
  // Tiny corpora still get a val and a test sentence.
  const auto t = assign_splits({"a", "b", "c", "d"}, {0.85, 0.075, 0.075}, 0);
  int tc[3] = {0, 0, 0};
  for (const auto& [k, s] : t) ++tc[static_cast<int>(s)];
  EXPECT_EQ(tc[0], 2);
  EXPECT_EQ(tc[1], 1);
  EXPECT_EQ(tc[2], 1);
}

TEST(Splits, SplitFileYamlAndText) {
  auto y = parse_split_file("train: [S01/a, b]\nval:\n  - Hello world\ntest: []\n", "s.yaml");
  EXPECT_EQ(y.at("S01/a"), Split::kTrain);
  EXPECT_EQ(y.at("b"), Split::kTrain);
  EXPECT_EQ(y.at("Hello world"), Split::kVal);
  auto t = parse_split_file("# comment\ntrain a\nval  b c\n\ntest\td\n", "s.txt");
  EXPECT_EQ(t.at("a"), Split::kTrain);
  EXPECT_EQ(t.at("b c"), Split::kVal);
  EXPECT_EQ(t.at("d"), Split::kTest);
  PN_EXPECT_THROW_WITH(parse_split_file("train a\nholdout b\n", "s.txt"), FormatError,
                       "s.txt:2: unknown split 'holdout'");
  PN_EXPECT_THROW_WITH(parse_split_file("train a\ntest a\n", "s.txt"), FormatError,
                       "s.txt:2: 'a' is listed in both train and test");
  PN_EXPECT_THROW_WITH(parse_split_file("train: [a]\nextra: [b]\n", "s.yaml"), FormatError,
                       "s.yaml:2: unknown split 'extra'");
  PN_EXPECT_THROW_WITH(parse_split_file("lonely\n", "s.txt"), FormatError,
                       "s.txt:1: expected 'train|val|test KEY'");
}

// --------------------------------------------------------------------------------------------
// ARKit corpora

TEST(ArkitCorpus, LiveLinkFaceFixtureConvertsTo30Fps) {
  // Hand-written 63-column export: 30 rows sampled at 30 Hz on a 60 fps timecode (FF += 2).
  const std::string root = test::test_data("corpus/llf");
  const std::string csv = root + "/subjects/A01/hello.csv";
  const LlfTake take = read_llf_csv(csv);
  EXPECT_EQ(take.fps, 30);
  EXPECT_EQ(take.weights.size(0), 30);
  PreparedCorpus pc = build_corpus(arkit_config(root));
  ASSERT_EQ(pc.samples.size(), 1u);
  const Sample& s = pc.samples[0];
  EXPECT_EQ(pc.subjects, (std::vector<std::string>{"A01"}));
  EXPECT_EQ(s.utterance, "A01/hello");
  EXPECT_EQ(s.text, "hello world");
  EXPECT_EQ(s.num_frames(), 30);  // round(1.0 s * 30)
  EXPECT_EQ(s.phones,
            (std::vector<std::string>{"sil", "HH", "AH0", "L", "OW1", "W", "ER1", "L", "D", "sil"}));
  EXPECT_EQ(s.durations, (std::vector<int64_t>{3, 2, 3, 2, 3, 4, 4, 3, 3, 3}));
  ASSERT_EQ(s.words.size(), 2u);
  EXPECT_EQ(s.words[0].text, "hello");
  EXPECT_EQ(s.words[0].start, 3);
  EXPECT_EQ(s.words[0].end, 13);
  EXPECT_EQ(s.words[1].end, 27);
  const int jaw = arkit_index("jawOpen"), ml = arkit_index("mouthLeft"), mr = arkit_index("mouthRight");
  for (int64_t t = 0; t < 30; ++t) EXPECT_NEAR(s.weights[t][jaw].item<double>(), 0.02 * t, 1e-6) << t;
  EXPECT_NEAR(s.weights[5][ml].item<double>(), 0.1, 1e-6);
  EXPECT_NEAR(s.weights[5][mr].item<double>(), 0.0, 1e-6);
  DataConfig swapped = arkit_config(root);
  swapped.swap_jaw_mouth_lr = true;
  PreparedCorpus ps = build_corpus(swapped);
  EXPECT_NEAR(ps.samples[0].weights[5][mr].item<double>(), 0.1, 1e-6);
}

TEST(ArkitCorpus, InspectReportsSubjectsUtterancesAndFrames) {
  const nlohmann::json j = inspect_corpus_json(test::test_data("corpus/llf"));
  EXPECT_EQ(j["kind"], "corpus");
  EXPECT_EQ(j["format"], "arkit");
  EXPECT_EQ(j["utterances"], 1);
  EXPECT_EQ(j["subjects"]["A01"], 1);
  EXPECT_EQ(j["frames"], 30);
  EXPECT_EQ(j["subject_frames"]["A01"], 30);
  EXPECT_TRUE(j["problems"].empty()) << j.dump();
}

TEST(ArkitCorpus, SixtyFpsTakesResampleAndTolerance) {
  TempDir dir("corpus60");
  // 1.3 s alignment = 39 frames; the 60 fps take has 78 rows (+2 rows = 1 frame: within tolerance).
  write_arkit_utt(dir.path(), "S01", "u1", sentence_spec({"bad", "dad", "cab"}), "Bad dad, cab!", 60, 2);
  PreparedCorpus pc = build_corpus(arkit_config(dir.path().string()));
  ASSERT_EQ(pc.samples.size(), 1u);
  const Sample& s = pc.samples[0];
  EXPECT_EQ(s.num_frames(), 39);
  const torch::Tensor src = pattern_weights(80);
  for (int64_t t : {0, 1, 17, 38}) EXPECT_TRUE(torch::allclose(s.weights[t], src[2 * t], 1e-5, 1e-6)) << t;
  EXPECT_EQ(s.text, "bad dad cab");
  EXPECT_EQ(pc.source_frames, 39);
}

TEST(ArkitCorpus, BadInputReportsEveryUtterance) {
  TempDir dir("corpusbad");
  const fs::path r = dir.path();
  const auto spec = sentence_spec({"bad", "dad"});
  write_arkit_utt(r, "S01", "ok", spec, "bad dad");
  write_arkit_utt(r, "S01", "no_grid", spec, "bad dad", 60, 0, /*csv=*/true, /*tg=*/false);
  write_arkit_utt(r, "S01", "no_take", spec, "bad dad", 60, 0, /*csv=*/false, /*tg=*/true);
  write_arkit_utt(r, "S01", "wrong_text", spec, "bad cab");
  write_arkit_utt(r, "S01", "too_long", spec, "bad dad", 60, 20);  // 10 frames more than the alignment
  fs::create_directories(r / "subjects" / "S02");                  // a subject without utterances
  DataConfig d = arkit_config(r.string());
  try {
    build_corpus(d);
    ADD_FAILURE() << "expected a DataError";
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("5 bad utterance(s) or subject(s)"), std::string::npos) << m;
    EXPECT_NE(m.find("no_grid.csv: missing TextGrid 'no_grid.TextGrid'"), std::string::npos) << m;
    EXPECT_NE(m.find("no_take.TextGrid: TextGrid without a matching .csv take"), std::string::npos) << m;
    EXPECT_NE(m.find("wrong_text.txt: transcript 'bad cab' disagrees with the TextGrid words 'bad dad'"),
              std::string::npos)
        << m;
    EXPECT_NE(m.find("too_long.csv: 74 frames at 60 fps give 37 frames at 30 fps but the alignment"),
              std::string::npos)
        << m;
    EXPECT_NE(m.find("covers 27"), std::string::npos) << m;
    EXPECT_NE(m.find("subject 'S02' has no utterances"), std::string::npos) << m;
    EXPECT_NE(m.find("skip_invalid"), std::string::npos) << m;
  }
  // A looser tolerance accepts the long take.
  d.frame_tolerance = 10;
  d.skip_invalid = true;
  PreparedCorpus loose = build_corpus(d);
  EXPECT_EQ(loose.utterances, 2);
  EXPECT_EQ(loose.skipped.size(), 4u);
  d.frame_tolerance = 3;
  PreparedCorpus pc = build_corpus(d);
  EXPECT_EQ(pc.utterances, 1);
  EXPECT_EQ(pc.skipped.size(), 5u);
  EXPECT_EQ(corpus_summary_json(pc)["skipped"], 5);
  EXPECT_EQ(pc.subjects, (std::vector<std::string>{"S01"}));
  // Subjects filter: an unknown subject is reported, never ignored.
  d.skip_invalid = false;
  d.subjects = {"S01", "S09"};
  PN_EXPECT_THROW_WITH(build_corpus(d), DataError, "subject 'S09' listed in data.subjects not found");
}

TEST(ArkitCorpus, MultiSubjectSplitsAreSentenceDisjoint) {
  TempDir dir("corpusmulti");
  const std::vector<std::vector<std::string>> sentences = {{"bad"}, {"dad"}, {"cab"}, {"bob"}, {"dab"},
                                                           {"bud"}, {"cud"}, {"dub"}, {"bid"}, {"kid"}};
  for (const char* subj : {"S01", "S02", "S03"})
    for (size_t i = 0; i < sentences.size(); ++i)
      write_arkit_utt(dir.path(), subj, "u" + std::to_string(i), sentence_spec(sentences[i]),
                      sentences[i][0]);
  DataConfig d = arkit_config(dir.path().string());
  d.split_ratios = {0.6, 0.2, 0.2};
  PreparedCorpus pc = build_corpus(d);
  EXPECT_EQ(pc.utterances, 30);
  EXPECT_EQ(pc.subjects.size(), 3u);
  std::map<std::string, std::set<Split>> by_text;
  for (size_t i = 0; i < pc.samples.size(); ++i) by_text[pc.samples[i].text].insert(pc.splits[i]);
  for (const auto& [t, s] : by_text) EXPECT_EQ(s.size(), 1u) << t;
  const auto j = corpus_summary_json(pc);
  EXPECT_EQ(j["splits"]["train"]["sentences"], 6);
  EXPECT_EQ(j["splits"]["val"]["sentences"], 2);
  EXPECT_EQ(j["splits"]["test"]["utterances"], 6);
  EXPECT_EQ(j["per_subject"]["S02"]["train"], 6);
  // An explicit split file by utterance stem; a file that splits one sentence is rejected.
  const std::string sf = dir.file("splits.txt");
  std::string text;
  for (size_t i = 0; i < sentences.size(); ++i)
    text += std::string(i < 8 ? "train" : "test") + " u" + std::to_string(i) + "\n";
  write_file(sf, text);
  d.split_file = sf;
  PreparedCorpus f = build_corpus(d);
  EXPECT_EQ(f.indices(Split::kTest).size(), 6u);
  EXPECT_EQ(f.indices(Split::kVal).size(), 0u);
  write_file(sf, text + "val S02/u0\n");
  PN_EXPECT_THROW_WITH(build_corpus(d), DataError, "splits must be disjoint in sentences");
  write_file(sf, "train u0\n");
  PN_EXPECT_THROW_WITH(build_corpus(d), DataError, "utterance(s) not listed");
}

// --------------------------------------------------------------------------------------------
// Cache

TEST(Cache, RoundTripAndInvalidation) {
  TempDir dir("corpuscache");
  const fs::path root = dir.path() / "corpus";
  for (int i = 0; i < 3; ++i)
    write_arkit_utt(root, "S01", "u" + std::to_string(i), sentence_spec({"bad", "dad", "cab", "bob", "dab"}),
                    "Bad, dad; cab bob dab.");
  DataConfig d = arkit_config(root.string());
  d.max_frames = 20;  // force chunking
  const std::string cache = dir.file("cache/corpus.pncache");
  PrepareResult a = prepare_corpus(d, cache);
  EXPECT_FALSE(a.from_cache);
  ASSERT_TRUE(fs::exists(cache));
  PrepareResult b = prepare_corpus(d, cache);
  EXPECT_TRUE(b.from_cache);
  ASSERT_EQ(a.corpus.samples.size(), b.corpus.samples.size());
  ASSERT_GT(a.corpus.samples.size(), 3u);
  int64_t frames = 0;
  for (size_t i = 0; i < a.corpus.samples.size(); ++i) {
    const Sample &x = a.corpus.samples[i], &y = b.corpus.samples[i];
    EXPECT_EQ(x.utterance, y.utterance);
    EXPECT_EQ(x.chunk, y.chunk);
    EXPECT_EQ(x.subject, y.subject);
    EXPECT_EQ(x.text, y.text);
    EXPECT_EQ(x.phones, y.phones);
    EXPECT_EQ(x.durations, y.durations);
    ASSERT_EQ(x.words.size(), y.words.size());
    for (size_t k = 0; k < x.words.size(); ++k) {
      EXPECT_EQ(x.words[k].text, y.words[k].text);
      EXPECT_EQ(x.words[k].start, y.words[k].start);
      EXPECT_EQ(x.words[k].end, y.words[k].end);
    }
    EXPECT_TRUE(torch::equal(x.weights, y.weights));
    EXPECT_EQ(a.corpus.splits[i], b.corpus.splits[i]);
    frames += y.num_frames();
  }
  EXPECT_EQ(frames, b.corpus.source_frames);  // sum of chunk frames = resampled total
  EXPECT_EQ(corpus_summary_json(a.corpus), corpus_summary_json(b.corpus));
  // Invalidation: mtime, size, config key.
  const fs::path csv = root / "subjects/S01/u1.csv";
  fs::last_write_time(csv, fs::last_write_time(csv) + std::chrono::seconds(5));
  EXPECT_FALSE(prepare_corpus(d, cache).from_cache);
  EXPECT_TRUE(prepare_corpus(d, cache).from_cache);
  write_file((root / "subjects/S01/u2.txt").string(), "bad dad cab bob dab \n");  // size changes
  EXPECT_FALSE(prepare_corpus(d, cache).from_cache);
  d.max_frames = 25;
  EXPECT_FALSE(prepare_corpus(d, cache).from_cache);
  EXPECT_TRUE(prepare_corpus(d, cache).from_cache);
  d.split_seed = 3;
  EXPECT_FALSE(prepare_corpus(d, cache).from_cache);
  // A new utterance invalidates too.
  write_arkit_utt(root, "S01", "u9", sentence_spec({"bad"}), "bad");
  PrepareResult c = prepare_corpus(d, cache);
  EXPECT_FALSE(c.from_cache);
  EXPECT_EQ(c.corpus.utterances, 4);
  // Corrupt bytes are named.
  std::string bytes = test::read_file(cache);
  PN_EXPECT_THROW_WITH(parse_corpus_cache("nonsense-nonsense-nonsense", "x.pncache"), FormatError,
                       "x.pncache@0: not a phonemenet corpus cache");
  PN_EXPECT_THROW_WITH(parse_corpus_cache(bytes.substr(0, bytes.size() - 8), "t.pncache"), FormatError,
                       "runs past the end of the file");
  EXPECT_EQ(corpus_cache_path(d, "runs/x"), (fs::path("runs/x") / "cache" / "corpus.pncache").string());
  // Content: motion overwritten in place (NaN, 1e30) keeps the fingerprint but fails the checksum;
  // prepare rebuilds it from the corpus and says why, and the rebuilt cache is clean again.
  ASSERT_TRUE(prepare_corpus(d, cache).from_cache);
  for (const float bad : {std::numeric_limits<float>::quiet_NaN(), 1e30F}) {
    std::string raw = test::read_file(cache);
    std::memcpy(raw.data() + raw.size() - 8, &bad, sizeof bad);  // a motion value near the end
    test::write_file(cache, raw);
    PN_EXPECT_THROW_WITH(parse_corpus_cache(raw, "c.pncache"), FormatError, "content checksum mismatch");
    const PrepareResult r = prepare_corpus(d, cache);
    EXPECT_FALSE(r.from_cache);
    EXPECT_NE(r.rebuilt_because.find("content checksum mismatch"), std::string::npos) << r.rebuilt_because;
    const PrepareResult again = prepare_corpus(d, cache);
    EXPECT_TRUE(again.from_cache);
    EXPECT_TRUE(again.rebuilt_because.empty());
    EXPECT_TRUE(torch::isfinite(again.corpus.samples.back().weights).all().item<bool>());
  }
}

// --------------------------------------------------------------------------------------------
// Mesh corpora

// A tetrahedron, the smallest closed mesh:
//
//          3
//         /|\          v0 = (0, 0, 0)   v1 = (1, 0, 0)
//        / | \         v2 = (0, 1, 0)   v3 = (0, 0, 1)
//       0--|--1
//        \ | /         vertex 0 moves up by 0.01 per source frame (60 fps)
//         \|/
//          2
torch::Tensor tetra() {
  return torch::tensor({0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f}).view({4, 3});
}
torch::Tensor tetra_faces() {
  return torch::tensor({0, 2, 1, 0, 1, 3, 1, 2, 3, 0, 3, 2}, torch::kLong).view({4, 3});
}

TEST(MeshCorpus, SingleSubjectFramesToMaskedDeltas) {
  TempDir dir("corpusmesh");
  const fs::path r = dir.path();
  write_mesh((r / "neutral.obj").string(), tetra(), tetra_faces());
  write_file((r / "corpus.yaml").string(), "format: meshes\nfps: 60\nsubject: tetra\n");
  // 12 frames at 60 fps = 0.2 s -> 6 frames at 30 fps; alignment "hi" of 0.2 s.
  torch::Tensor frames = tetra().unsqueeze(0).repeat({12, 1, 1});
  for (int64_t f = 0; f < 12; ++f) frames[f][0][1] = 0.01f * f;
  write_mesh_sequence((r / "hi").string(), frames, tetra_faces());
  write_textgrid((r / "hi.TextGrid").string(),
                 make_textgrid({{"", {{"", 0.1}}}, {"hi", {{"HH", 0.05}, {"AY1", 0.05}}}}));
  // Second utterance as one .npy [F, V, 3].
  write_npy((r / "oh.npy").string(), frames);
  write_textgrid((r / "oh.TextGrid").string(), make_textgrid({{"oh", {{"OW1", 0.2}}}}));
  DataConfig d;
  d.root = r.string();
  d.format = "meshes";
  VertexLayout layout{4, torch::tensor({0, 2}, torch::kLong)};
  PreparedCorpus pc = build_corpus(d, layout);
  EXPECT_EQ(pc.motion_kind, "deltas");
  EXPECT_EQ(pc.subjects, (std::vector<std::string>{"tetra"}));
  ASSERT_EQ(pc.samples.size(), 2u);
  for (const Sample& s : pc.samples) {
    ASSERT_EQ(s.deltas.sizes(), (torch::IntArrayRef{6, 6}));
    for (int64_t t = 0; t < 6; ++t) {
      EXPECT_NEAR(s.deltas[t][1].item<double>(), 0.02 * t, 1e-6);  // vertex 0, y
      EXPECT_NEAR(s.deltas[t].abs().sum().item<double>(), 0.02 * t, 1e-6);
    }
  }
  EXPECT_EQ(pc.samples[0].utterance, "tetra/hi");
  EXPECT_EQ(pc.samples[0].phones, (std::vector<std::string>{"sil", "HH", "AY1"}));
  // A rig of another vertex count is reported per utterance.
  PN_EXPECT_THROW_WITH(build_corpus(d, VertexLayout{5, {}}), DataError, "4 vertices but the rig");
  // source_fps is required for mesh corpora.
  write_file((r / "corpus.yaml").string(), "format: meshes\n");
  PN_EXPECT_THROW_WITH(build_corpus(d, layout), DataError, "the source frame rate is unknown");
  d.source_fps = 60;
  EXPECT_EQ(build_corpus(d, layout).samples.size(), 2u);
  // A frame with a different vertex count.
  write_mesh((r / "hi" / "frame_00003.obj").string(), torch::zeros({5, 3}), {});
  PN_EXPECT_THROW_WITH(build_corpus(d, layout), DataError, "frame_00003.obj: frame has 5 vertices");
}

// Real mesh captures drop frames and lose tracking: a missing frame number in a PLY folder and a
// NaN frame in an .npy are interpolated from their neighbours and counted (dropped_frames,
// nonfinite_frames); data.strict refuses them; a gap longer than data.max_gap_frames is an error.
TEST(MeshCorpus, DroppedAndNonFiniteFramesAreInterpolatedAndCounted) {
  TempDir dir("corpusmesh_rep");
  const fs::path r = dir.path();
  write_mesh((r / "neutral.obj").string(), tetra(), tetra_faces());
  write_file((r / "corpus.yaml").string(), "format: meshes\nfps: 60\nsubject: tetra\ncomplete: true\n");
  torch::Tensor frames = tetra().unsqueeze(0).repeat({12, 1, 1});
  for (int64_t f = 0; f < 12; ++f) frames[f][0][1] = 0.01f * f;
  write_mesh_sequence((r / "hi").string(), frames, tetra_faces(), "ply");
  fs::remove(r / "hi" / "frame_00005.ply");  // dropped by the capture
  write_textgrid((r / "hi.TextGrid").string(),
                 make_textgrid({{"", {{"", 0.1}}}, {"hi", {{"HH", 0.05}, {"AY1", 0.05}}}}));
  torch::Tensor lost = frames.clone();
  lost[7][2][0] = std::numeric_limits<float>::quiet_NaN();  // tracking loss in one frame
  write_npy((r / "oh.npy").string(), lost);
  write_textgrid((r / "oh.TextGrid").string(), make_textgrid({{"oh", {{"OW1", 0.2}}}}));
  DataConfig d;
  d.root = r.string();
  d.format = "meshes";
  const corpus_detail::VertexFrames hi = corpus_detail::read_vertex_frames((r / "hi").string());
  EXPECT_EQ(hi.missing, (std::vector<int64_t>{5}));
  ASSERT_EQ(hi.frames.size(0), 12);
  EXPECT_NEAR(hi.frames[5][0][1].item<float>(), 0.05F, 1e-6);  // the linear motion, restored
  const corpus_detail::VertexFrames oh = corpus_detail::read_vertex_frames((r / "oh.npy").string());
  EXPECT_EQ(oh.nonfinite, (std::vector<int64_t>{7}));
  EXPECT_TRUE(torch::allclose(oh.frames, frames));
  const PreparedCorpus pc = build_corpus(d, VertexLayout{4, {}});
  ASSERT_EQ(pc.samples.size(), 2u);
  for (const Sample& s : pc.samples) EXPECT_TRUE(torch::isfinite(s.deltas).all().item<bool>());
  const nlohmann::json summary = corpus_summary_json(pc);
  EXPECT_EQ(summary["repairs"]["takes_repaired"], 2) << summary.dump();
  EXPECT_EQ(summary["repairs"]["dropped_frames"], 1) << summary.dump();
  d.strict = true;
  PN_EXPECT_THROW_WITH(build_corpus(d, VertexLayout{4, {}}), DataError, "1 missing frame number(s) (5)");
  d.strict = false;
  for (const char* f : {"frame_00006.ply", "frame_00007.ply", "frame_00008.ply", "frame_00009.ply",
                        "frame_00010.ply", "frame_00011.ply"})
    ASSERT_TRUE(fs::remove(r / "hi" / f)) << f;
  write_mesh((r / "hi" / "frame_00011.ply").string(), frames[11], tetra_faces());
  PN_EXPECT_THROW_WITH(build_corpus(d, VertexLayout{4, {}}), DataError, "more than data.max_gap_frames = 5");
  // Frames kept from a halved rate (0, 2, 4, ...) are a sequence of step 2, not a drop every other
  // frame; digits that repeat (frame_7_v2 ...) are not frame numbers: name order, no repair.
  const fs::path half = r / "half";
  fs::create_directories(half);
  for (int f = 0; f < 12; f += 2)
    write_mesh((half / ("frame_" + std::to_string(100 + f) + ".ply")).string(), frames[f], tetra_faces());
  const corpus_detail::VertexFrames hv = corpus_detail::read_vertex_frames(half.string());
  EXPECT_TRUE(hv.missing.empty());
  EXPECT_EQ(hv.frames.size(0), 6);
  const fs::path lod = r / "lod";
  fs::create_directories(lod);
  for (const char* n : {"a_v2.ply", "b_v2.ply", "c_v2.ply"})
    write_mesh((lod / n).string(), frames[0], tetra_faces());
  EXPECT_EQ(corpus_detail::read_vertex_frames(lod.string()).frames.size(0), 3);
  // A corpus whose writer did not finish is refused, naming the line.
  write_file((r / "corpus.yaml").string(), "format: meshes\nfps: 60\ncomplete: false\n");
  PN_EXPECT_THROW_WITH(index_corpus(d), DataError, "corpus.yaml:3: complete: false");
}

TEST(VocasetCorpus, NpyVerticesMinusTemplateEverySecondFrame) {
  TempDir dir("corpusvoca");
  const fs::path r = dir.path();
  fs::create_directories(r / "vertices_npy");
  fs::create_directories(r / "templates");
  const std::vector<std::string> subjects{"FaceTalk_170725_00137_TA", "FaceTalk_170728_03272_TA"};
  for (size_t k = 0; k < subjects.size(); ++k) {
    const torch::Tensor tpl = torch::full({3, 3}, static_cast<float>(k));
    write_npy((r / "templates" / (subjects[k] + ".npy")).string(), tpl);
    for (int sent = 1; sent <= 3; ++sent) {
      // 9 frames at 60 fps [F, V*3]: frame f = template + f.
      torch::Tensor v = tpl.reshape({1, 9}) + torch::arange(9, torch::kFloat).unsqueeze(1);
      write_npy((r / "vertices_npy" / (subjects[k] + "_sentence0" + std::to_string(sent) + ".npy")).string(),
                v);
    }
  }
  DataConfig d;
  d.root = r.string();
  d.format = "vocaset";
  d.split_ratios = {0.34, 0.33, 0.33};
  PreparedCorpus pc = build_corpus(d);
  EXPECT_EQ(pc.subjects, subjects);
  ASSERT_EQ(pc.samples.size(), 6u);
  for (const Sample& s : pc.samples) {
    ASSERT_EQ(s.deltas.sizes(), (torch::IntArrayRef{5, 9}));  // [::2] of 9 frames
    for (int64_t t = 0; t < 5; ++t) EXPECT_EQ(s.deltas[t][4].item<float>(), 2.0f * t);
    EXPECT_TRUE(s.phones.empty());
  }
  // The same sentence of both subjects lands in one split; each split has one sentence.
  std::map<std::string, std::set<Split>> by_sentence;
  for (size_t i = 0; i < pc.samples.size(); ++i)
    by_sentence[pc.samples[i].utterance.substr(pc.samples[i].utterance.find('/'))].insert(pc.splits[i]);
  EXPECT_EQ(by_sentence.size(), 3u);
  for (const auto& [k, s] : by_sentence) EXPECT_EQ(s.size(), 1u) << k;
  // Vertex count mismatch with the template.
  write_npy((r / "vertices_npy" / (subjects[0] + "_sentence09.npy")).string(), torch::zeros({4, 12}));
  PN_EXPECT_THROW_WITH(build_corpus(d), DataError, "4 vertices per frame but the template");
  // BIWI-style 25 fps via source_fps: 10 frames at 25 fps -> 12 frames at 30 fps.
  fs::remove(r / "vertices_npy" / (subjects[0] + "_sentence09.npy"));
  d.source_fps = 25;
  EXPECT_EQ(build_corpus(d).samples[0].num_frames(), resampled_frame_count(9, 25, 30));
  nlohmann::json j = inspect_corpus_json(r.string());
  EXPECT_EQ(j["format"], "vocaset");
  EXPECT_EQ(j["utterances"], 6);
  EXPECT_EQ(j["subjects"][subjects[1]], 3);
}

// --------------------------------------------------------------------------------------------
// Command line and inspect

TEST(PrepareCommand, PrintsJsonSummaryAndUsesCache) {
  TempDir dir("corpuscli");
  const fs::path root = dir.path() / "corpus";
  for (int i = 0; i < 4; ++i)
    write_arkit_utt(root, i < 2 ? "S01" : "S02", "u" + std::to_string(i % 2),
                    sentence_spec({i % 2 ? "bad" : "dad"}), i % 2 ? "bad" : "dad");
  const std::string cfg = dir.file("exp.yaml");
  write_file(cfg,
             "data:\n  root: " + root.string() + "\n  format: arkit\nrun:\n  dir: " + dir.file("run") + "\n");
  test::CliResult r =
      test::run_cli({"data", "prepare", "--config", cfg, "--set", "data.split_ratios=[0.5,0.5,0]"});
  ASSERT_EQ(r.code, 0) << r.err;
  nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["utterances"], 4);
  EXPECT_EQ(j["from_cache"], false);
  EXPECT_EQ(j["splits"]["train"]["utterances"], 2);
  EXPECT_EQ(j["splits"]["val"]["utterances"], 2);
  EXPECT_TRUE(fs::exists(dir.file("run/cache/corpus.pncache")));
  r = test::run_cli({"data", "prepare", "--config", cfg, "--set", "data.split_ratios=[0.5,0.5,0]"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["from_cache"], true);
  r = test::run_cli({"data", "prepare", "--config", cfg, "--set", "data.frame_tolerans=1"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("did you mean 'frame_tolerance'"), std::string::npos) << r.err;
  nlohmann::json ins = inspect_corpus_json(root.string());
  EXPECT_EQ(ins["format"], "arkit");
  EXPECT_EQ(ins["subjects"]["S02"], 2);
  EXPECT_TRUE(ins["problems"].empty());
}

// --------------------------------------------------------------------------------------------
// torch::data

TEST(TorchDataset, EpochOrderIsAPureFunctionOfSeedAndEpoch) {
  EXPECT_EQ(epoch_order(50, 7, 3), epoch_order(50, 7, 3));
  EXPECT_NE(epoch_order(50, 7, 3), epoch_order(50, 7, 4));
  EXPECT_NE(epoch_order(50, 7, 3), epoch_order(50, 8, 3));
  auto o = epoch_order(50, 7, 3);
  std::sort(o.begin(), o.end());
  for (size_t i = 0; i < o.size(); ++i) EXPECT_EQ(o[i], i);
  EXPECT_EQ(epoch_order(5, 7, 3, false), (std::vector<size_t>{0, 1, 2, 3, 4}));
  // Global torch RNG state does not matter.
  torch::manual_seed(123);
  auto a = epoch_order(20, 1, 0);
  torch::manual_seed(456);
  EXPECT_EQ(a, epoch_order(20, 1, 0));
}

TEST(TorchDataset, LoaderBatchesPadsAndRepeatsEpochs) {
  TempDir dir("corpustorch");
  const std::vector<std::vector<std::string>> sentences = {
      {"bad"}, {"dad", "cab"}, {"bob"}, {"dab", "bud", "cud"}};
  for (size_t i = 0; i < sentences.size(); ++i)
    for (const char* subj : {"S01", "S02"})
      write_arkit_utt(dir.path(), subj, "u" + std::to_string(i), sentence_spec(sentences[i]), "");
  DataConfig d = arkit_config(dir.path().string());
  d.split_ratios = {1, 0, 0};
  auto corpus = std::make_shared<const PreparedCorpus>(build_corpus(d));
  auto rig = std::make_shared<const BlendshapeRig>(BlendshapeRig::procedural());
  // Ids: position in a small table (the Tokenizer overload does the same with a real symbol table).
  const std::vector<std::string> table{"<pad>", "sil", "B", "AH0", "D"};
  auto encode = [table](const std::vector<std::string>& phones) {
    std::vector<int64_t> ids;
    for (const auto& p : phones) {
      auto it = std::find(table.begin(), table.end(), p);
      if (it == table.end()) throw DataError("unknown phone " + quote(p));
      ids.push_back(it - table.begin());
    }
    return ids;
  };
  CorpusDataset ds(corpus, Split::kTrain, rig, encode, 0);
  ASSERT_EQ(*ds.size(), 8u);
  EXPECT_EQ(ds.motion_dim(), rig->num_masked_vertices() * 3);
  CorpusBatch b = ds.get_batch({0, 3});
  const int64_t T = std::max(ds.sample(0).num_frames(), ds.sample(3).num_frames());
  ASSERT_EQ(b.motion.sizes(), (torch::IntArrayRef{2, T, ds.motion_dim()}));
  for (int k = 0; k < 2; ++k) {
    const Sample& s = ds.sample(k == 0 ? 0 : 3);
    EXPECT_EQ(b.frame_lengths[k].item<int64_t>(), s.num_frames());
    EXPECT_EQ(b.durations[k].sum().item<int64_t>(), s.num_frames());
    EXPECT_EQ(b.phone_mask[k].sum().item<int64_t>(), static_cast<int64_t>(s.phones.size()));
    EXPECT_EQ(b.frame_mask[k].sum().item<int64_t>(), s.num_frames());
    EXPECT_TRUE(
        torch::allclose(b.motion[k].narrow(0, 0, s.num_frames()), rig->deltas(s.weights), 1e-5, 1e-6));
    EXPECT_EQ(b.motion[k].narrow(0, s.num_frames(), T - s.num_frames()).abs().sum().item<float>(), 0.f);
    EXPECT_EQ(b.phone_ids[k][0].item<int64_t>(), 1);  // "sil"
    const int64_t S = b.phone_ids.size(1);
    if (static_cast<int64_t>(s.phones.size()) < S) {
      EXPECT_EQ(b.phone_ids[k][S - 1].item<int64_t>(), 0);
    }
  }
  // Two passes over a loader are epochs 0 and 1; another loader with the same seed repeats them,
  // with or without a worker thread.
  auto run = [&](size_t workers) {
    CorpusLoaderOptions lo;
    lo.batch_size = 3;
    lo.workers = workers;
    lo.seed = 42;
    auto loader = make_corpus_loader(ds, lo);
    std::vector<std::vector<int64_t>> epochs;
    for (int e = 0; e < 2; ++e) {
      std::vector<int64_t> order;
      for (CorpusBatch& batch : *loader)
        order.insert(order.end(), batch.indices.begin(), batch.indices.end());
      epochs.push_back(order);
    }
    return epochs;
  };
  const auto a = run(0);
  EXPECT_EQ(a, run(0));
  EXPECT_EQ(a, run(1));
  ASSERT_EQ(a[0].size(), 8u);
  EXPECT_NE(a[0], a[1]);
  std::vector<int64_t> want;
  for (size_t i : epoch_order(8, 42, 1)) want.push_back(corpus->indices(Split::kTrain)[i]);
  EXPECT_EQ(a[1], want);
  // A weights corpus needs a rig.
  PN_EXPECT_THROW_WITH(CorpusDataset(corpus, Split::kTrain, nullptr, encode, 0), DataError,
                       "a rig is needed");
  auto partial = [](const std::vector<std::string>& phones) {
    for (const auto& p : phones)
      if (p != "sil") throw DataError("unknown phone " + quote(p));
    return std::vector<int64_t>(phones.size(), 1);
  };
  PN_EXPECT_THROW_WITH(CorpusDataset(corpus, Split::kTrain, rig, partial, 0), DataError,
                       "(chunk 0): unknown phone 'B'");
}

// --------------------------------------------------------------------------------------------
// Synthetic corpus integration

TEST(SynthIntegration, TinyMultiAndSingleCorporaPrepare) {
  TempDir dir("corpussynth");
  synth::SynthOptions o;
  o.out = dir.file("multi");
  o.kind = synth::CorpusKind::kMulti;
  o.subjects = 2;
  o.sentences = 5;
  o.audio = false;
  o.progress = false;
  o.held_out_fraction = 0.4;
  const synth::SynthSummary sum = synth::synthesize_corpus(o);
  DataConfig d = arkit_config(o.out);
  d.split_file = o.out + "/splits.yaml";
  PreparedCorpus pc = prepare_corpus(d, dir.file("multi.pncache")).corpus;
  EXPECT_EQ(pc.utterances, sum.utterances);
  EXPECT_EQ(pc.subjects, (std::vector<std::string>{"S01", "S02"}));
  const auto j = corpus_summary_json(pc);
  EXPECT_EQ(j["splits"]["train"]["sentences"].get<int64_t>(), sum.train_sentences);
  EXPECT_EQ(j["splits"]["val"]["sentences"].get<int64_t>(), sum.val_sentences);
  EXPECT_EQ(j["splits"]["test"]["sentences"].get<int64_t>(), sum.test_sentences);
  EXPECT_EQ(j["splits"]["train"]["utterances"].get<int64_t>(), 2 * sum.train_sentences);
  int64_t frames = 0;
  std::map<std::string, std::set<Split>> by_text;
  for (size_t i = 0; i < pc.samples.size(); ++i) {
    frames += pc.samples[i].num_frames();
    EXPECT_LE(pc.samples[i].num_frames(), d.max_frames);
    by_text[pc.samples[i].text].insert(pc.splits[i]);
  }
  EXPECT_EQ(frames, pc.source_frames);
  EXPECT_GT(pc.source_frames, 0);
  for (const auto& [t, s] : by_text) EXPECT_EQ(s.size(), 1u) << t;
  // Ratio splits are sentence-disjoint too.
  d.split_file.clear();
  PreparedCorpus pr = build_corpus(d);
  by_text.clear();
  for (size_t i = 0; i < pr.samples.size(); ++i) by_text[pr.samples[i].text].insert(pr.splits[i]);
  for (const auto& [t, s] : by_text) EXPECT_EQ(s.size(), 1u) << t;

  synth::SynthOptions so = o;
  so.out = dir.file("single");
  so.kind = synth::CorpusKind::kSingle;
  so.subjects = 1;
  so.sentences = 2;
  const synth::SynthSummary ss = synth::synthesize_corpus(so);
  const BlendshapeRig rig = BlendshapeRig::procedural();
  DataConfig m;
  m.root = so.out;
  m.format = "meshes";
  m.split_file = so.out + "/splits.yaml";
  PreparedCorpus ps = build_corpus(m, VertexLayout{rig.num_vertices(), rig.mask()});
  EXPECT_EQ(ps.utterances, 2);
  EXPECT_EQ(ps.motion_kind, "deltas");
  ASSERT_FALSE(ps.samples.empty());
  EXPECT_EQ(ps.samples[0].deltas.size(1), rig.num_masked_vertices() * 3);
  EXPECT_GT(ss.frames, ps.source_frames);  // 60 fps takes, 30 fps samples
}

}  // namespace corpus_test
}  // namespace phonemenet
