// Synthetic COMOCAP-style corpus: articulation model, sentences, timing, files on disk, CLI.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <set>

#include "datasets/corpus.h"
#include "datasets/inspect.h"
#include "datasets/rig.h"
#include "datasets/synthetic/articulation.h"
#include "datasets/synthetic/corpus_writer.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/resources.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/textgrid.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/text/phones.h"
#include "tests/support.h"

namespace phonemenet {

namespace test_synthetic_detail {

namespace fs = std::filesystem;

int synth_shape(const char* name) {
  return arkit_index(name);
}

/// Linear time normalisation of weights [T, 52] to [length, 52].
torch::Tensor time_normalise(const torch::Tensor& w, int64_t length) {
  auto x = w.t().unsqueeze(0);  // [1, 52, T]
  auto y = torch::nn::functional::interpolate(x, torch::nn::functional::InterpolateFuncOptions()
                                                     .size(std::vector<int64_t>{length})
                                                     .mode(torch::kLinear)
                                                     .align_corners(true));
  return y.squeeze(0).t();
}

/// Mean |difference| after time normalisation, over the articulation channels (jaw, mouth, cheeks,
/// nose, tongue): the text-driven part. Blinks, gaze and brow events are drawn per take, as in real
/// captures, and are not what one-to-many is about.
double mean_abs_diff(const torch::Tensor& a, const torch::Tensor& b) {
  const torch::Tensor d = (time_normalise(a, 200) - time_normalise(b, 200)).abs();
  const int64_t jaw = arkit_index("jawForward"), mouth_end = arkit_index("mouthUpperUpRight") + 1;
  const int64_t cheek = arkit_index("cheekPuff");
  return torch::cat({d.slice(1, jaw, mouth_end), d.slice(1, cheek, kArkitCount)}, 1).mean().item<double>();
}

/// Relative path -> bytes of every file under dir.
std::map<std::string, std::string> tree(const fs::path& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) out[fs::relative(e.path(), dir).string()] = test::read_file(e.path().string());
  }
  return out;
}

synth::SynthOptions tiny_options(const std::string& out) {
  synth::SynthOptions o;
  o.out = out;
  o.subjects = 2;
  o.sentences = 3;
  o.seed = 7;
  o.progress = false;
  return o;
}

/// True when some frame inside [start, end) shows lip closure: the model's inner-lip gap (ICT scale,
/// checked against the rig in test_synthetic_lips.cpp) at most 1 mm, with the jaw raised.
bool closure_in(const torch::Tensor& w, double fps, double start, double end) {
  const torch::Tensor gap = synth::inner_lip_gap(w);
  auto a = w.accessor<float, 2>();
  for (int64_t f = 0; f < w.size(0); ++f) {
    double t = static_cast<double>(f) / fps;
    if (t < start - 1e-9 || t >= end) continue;
    if (gap[f].item<double>() <= 0.1 && a[f][synth_shape("jawOpen")] <= 0.12f &&
        a[f][synth_shape("mouthClose")] <= a[f][synth_shape("jawOpen")])
      return true;
  }
  return false;
}

/// One tiny corpus shared by the read-back tests (generated once).
const fs::path& tiny_corpus() {
  static test::TempDir dir("synth_tiny");
  static const fs::path p = [] {
    synth::synthesize_corpus(tiny_options(dir.file("corpus")));
    return dir.path() / "corpus";
  }();
  return p;
}

}  // namespace test_synthetic_detail

using test_synthetic_detail::synth_shape;

// ---------------------------------------------------------------------------------------------
// Viseme table and articulation model (hand-made phone sequences, no G2P)

TEST(SynthVisemes, DefaultTableHasEveryPhone) {
  const synth::VisemeTable& t = synth::default_viseme_table();
  EXPECT_EQ(t.rows().size(), 40u);
  for (const std::string& p : arpabet_phones()) EXPECT_NO_THROW(t.find(p)) << p;
  EXPECT_EQ(t.find("AH0").phone, "AH");
  EXPECT_EQ(t.find("").phone, "sil");
  // Jaw opening by vowel height.
  auto jaw = [&](const char* p) {
    return t.find(p).targets[0].weights[static_cast<size_t>(synth_shape("jawOpen"))];
  };
  EXPECT_GT(jaw("AA"), jaw("AE"));
  EXPECT_GT(jaw("AE"), jaw("AH"));
  EXPECT_GT(jaw("AH"), jaw("EH"));
  EXPECT_GT(jaw("EH"), jaw("IH"));
  EXPECT_GT(jaw("IH"), jaw("IY"));
  EXPECT_EQ(t.find("AW").targets.size(), 2u);  // diphthong
  // Bilabial closure is the model's (mouthClose with the jaw), not a table target.
  const auto& p = t.find("P").targets[0];
  EXPECT_FALSE(p.specified[static_cast<size_t>(synth_shape("mouthClose"))]);
  EXPECT_TRUE(p.specified[static_cast<size_t>(synth_shape("jawOpen"))]);
  // Per-shape dominance factors: consonants set the jaw weakly.
  EXPECT_FLOAT_EQ(t.find("T").targets[0].dominance[static_cast<size_t>(synth_shape("jawOpen"))], 0.25f);
  EXPECT_FLOAT_EQ(t.find("AA").targets[0].dominance[static_cast<size_t>(synth_shape("jawOpen"))], 1.0f);
}

TEST(SynthVisemes, BadTablesNameLineAndValue) {
  std::string good = std::string(resource("datasets/synthetic/visemes.tsv"));
  PN_EXPECT_THROW_WITH(synth::parse_viseme_table("XX 1 2 3 jawOpen=0.1\n", "v.tsv"), FormatError,
                       "v.tsv:1: unknown phone 'XX'");
  PN_EXPECT_THROW_WITH(synth::parse_viseme_table("AA 1 2 3 jawOpn=0.1\n", "v.tsv"), FormatError,
                       "unknown ARKit shape 'jawOpn'");
  PN_EXPECT_THROW_WITH(synth::parse_viseme_table("# c\nAA 1 2 3 jawOpen=1.5\n", "v.tsv"), FormatError,
                       "v.tsv:2: value of jawOpen must be in [0, 1]");
  PN_EXPECT_THROW_WITH(synth::parse_viseme_table("AA x 2 3 jawOpen=0.5\n", "v.tsv"), FormatError,
                       "dominance: expected a number, got 'x'");
  PN_EXPECT_THROW_WITH(synth::parse_viseme_table(good + "AA 1 2 3 jawOpen=0.5\n", "v.tsv"), FormatError,
                       "duplicate phone 'AA'");
  PN_EXPECT_THROW_WITH(synth::parse_viseme_table("AA 1 2 3 jawOpen=0.5\n", "v.tsv"), FormatError,
                       "no row for phone");
  PN_EXPECT_THROW_WITH(synth::parse_viseme_table("AA 1 2 3 jawOpen=0.5@0\n", "v.tsv"), FormatError,
                       "v.tsv:1: dominance factor of jawOpen must be > 0");
  PN_EXPECT_THROW_WITH(synth::parse_viseme_table("AA 1 2 3 jawOpen=0.5@x\n", "v.tsv"), FormatError,
                       "dominance factor of jawOpen: expected a number, got 'x'");
}

TEST(SynthArticulation, ClosureRoundingAndRange) {
  // "AA B AA UW sil": open, closed, open, rounded.
  std::vector<synth::TimedPhone> ph = {{"sil", 0, 0.2},     {"AA1", 0.2, 0.4},  {"B", 0.4, 0.45},
                                       {"AA1", 0.45, 0.65}, {"UW1", 0.65, 0.9}, {"sil", 0.9, 1.2}};
  synth::SubjectStyle style;
  const int64_t T = 72;
  torch::Tensor w = synth::articulate(ph, T, style, 1);
  ASSERT_EQ(w.sizes(), (std::vector<int64_t>{T, 52}));
  EXPECT_EQ(w.dtype(), torch::kFloat32);
  EXPECT_GE(w.min().item<float>(), 0.f);
  EXPECT_LE(w.max().item<float>(), 1.f);
  EXPECT_TRUE(test_synthetic_detail::closure_in(w, 60, 0.4, 0.45));
  // Open jaw in the middle of the first AA, rounded lips in UW.
  EXPECT_GT(w[18][synth_shape("jawOpen")].item<float>(), 0.2);
  EXPECT_GT(w[46][synth_shape("mouthPucker")].item<float>(), 0.25);
  // mouthClose never exceeds jawOpen.
  EXPECT_LE(
      (w.select(1, synth_shape("mouthClose")) - w.select(1, synth_shape("jawOpen"))).max().item<float>(),
      0.f);
  // Anticipation: rounding is on its way before the UW starts (t = 0.65 s = frame 39).
  EXPECT_GT(w[38][synth_shape("mouthPucker")].item<float>(),
            w[30][synth_shape("mouthPucker")].item<float>() + 0.05);
  // Deterministic; the noise seed matters.
  EXPECT_TRUE(torch::equal(w, synth::articulate(ph, T, style, 1)));
  EXPECT_FALSE(torch::equal(w, synth::articulate(ph, T, style, 2)));
  PN_EXPECT_THROW_WITH(synth::articulate({{"QQ", 0, 1}}, 10, style, 1), DataError, "'QQ'");
}

TEST(SynthArticulation, StylesDiffer) {
  synth::SubjectStyle a = synth::sample_subject_style("S01", 1);
  synth::SubjectStyle b = synth::sample_subject_style("S02", 2);
  EXPECT_NE(a.speaking_rate, b.speaking_rate);
  EXPECT_GE(a.speaking_rate, 0.82);
  EXPECT_LE(a.speaking_rate, 1.22);
  EXPECT_EQ(a.smile, synth::sample_subject_style("S01", 1).smile);
  EXPECT_EQ(a.blink_rate, std::round(a.blink_rate * 1e4) / 1e4);  // written exactly
}

// ---------------------------------------------------------------------------------------------
// Sentences, splits, timing

TEST(SynthSentences, DefaultCorpusCoversAllPhonesAndLengths) {
  std::vector<std::string> s = synth::corpus_sentences(60, 3);
  ASSERT_EQ(s.size(), 60u);
  EXPECT_EQ(std::set<std::string>(s.begin(), s.end()).size(), 60u);
  EXPECT_EQ(synth::phones_covered(s), arpabet_phones());
  // The first twenty hand-written sentences alone are complete too.
  EXPECT_EQ(synth::phones_covered(std::vector<std::string>(s.begin(), s.begin() + 20)), arpabet_phones());
  // 1-6 s at a normal rate (including flite's edge silences), also for template sentences.
  for (const std::string& t : synth::corpus_sentences(200, 3)) {
    double sec = text_to_phones(t).total_seconds;
    EXPECT_GE(sec, 1.0) << t;
    EXPECT_LE(sec, 6.0) << t;
  }
  EXPECT_EQ(synth::corpus_sentences(120, 5), synth::corpus_sentences(120, 5));
  EXPECT_NE(synth::corpus_sentences(120, 5), synth::corpus_sentences(120, 6));
}

TEST(SynthSentences, MaterialErrors) {
  PN_EXPECT_THROW_WITH(synth::parse_sentence_material("hello\n", "s.txt"), FormatError,
                       "s.txt:1: text before the first [section]");
  PN_EXPECT_THROW_WITH(synth::parse_sentence_material("[templates]\n{who} ran.\n", "s.txt"), FormatError,
                       "s.txt:2: template slot {who} names no [words who] list");
  PN_EXPECT_THROW_WITH(synth::parse_sentence_material("[words x]\na,,b\n", "s.txt"), FormatError,
                       "s.txt:2: empty item in word list 'x'");
  PN_EXPECT_THROW_WITH(synth::parse_sentence_material("[stuff]\n", "s.txt"), FormatError, "unknown section");
  auto m = synth::parse_sentence_material("[sentences]\nOne two three.\n", "s.txt");
  PN_EXPECT_THROW_WITH(synth::corpus_sentences(2, 0, m), DataError, "only 1 distinct sentences, 2 requested");
}

TEST(SynthSentences, Splits) {
  auto s = synth::assign_sentence_splits(60, 0.2, 9);
  EXPECT_EQ(std::count(s.begin(), s.end(), "train"), 48);
  EXPECT_EQ(std::count(s.begin(), s.end(), "val"), 6);
  EXPECT_EQ(std::count(s.begin(), s.end(), "test"), 6);
  auto t = synth::assign_sentence_splits(3, 0.2, 9);
  EXPECT_EQ(std::count(t.begin(), t.end(), "train"), 2);
  EXPECT_EQ(std::count(t.begin(), t.end(), "test"), 1);
  EXPECT_EQ(synth::assign_sentence_splits(1, 0.2, 9), std::vector<std::string>{"train"});
}

TEST(SynthTiming, SubjectsDifferFromEachOtherAndFromFlite) {
  const std::string text = "Please pass me the purple pepper by the bread.";
  synth::SubjectStyle a = synth::sample_subject_style("S01", 11);
  synth::SubjectStyle b = synth::sample_subject_style("S02", 12);
  synth::UtteranceTiming ta = synth::time_utterance(text, a, 1);
  synth::UtteranceTiming tb = synth::time_utterance(text, b, 1);
  G2pResult flite = text_to_phones(text, G2pOptions{});
  // Same phone symbols (after the edge silences), different times.
  EXPECT_EQ(ta.timing.phone_symbols(), tb.timing.phone_symbols());
  EXPECT_NE(ta.timing.phones[3].end, tb.timing.phones[3].end);
  EXPECT_NE(ta.timing.phones[3].end, flite.phones[3].end);
  for (const synth::UtteranceTiming* t : {&ta, &tb}) {
    const auto& ph = t->timing.phones;
    EXPECT_EQ(ph.front().phone, "sil");
    EXPECT_EQ(ph.back().phone, "sil");
    EXPECT_EQ(ph.front().start, 0.0);
    EXPECT_EQ(ph.back().end, static_cast<double>(t->num_frames) / 60.0);
    for (size_t i = 1; i < ph.size(); ++i) EXPECT_EQ(ph[i].start, ph[i - 1].end);
    int64_t sum = 0;
    for (int64_t f : t->timing.frames) sum += f;
    EXPECT_EQ(sum, t->num_frames);
  }
}

TEST(SynthOneToMany, SubjectsDifferMoreThanRepetitions) {
  // Same sentence: two subjects vs the same subject twice with different noise/jitter seeds,
  // mean |w| difference after time normalisation to a common length.
  const std::vector<std::string> texts = {"Judge Brown measured the beige garage with a yellow ruler.",
                                          "Could you pour a cup of hot cocoa for Paul?"};
  double between = 0, within = 0;
  int n = 0;
  for (const std::string& text : texts) {
    for (uint64_t s = 0; s < 3; ++s) {
      synth::SubjectStyle a = synth::sample_subject_style("A", 100 + s);
      synth::SubjectStyle b = synth::sample_subject_style("B", 200 + s);
      torch::Tensor a1 = synth::synthesize_utterance(text, a, 1).weights;
      torch::Tensor a2 = synth::synthesize_utterance(text, a, 2).weights;
      torch::Tensor b1 = synth::synthesize_utterance(text, b, 1).weights;
      double bw = test_synthetic_detail::mean_abs_diff(a1, b1);
      double wi = test_synthetic_detail::mean_abs_diff(a1, a2);
      EXPECT_GT(bw, wi) << text << " pair " << s;
      between += bw;
      within += wi;
      ++n;
    }
  }
  RecordProperty("between_subjects", std::to_string(between / n));
  RecordProperty("within_subject", std::to_string(within / n));
  EXPECT_GT(between / n, 1.5 * within / n) << "between " << between / n << " within " << within / n;
}

// ---------------------------------------------------------------------------------------------
// The corpus on disk

TEST(SynthCorpus, ReadsBackExactlyWithClosureOnEveryBilabial) {
  namespace fs = std::filesystem;
  const fs::path& root = test_synthetic_detail::tiny_corpus();
  synth::SynthOptions o = test_synthetic_detail::tiny_options(root.string());
  synth::SynthPlan plan = synth::plan_corpus(o);
  int64_t bilabials = 0;
  for (int i = 0; i < 2; ++i) {
    for (int j = 0; j < 3; ++j) {
      fs::path base = root / "subjects" / plan.subject_ids[static_cast<size_t>(i)] /
                      plan.sentence_ids[static_cast<size_t>(j)];
      synth::SynthUtterance u =
          synth::synthesize_utterance(plan.sentences[static_cast<size_t>(j)],
                                      plan.styles[static_cast<size_t>(i)], plan.utterance_seed(i, j));
      LlfTake take = read_llf_csv(base.string() + ".csv");
      EXPECT_TRUE(torch::equal(take.weights, u.weights)) << base;
      ASSERT_TRUE(take.rotations.defined());
      EXPECT_TRUE(torch::equal(take.rotations, u.rotations)) << base;
      EXPECT_EQ(take.fps, 60);
      EXPECT_EQ(take.times.size(), static_cast<size_t>(u.timing.num_frames));
      EXPECT_EQ(std::count(take.present.begin(), take.present.end(), true), 52);
      TextGrid tg = read_textgrid(base.string() + ".TextGrid");
      TextGrid expect = synth::timing_to_textgrid(u.timing);
      ASSERT_NE(tg.find_tier("phones"), nullptr);
      ASSERT_NE(tg.find_tier("words"), nullptr);
      EXPECT_EQ(tg.xmax, static_cast<double>(u.timing.num_frames) / 60.0);
      const TextGridTier& phones = *tg.find_tier("phones");
      EXPECT_EQ(phones.xmax, tg.xmax);
      ASSERT_EQ(phones.intervals.size(), expect.tiers[1].intervals.size());
      for (size_t k = 0; k < phones.intervals.size(); ++k) {
        const auto& a = phones.intervals[k];
        const auto& b = expect.tiers[1].intervals[k];
        EXPECT_EQ(a.xmin, b.xmin);
        EXPECT_EQ(a.xmax, b.xmax);
        EXPECT_EQ(a.text, b.text);
        EXPECT_TRUE(a.text.empty() || is_arpabet(a.text)) << a.text;
        if (strip_stress(a.text) == "P" || strip_stress(a.text) == "B" || strip_stress(a.text) == "M") {
          ++bilabials;
          EXPECT_TRUE(test_synthetic_detail::closure_in(take.weights, 60, a.xmin, a.xmax))
              << base << " " << a.text << " [" << a.xmin << ", " << a.xmax << ")";
        }
      }
      const TextGridTier& words = *tg.find_tier("words");
      EXPECT_EQ(words.intervals.front().text, "");
      EXPECT_EQ(words.xmax, tg.xmax);
      EXPECT_EQ(test::read_file(base.string() + ".txt"), plan.sentences[static_cast<size_t>(j)] + "\n");
      Audio audio = read_wav(base.string() + ".wav");
      EXPECT_EQ(audio.sample_rate, 16000);
      EXPECT_NEAR(static_cast<double>(audio.samples.size(1)) / 16000.0, tg.xmax, 0.01);
    }
  }
  EXPECT_GT(bilabials, 3);
}

TEST(SynthCorpus, BilabialClosureAcrossManySubjects) {
  // Closure on every P/B/M for many styles (in memory, no files).
  const std::vector<std::string> texts = synth::corpus_sentences(10, 0);
  int64_t checked = 0;
  for (uint64_t s = 0; s < 8; ++s) {
    synth::SubjectStyle style = synth::sample_subject_style("S", 1000 + s);
    for (size_t j = 0; j < texts.size(); ++j) {
      synth::SynthUtterance u = synth::synthesize_utterance(texts[j], style, s * 100 + j);
      for (const G2pPhone& p : u.timing.timing.phones) {
        std::string b = strip_stress(p.phone);
        if (b != "P" && b != "B" && b != "M") continue;
        ++checked;
        EXPECT_TRUE(test_synthetic_detail::closure_in(u.weights, 60, p.start, p.end))
            << texts[j] << " subject " << s << " " << p.phone << " at " << p.start;
      }
    }
  }
  EXPECT_GT(checked, 50);
}

TEST(SynthCorpus, YamlFilesDescribeTheCorpus) {
  namespace fs = std::filesystem;
  const fs::path& root = test_synthetic_detail::tiny_corpus();
  synth::SynthPlan plan = synth::plan_corpus(test_synthetic_detail::tiny_options(root.string()));
  YAML::Node c = YAML::LoadFile((root / "corpus.yaml").string());
  EXPECT_EQ(c["generator"].as<std::string>(), "phonemenet data synth");
  EXPECT_EQ(c["generator_version"].as<int>(), synth::kGeneratorVersion);
  EXPECT_EQ(c["seed"].as<uint64_t>(), 7u);
  EXPECT_TRUE(c["complete"].as<bool>());
  EXPECT_EQ(c["format"].as<std::string>(), "arkit");
  EXPECT_EQ(c["fps"].as<double>(), 60);
  EXPECT_EQ(c["rig"]["spec"].as<std::string>(), "procedural");
  EXPECT_EQ(c["subjects"].as<std::vector<std::string>>(), (std::vector<std::string>{"S01", "S02"}));
  ASSERT_EQ(c["sentences"].size(), 3u);
  std::vector<std::string> held;
  for (size_t j = 0; j < 3; ++j) {
    EXPECT_EQ(c["sentences"][j]["id"].as<std::string>(), plan.sentence_ids[j]);
    EXPECT_EQ(c["sentences"][j]["text"].as<std::string>(), plan.sentences[j]);
    EXPECT_EQ(c["sentences"][j]["split"].as<std::string>(), plan.splits[j]);
    if (plan.splits[j] != "train") held.push_back(plan.sentence_ids[j]);
  }
  EXPECT_EQ(held.size(), 1u);
  EXPECT_EQ(c["held_out"].as<std::vector<std::string>>(), held);
  EXPECT_EQ(c["counts"]["utterances"].as<int>(), 6);
  YAML::Node sp = YAML::LoadFile((root / "splits.yaml").string());
  EXPECT_EQ(
      sp["test"].as<std::vector<std::string>>().size() + sp["val"].as<std::vector<std::string>>().size(), 1u);
  YAML::Node s = YAML::LoadFile((root / "subjects.yaml").string());
  ASSERT_TRUE(s["subjects"]["S02"]);
  for (size_t i = 0; i < 2; ++i) {
    YAML::Node n = s["subjects"][plan.subject_ids[i]];
    EXPECT_EQ(n["speaking_rate"].as<double>(), plan.styles[i].speaking_rate);
    EXPECT_EQ(n["smile"].as<double>(), plan.styles[i].smile);
    EXPECT_EQ(n["blink_rate"].as<double>(), plan.styles[i].blink_rate);
    EXPECT_EQ(n["tension"].as<double>(), plan.styles[i].tension);
  }
}

TEST(SynthCorpus, DeterministicAndSafeAboutExistingFolders) {
  namespace fs = std::filesystem;
  test::TempDir dir("synth_det");
  synth::SynthOptions o = test_synthetic_detail::tiny_options(dir.file("a"));
  o.audio = true;
  synth::synthesize_corpus(o);
  auto a = test_synthetic_detail::tree(dir.path() / "a");
  auto first = test_synthetic_detail::tree(test_synthetic_detail::tiny_corpus());
  EXPECT_EQ(a, first);  // same options, another folder: byte-identical
  EXPECT_EQ(a.size(), 3u + 2 * 3 * 4);

  // Regenerating over a previous output replaces it (stale files go).
  test::write_file(dir.file("a/subjects/S01/sent_0099.csv"), "stale");
  o.sentences = 2;
  o.audio = false;
  synth::synthesize_corpus(o);
  EXPECT_FALSE(fs::exists(dir.file("a/subjects/S01/sent_0099.csv")));
  EXPECT_FALSE(fs::exists(dir.file("a/subjects/S01/sent_0003.csv")));
  EXPECT_TRUE(fs::exists(dir.file("a/subjects/S02/sent_0002.csv")));

  // A folder with other content is refused; --force writes next to it and keeps it.
  fs::create_directories(dir.file("user"));
  test::write_file(dir.file("user/notes.txt"), "mine");
  synth::SynthOptions u = o;
  u.out = dir.file("user");
  PN_EXPECT_THROW_WITH(synth::synthesize_corpus(u), DataError,
                       "is not empty and is not a previous synth output");
  u.force = true;
  synth::synthesize_corpus(u);
  EXPECT_EQ(test::read_file(dir.file("user/notes.txt")), "mine");
  // A previous output with a foreign file in it is refused too.
  test::write_file(dir.file("a/notes.txt"), "mine");
  PN_EXPECT_THROW_WITH(synth::synthesize_corpus(o), DataError, "holds 'notes.txt'");
  EXPECT_EQ(test::read_file(dir.file("a/notes.txt")), "mine");
  EXPECT_TRUE(fs::exists(dir.file("a/corpus.yaml")));  // a refusal deletes nothing
  EXPECT_TRUE(fs::exists(dir.file("a/subjects/S01/sent_0001.csv")));
}

TEST(SynthCorpus, SingleSubjectMeshes) {
  namespace fs = std::filesystem;
  test::TempDir dir("synth_single");
  synth::SynthOptions o;
  o.out = dir.file("single");
  o.kind = synth::CorpusKind::kSingle;
  o.subjects = 1;
  o.sentences = 1;
  o.audio = false;
  o.progress = false;
  synth::SynthSummary s = synth::synthesize_corpus(o);
  EXPECT_EQ(s.utterances, 1);
  BlendshapeRig rig = BlendshapeRig::procedural();
  Mesh neutral = read_mesh(dir.file("single/neutral.obj"));
  EXPECT_EQ(neutral.vertices.size(0), rig.num_vertices());
  EXPECT_NO_THROW(
      parse_regions(test::read_file(dir.file("single/regions.txt")), "regions.txt", rig.num_vertices()));
  o.mesh_format = "obj";
  synth::synthesize_corpus(o);
  int64_t frames = 0;
  for (const auto& e : fs::directory_iterator(dir.file("single/sent_0001")))
    frames += e.path().extension() == ".obj";
  EXPECT_EQ(frames, s.frames);
  EXPECT_FALSE(fs::exists(dir.file("single/sent_0001.npy")));  // the previous output was replaced
  synth::SynthPlan plan = synth::plan_corpus(o);
  synth::SynthUtterance u =
      synth::synthesize_utterance(plan.sentences[0], plan.styles[0], plan.utterance_seed(0, 0));
  Mesh f10 = read_mesh(dir.file("single/sent_0001/frame_00010.obj"));
  EXPECT_TRUE(torch::allclose(f10.vertices, rig.apply(u.weights.slice(0, 10, 11))[0], 1e-4, 1e-4));
  EXPECT_TRUE(fs::exists(dir.file("single/sent_0001.TextGrid")));
  YAML::Node c = YAML::LoadFile(dir.file("single/corpus.yaml"));
  EXPECT_EQ(c["format"].as<std::string>(), "meshes");
  o.subjects = 3;
  PN_EXPECT_THROW_WITH(synth::synthesize_corpus(o), ConfigError, "--kind single writes one subject");
}

TEST(SynthCorpus, IctRigIsValidatedAndRecorded) {
  const std::string ict = test::ict_facekit_dir();
  if (ict.empty()) GTEST_SKIP() << "ICT-FaceKit not present";
  test::TempDir dir("synth_ict");
  synth::SynthOptions o = test_synthetic_detail::tiny_options(dir.file("c"));
  o.subjects = 1;
  o.sentences = 1;
  o.audio = false;
  o.rig = ict;
  synth::synthesize_corpus(o);
  YAML::Node c = YAML::LoadFile(dir.file("c/corpus.yaml"));
  EXPECT_EQ(c["rig"]["name"].as<std::string>(), "ict_facekit");
  EXPECT_EQ(c["rig"]["vertices"].as<int64_t>(), 26719);
  o.rig = dir.file("no_such_rig");
  EXPECT_THROW(synth::synthesize_corpus(o), DataError);
}

TEST(SynthCli, PrintsJsonSummary) {
  test::TempDir dir("synth_cli");
  auto r = test::run_cli({"data", "synth", "--out", dir.file("c"), "--subjects", "2", "--sentences", "2",
                          "--no-audio", "--seed", "3"});
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["utterances"], 4);
  EXPECT_EQ(j["subjects"], 2);
  EXPECT_GT(j["frames"].get<int64_t>(), 100);
  EXPECT_TRUE(std::filesystem::exists(dir.file("c/subjects/S02/sent_0002.csv")));
  EXPECT_FALSE(std::filesystem::exists(dir.file("c/subjects/S02/sent_0002.wav")));
  auto bad = test::run_cli({"data", "synth", "--out", dir.file("d"), "--kind", "both"});
  EXPECT_EQ(bad.code, 2);
  // A negative seed is bad usage (it used to wrap to 2^64 - 5 and exit 0), here and on every --seed.
  for (const std::vector<std::string>& cmd :
       {std::vector<std::string>{"data", "synth", "--out", dir.file("d"), "--seed", "-5"},
        std::vector<std::string>{"synthesize", "--run", dir.file("none"), "--text", "a", "--out",
                                 dir.file("d"), "--seed", "-5"}}) {
    const auto neg = test::run_cli(cmd);
    EXPECT_EQ(neg.code, 2) << cmd[0];
    EXPECT_NE(neg.err.find("-5"), std::string::npos) << neg.err;
    EXPECT_FALSE(std::filesystem::exists(dir.file("d")));
  }
  std::filesystem::create_directories(dir.file("e"));
  test::write_file(dir.file("e/x.txt"), "x");
  auto refused = test::run_cli({"data", "synth", "--out", dir.file("e"), "--sentences", "1"});
  EXPECT_EQ(refused.code, 1);
  EXPECT_NE(refused.err.find("--force"), std::string::npos) << refused.err;
}

// ---------------------------------------------------------------------------------------------
// Style variation per take (--take-variation)

TEST(SynthTakeVariation, ZeroKeepsTheCorpusByteIdentical) {
  test::TempDir dir("synth_tv0");
  synth::SynthOptions o = test_synthetic_detail::tiny_options(dir.file("zero"));
  o.take_variation = 0;
  const synth::SynthPlan plan = synth::plan_corpus(o);
  EXPECT_TRUE(plan.take_styles.empty());
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_EQ(&plan.take_style(i, j), &plan.styles[static_cast<size_t>(i)]);
  synth::synthesize_corpus(o);
  // Against the default-options corpus: every file, corpus.yaml included, is the same.
  const auto zero = test_synthetic_detail::tree(dir.path() / "zero");
  EXPECT_EQ(zero, test_synthetic_detail::tree(test_synthetic_detail::tiny_corpus()));
  YAML::Node c = YAML::LoadFile(dir.file("zero/corpus.yaml"));
  EXPECT_FALSE(c["take_variation"]);
  EXPECT_FALSE(c["takes"]);
  // A take's draw has its own stream: with variation the timing (TextGrids) stays the same and
  // every take's motion changes.
  o.out = dir.file("varied");
  o.take_variation = 0.5;
  synth::synthesize_corpus(o);
  const auto varied = test_synthetic_detail::tree(dir.path() / "varied");
  ASSERT_EQ(zero.size(), varied.size());
  int64_t csv_changed = 0, textgrids = 0;
  for (const auto& [name, bytes] : zero) {
    const std::string ext = std::filesystem::path(name).extension().string();
    if (ext == ".TextGrid") {
      EXPECT_EQ(varied.at(name), bytes) << name;
      ++textgrids;
    }
    if (ext == ".csv") csv_changed += varied.at(name) != bytes;
  }
  EXPECT_EQ(textgrids, 6);
  EXPECT_EQ(csv_changed, 6);
}

TEST(SynthTakeVariation, TakesSpreadAroundTheSubjectsOwnStyle) {
  const auto& fields = synth::take_style_fields();
  ASSERT_GE(fields.size(), 4u);
  synth::SubjectStyle centre = synth::sample_subject_style("S01", 5);
  synth::SubjectStyle edge = centre;
  for (const synth::TakeStyleField& f : fields) {
    centre.*f.member = 0.5 * (f.lo + f.hi);
    edge.*f.member = f.lo;
  }
  const int n = 2000;
  for (double v : {0.25, 1.0}) {
    std::map<std::string, double> sum, sum2, edge_sum;
    int64_t clamped = 0, at_bound = 0, edge_clamped = 0;
    for (int k = 0; k < n; ++k) {
      const synth::TakeStyle t = synth::vary_take_style(centre, v, static_cast<uint64_t>(k));
      const synth::TakeStyle e = synth::vary_take_style(edge, v, static_cast<uint64_t>(k));
      clamped += static_cast<int64_t>(t.clamped.size());
      edge_clamped += static_cast<int64_t>(e.clamped.size());
      // Only the varied fields move.
      EXPECT_EQ(t.style.speaking_rate, centre.speaking_rate);
      EXPECT_EQ(t.style.tension, centre.tension);
      EXPECT_EQ(t.style.rounding_gain, centre.rounding_gain);
      EXPECT_EQ(t.style.viseme_seed, centre.viseme_seed);
      for (const synth::TakeStyleField& f : fields) {
        const double x = t.style.*f.member, y = e.style.*f.member;
        ASSERT_GE(x, f.lo) << f.name;
        ASSERT_LE(x, f.hi) << f.name;
        ASSERT_GE(y, f.lo) << f.name;
        ASSERT_LE(y, f.hi) << f.name;
        at_bound += x == f.lo || x == f.hi;
        sum[f.name] += x;
        sum2[f.name] += x * x;
        edge_sum[f.name] += y;
      }
    }
    for (const synth::TakeStyleField& f : fields) {
      const double sd = (f.hi - f.lo) / std::sqrt(12.0);
      const double mean = sum[f.name] / n;
      const double spread = std::sqrt(std::max(0.0, sum2[f.name] / n - mean * mean));
      EXPECT_NEAR(mean, centre.*f.member, 0.08 * sd) << f.name << " v=" << v;  // the subject's mean holds
      // The spread is v times the between-subject sd (a little less at v = 1, where some draws clamp).
      EXPECT_GT(spread, (v < 1 ? 0.9 : 0.75) * v * sd) << f.name << " v=" << v;
      EXPECT_LT(spread, 1.05 * v * sd) << f.name << " v=" << v;
      // At the edge the takes are pulled inside the range (0.4 sd at v = 1), never outside it.
      EXPECT_GT(edge_sum[f.name] / n, f.lo + 0.3 * v * sd) << f.name << " v=" << v;
      EXPECT_LT(edge_sum[f.name] / n, f.lo + 0.5 * v * sd) << f.name << " v=" << v;
    }
    // Every clamp is reported; at the edge about half of the draws clamp.
    EXPECT_EQ(clamped, at_bound) << v;
    EXPECT_NEAR(static_cast<double>(edge_clamped) / (n * static_cast<double>(fields.size())), 0.5, 0.05);
  }
  // Seeded: the same seed gives the same take, another seed another one.
  const synth::TakeStyle a = synth::vary_take_style(centre, 1, 11), b = synth::vary_take_style(centre, 1, 11);
  const synth::TakeStyle c = synth::vary_take_style(centre, 1, 12);
  EXPECT_EQ(a.style.jaw_gain, b.style.jaw_gain);
  EXPECT_EQ(a.style.smile, b.style.smile);
  EXPECT_NE(a.style.jaw_gain, c.style.jaw_gain);
  // 0 draws nothing.
  const synth::TakeStyle z = synth::vary_take_style(edge, 0, 11);
  EXPECT_TRUE(z.clamped.empty());
  for (const synth::TakeStyleField& f : fields) EXPECT_EQ(z.style.*f.member, edge.*f.member);
}

TEST(SynthTakeVariation, TwoTakesOfOneSubjectDifferInJawAndEnergy) {
  synth::SynthOptions o = test_synthetic_detail::tiny_options("unused");
  o.subjects = 1;
  o.sentences = 12;
  o.take_variation = 1;
  const synth::SynthPlan plan = synth::plan_corpus(o);
  ASSERT_EQ(plan.take_styles.size(), 1u);
  ASSERT_EQ(plan.take_styles[0].size(), 12u);
  // The most and the least energetic take of the subject (articulation gain x jaw gain).
  auto energy = [](const synth::SubjectStyle& s) { return s.articulation_gain * s.jaw_gain; };
  int hi = 0, lo = 0;
  for (int j = 1; j < 12; ++j) {
    if (energy(plan.take_style(0, j)) > energy(plan.take_style(0, hi))) hi = j;
    if (energy(plan.take_style(0, j)) < energy(plan.take_style(0, lo))) lo = j;
  }
  const double e_hi = energy(plan.take_style(0, hi)), e_lo = energy(plan.take_style(0, lo));
  ASSERT_GT(e_hi / e_lo, 1.15);
  // One sentence, one utterance seed (same timing, blinks and noise), the two takes' styles: the jaw
  // opens further in the energetic take.
  const std::string& text = plan.sentences[0];
  const uint64_t seed = plan.utterance_seed(0, 0);
  const synth::SynthUtterance a = synth::synthesize_utterance(text, plan.take_style(0, hi), seed);
  const synth::SynthUtterance b = synth::synthesize_utterance(text, plan.take_style(0, lo), seed);
  const synth::SynthUtterance base = synth::synthesize_utterance(text, plan.styles[0], seed);
  ASSERT_EQ(a.weights.size(0), b.weights.size(0));
  const int64_t jaw = synth_shape("jawOpen");
  const double jaw_a = a.weights.select(1, jaw).mean().item<double>();
  const double jaw_b = b.weights.select(1, jaw).mean().item<double>();
  const double jaw_base = base.weights.select(1, jaw).mean().item<double>();
  EXPECT_GT(jaw_a, 1.1 * jaw_b) << e_hi << " vs " << e_lo;
  const double peak_a = a.weights.select(1, jaw).max().item<double>();
  const double peak_b = b.weights.select(1, jaw).max().item<double>();
  EXPECT_GT(peak_a, peak_b);
  // The subject's own style sits between its extreme takes.
  EXPECT_GT(jaw_base, jaw_b);
  EXPECT_LT(jaw_base, jaw_a);
  // Over the takes, the mean energy stays near the subject's own.
  double mean_gain = 0;
  for (int j = 0; j < 12; ++j) mean_gain += plan.take_style(0, j).articulation_gain / 12;
  EXPECT_NEAR(mean_gain, plan.styles[0].articulation_gain, 0.15);
}

TEST(SynthTakeVariation, CorpusYamlRecordsEveryTakesStyle) {
  namespace fs = std::filesystem;
  test::TempDir dir("synth_tv_yaml");
  synth::SynthOptions o = test_synthetic_detail::tiny_options(dir.file("a"));
  o.take_variation = 1;
  o.audio = false;
  const synth::SynthSummary sum = synth::synthesize_corpus(o);
  const synth::SynthPlan plan = synth::plan_corpus(o);
  YAML::Node c = YAML::LoadFile(dir.file("a/corpus.yaml"));
  ASSERT_TRUE(c["take_variation"]);
  EXPECT_EQ(c["take_variation"].as<double>(), 1.0);
  EXPECT_TRUE(c["complete"].as<bool>());
  const auto& fields = synth::take_style_fields();
  ASSERT_EQ(c["take_style_fields"].size(), fields.size());
  int64_t clamped = 0;
  std::set<double> jaws;
  for (int i = 0; i < 2; ++i) {
    for (int j = 0; j < 3; ++j) {
      const synth::TakeStyle& t = plan.take_styles[static_cast<size_t>(i)][static_cast<size_t>(j)];
      YAML::Node n =
          c["takes"][plan.subject_ids[static_cast<size_t>(i)]][plan.sentence_ids[static_cast<size_t>(j)]];
      ASSERT_TRUE(n) << i << " " << j;
      for (const synth::TakeStyleField& f : fields)
        EXPECT_EQ(n[f.name].as<double>(), t.style.*f.member) << f.name;
      if (t.clamped.empty()) {
        EXPECT_FALSE(n["clamped"]);
      } else {
        EXPECT_EQ(n["clamped"].as<std::vector<std::string>>(), t.clamped);
      }
      clamped += static_cast<int64_t>(t.clamped.size());
      jaws.insert(t.style.jaw_gain);
      // The CSV holds the motion of exactly that style.
      const fs::path base = dir.path() / "a/subjects" / plan.subject_ids[static_cast<size_t>(i)] /
                            plan.sentence_ids[static_cast<size_t>(j)];
      const synth::SynthUtterance u = synth::synthesize_utterance(plan.sentences[static_cast<size_t>(j)],
                                                                  t.style, plan.utterance_seed(i, j));
      EXPECT_TRUE(torch::equal(read_llf_csv(base.string() + ".csv").weights, u.weights)) << base;
    }
  }
  EXPECT_EQ(jaws.size(), 6u);  // every take drew its own jaw
  EXPECT_EQ(c["take_style_clamped"].as<int64_t>(), clamped);
  EXPECT_EQ(sum.take_style_clamped, clamped);
  EXPECT_EQ(sum.to_json()["take_variation"].get<double>(), 1.0);
  // Deterministic for a seed, and the corpus reads back through the real loader and inspect.
  o.out = dir.file("b");
  synth::synthesize_corpus(o);
  EXPECT_EQ(test_synthetic_detail::tree(dir.path() / "a"), test_synthetic_detail::tree(dir.path() / "b"));
  DataConfig d;
  d.root = dir.file("a");
  d.format = "arkit";
  d.split_file = dir.file("a/splits.yaml");
  EXPECT_EQ(build_corpus(d).utterances, 6);
  EXPECT_NO_THROW(inspect_path(dir.file("a")));
}

TEST(SynthTakeVariation, NegativeOrNonFiniteValuesAreRefused) {
  test::TempDir dir("synth_tv_bad");
  synth::SynthOptions o = test_synthetic_detail::tiny_options(dir.file("c"));
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  for (const auto& [v, text] :
       std::vector<std::pair<double, std::string>>{{-1, "-1"}, {nan, "nan"}, {inf, "inf"}}) {
    o.take_variation = v;
    PN_EXPECT_THROW_WITH(synth::plan_corpus(o), ConfigError,
                         "--take-variation must be a finite number >= 0, got " + text);
    PN_EXPECT_THROW_WITH(synth::synthesize_corpus(o), ConfigError, "--take-variation");
    PN_EXPECT_THROW_WITH(synth::vary_take_style(synth::sample_subject_style("S01", 1), v, 3), ConfigError,
                         "take_variation must be a finite number >= 0, got " + text);
  }
  EXPECT_FALSE(std::filesystem::exists(dir.file("c")));  // refused before writing anything
  // The CLI: bad usage (exit 2) naming the flag and the value; a good value is recorded.
  for (const char* v : {"-0.5", "nan", "inf", "abc"}) {
    const auto r =
        test::run_cli({"data", "synth", "--out", dir.file("d"), "--sentences", "1", "--take-variation", v});
    EXPECT_EQ(r.code, 2) << v << ": " << r.err;
    EXPECT_NE(r.err.find("--take-variation"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(v), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir.file("d")));
  }
  const auto ok = test::run_cli({"data", "synth", "--out", dir.file("e"), "--subjects", "1", "--sentences",
                                 "1", "--no-audio", "--take-variation", "0.5"});
  ASSERT_EQ(ok.code, 0) << ok.err;
  EXPECT_EQ(nlohmann::json::parse(ok.out)["take_variation"].get<double>(), 0.5);
  EXPECT_EQ(YAML::LoadFile(dir.file("e/corpus.yaml"))["take_variation"].as<double>(), 0.5);
}

}  // namespace phonemenet
