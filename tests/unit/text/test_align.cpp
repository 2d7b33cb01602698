// Forced alignment by DTW against flite speech (text/align.h), flite voices (text/speech.h) and
// `phonemenet align`.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/textgrid.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/text/align.h"
#include "phonemenet/text/phones.h"
#include "phonemenet/text/speech.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

constexpr const char* kShelf = "Put the good book back on the wooden shelf.";
constexpr const char* kSinger = "A young singer was humming along to the song.";

double rms_db(const torch::Tensor& x, double from_s, double to_s) {
  const auto a = static_cast<int64_t>(from_s * 16000), b = static_cast<int64_t>(to_s * 16000);
  const torch::Tensor s = x.reshape({-1}).slice(0, a, std::max(a + 1, b));
  return 20 * std::log10(std::sqrt(s.pow(2).mean().item<double>()) + 1e-9);
}

TEST(Speech, FliteVoicesTimeWhatTheySay) {
  for (const char* voice : {"kal16", "awb", "rms", "slt"}) {
    const SpokenText s = speak_text(kShelf, voice);
    SCOPED_TRACE(voice);
    EXPECT_EQ(s.audio.sample_rate, 16000);
    EXPECT_EQ(s.audio.samples.size(1), std::llround(s.timing.total_seconds * 16000));
    ASSERT_EQ(s.timing.words.size(), 9u);
    ASSERT_TRUE(is_silence_phone(s.timing.phones.front().phone));  // the edge pause is kept
    // The times are the wave's: the leading pause is quiet, every word is loud.
    const double pause = rms_db(s.audio.samples, 0, s.timing.phones.front().end);
    for (const G2pWord& w : s.timing.words)
      EXPECT_GT(rms_db(s.audio.samples, w.start, w.end), pause + 20) << w.text;
  }
  // A slower rate stretches the timing and the wave together.
  const SpokenText a = speak_text(kShelf, "rms"), b = speak_text(kShelf, "rms", 1.5);
  EXPECT_NEAR(b.timing.total_seconds / a.timing.total_seconds, 1.5, 0.1);
  PN_EXPECT_THROW_WITH(speak_text("hello", "nope"), ConfigError, "unknown flite voice 'nope'");
  PN_EXPECT_THROW_WITH(speak_text("hello", "rms", 0.0), ConfigError, "stretch");
  PN_EXPECT_THROW_WITH(speak_text("  ", "rms"), DataError, "empty");
}

// A signal whose amplitude is a staircase, one step per "phone": warped, each phone's middle still
// holds its own step, so the warped timing is the truth.
TEST(Align, TimeWarpMapsTheTimingWithTheSamples) {
  G2pResult t;
  t.fps = 30;
  const int k = 12;
  std::vector<float> x;
  double start = 0;
  for (int p = 0; p < k; ++p) {
    const double dur = 0.05 + 0.02 * (p % 4);
    t.phones.push_back({p % 3 ? "AA1" : "sil", start, start + dur, -1});
    for (int i = 0; i < static_cast<int>(std::lround(dur * 16000)); ++i)
      x.push_back(0.01f * static_cast<float>(p + 1));
    start += dur;
  }
  t.total_seconds = static_cast<double>(x.size()) / 16000;
  t.phones.back().end = t.total_seconds;
  const torch::Tensor samples = torch::from_blob(x.data(), {1, static_cast<int64_t>(x.size())}).clone();
  const WarpedSpeech w = time_warp(samples, t, 1.5, 3);
  EXPECT_NEAR(w.timing.total_seconds, static_cast<double>(w.samples.size(1)) / 16000, 1e-9);
  EXPECT_GT(std::abs(w.timing.total_seconds - t.total_seconds), 0.005);  // it did warp
  for (int p = 0; p < k; ++p) {
    const G2pPhone& q = w.timing.phones[static_cast<size_t>(p)];
    ASSERT_LT(q.start, q.end);
    const auto mid = static_cast<int64_t>(0.5 * (q.start + q.end) * 16000);
    EXPECT_NEAR(w.samples[0][mid].item<float>(), 0.01f * static_cast<float>(p + 1), 1e-6) << "phone " << p;
  }
  PN_EXPECT_THROW_WITH(time_warp(samples, t, 1.0, 3), ConfigError, "max_speed");
}

// The benchmark's protocol on one sentence: one voice speaks, slower, randomly warped, with noise;
// other speakers' voices align it.
TEST(Align, CrossVoiceWarpedSpeechLandsOnTheTrueBoundaries) {
  const SpokenText spoken = speak_text(kShelf, "awb", 1.15);
  WarpedSpeech w = time_warp(spoken.audio.samples, spoken.timing, 1.35, 11);
  torch::manual_seed(5);
  w.samples = w.samples + torch::randn(w.samples.sizes()) * 0.003f;
  const ForcedAlignment a = align_transcript(w.samples, kShelf);
  EXPECT_EQ(a.voices, (std::vector<std::string>{"kal16", "rms", "slt"}));
  ASSERT_EQ(a.timing.words.size(), w.timing.words.size());
  std::vector<double> errors;
  for (size_t k = 0; k < a.timing.words.size(); ++k) {
    EXPECT_EQ(a.timing.words[k].text, w.timing.words[k].text);
    errors.push_back(1000 * std::abs(a.timing.words[k].start - w.timing.words[k].start));
    errors.push_back(1000 * std::abs(a.timing.words[k].end - w.timing.words[k].end));
  }
  std::sort(errors.begin(), errors.end());
  EXPECT_LT(errors[errors.size() / 2], 30.0);  // the issue's median target
  EXPECT_LT(errors.back(), 150.0);
  EXPECT_LT(a.cost, AlignOptions().max_cost);
  // The phones tile the recording.
  EXPECT_DOUBLE_EQ(a.timing.phones.front().start, 0.0);
  EXPECT_NEAR(a.timing.total_seconds, static_cast<double>(w.samples.size(1)) / 16000, 1e-9);
  EXPECT_DOUBLE_EQ(a.timing.phones.back().end, a.timing.total_seconds);
  for (size_t p = 1; p < a.timing.phones.size(); ++p)
    EXPECT_DOUBLE_EQ(a.timing.phones[p].start, a.timing.phones[p - 1].end);
  int64_t frames = 0;
  for (int64_t f : a.timing.frames) frames += f;
  EXPECT_EQ(frames, std::llround(a.timing.total_seconds * 30));
}

TEST(Align, TextGridInMfaLayoutRoundTrips) {
  const SpokenText s = speak_text("Hello, world.", "rms");
  const TextGrid tg = timing_textgrid(s.timing);
  ASSERT_EQ(tg.tiers.size(), 2u);
  EXPECT_EQ(tg.tiers[0].name, "words");
  EXPECT_EQ(tg.tiers[1].name, "phones");
  std::vector<std::string> words;
  for (const auto& iv : tg.tiers[0].intervals)
    if (!iv.text.empty()) words.push_back(iv.text);
  EXPECT_EQ(words, (std::vector<std::string>{"hello", "world"}));
  EXPECT_EQ(tg.tiers[1].intervals.front().text, "");  // silence is "" as MFA writes it
  EXPECT_EQ(tg.tiers[1].intervals[1].text, "HH");
  for (const auto& tier : tg.tiers) {
    EXPECT_DOUBLE_EQ(tier.intervals.front().xmin, 0.0);
    EXPECT_DOUBLE_EQ(tier.intervals.back().xmax, s.timing.total_seconds);
  }
  const TextGrid back = parse_textgrid(encode_textgrid(tg), "roundtrip");
  EXPECT_EQ(back.tiers[1].intervals.size(), tg.tiers[1].intervals.size());
}

TEST(Align, BadInputGetsOneClearError) {
  const torch::Tensor speech = speak_text(kSinger, "slt").audio.samples;
  PN_EXPECT_THROW_WITH(align_transcript(torch::zeros({16000}), kSinger, {}, "quiet.wav"), DataError,
                       "quiet.wav: no speech: the loudest 25 ms frame is at -200.0 dBFS");
  PN_EXPECT_THROW_WITH(align_transcript(torch::full({16000}, 1e-4f), kSinger, {}, "hum.wav"), DataError,
                       "hum.wav: no speech");
  torch::Tensor bad = speech.clone();
  bad[0][100] = std::nanf("");
  PN_EXPECT_THROW_WITH(align_transcript(bad, kSinger, {}, "nan.wav"), DataError,
                       "nan.wav: the audio has non-finite samples");
  PN_EXPECT_THROW_WITH(align_transcript(speech.slice(1, 0, 800), kSinger, {}, "short.wav"), DataError,
                       "short.wav: the audio is 0.050 s long");
  std::string six;
  for (int i = 0; i < 6; ++i) six += std::string(kShelf) + " ";
  PN_EXPECT_THROW_WITH(align_transcript(speech, six, {}, "long.wav"), DataError,
                       "x apart, so the transcript does not belong to this audio");
  PN_EXPECT_THROW_WITH(align_transcript(speech, kShelf, {}, "other.wav"), DataError,
                       "other.wav: the transcript does not match the audio: alignment cost");
  PN_EXPECT_THROW_WITH(align_transcript(speech, "...", {}, "x.wav"), DataError, "no pronounceable word");
  AlignOptions o;
  o.voices = {"kal16", "nope"};
  PN_EXPECT_THROW_WITH(align_transcript(speech, kSinger, o), ConfigError, "unknown flite voice 'nope'");
  o.voices.clear();
  PN_EXPECT_THROW_WITH(align_transcript(speech, kSinger, o), ConfigError, "no reference voices");
  // max_cost 0 measures without refusing.
  AlignOptions measure;
  measure.max_cost = 0;
  const ForcedAlignment m = align_transcript(speech, kShelf, measure);
  EXPECT_GT(m.cost, AlignOptions().max_cost);
  EXPECT_EQ(m.voice_costs.size(), 3u);
}

TEST(AlignCli, WritesTheTextGridAndRefusesUnreadableAudio) {
  test::TempDir dir("align");
  const SpokenText s = speak_text(kSinger, "slt");
  write_wav(dir.file("take.wav"), s.audio);
  test::write_file(dir.file("take.txt"), std::string(kSinger) + "\n");
  const test::CliResult ok = test::run_cli({"align", "--audio", dir.file("take.wav"), "--text",
                                            dir.file("take.txt"), "--out", dir.file("take.TextGrid")});
  ASSERT_EQ(ok.code, 0) << ok.err;
  const nlohmann::json j = nlohmann::json::parse(ok.out);
  EXPECT_EQ(j["words"], 9);
  EXPECT_LT(j["cost"].get<double>(), j["max_cost"].get<double>());
  const TextGrid tg = read_textgrid(dir.file("take.TextGrid"));
  EXPECT_EQ(tg.tiers[0].name, "words");
  EXPECT_FALSE(std::filesystem::exists(dir.file("take.TextGrid.partial")));

  test::write_file(dir.file("junk.wav"), "RIFF....WAVEjunk");
  const test::CliResult junk = test::run_cli({"align", "--audio", dir.file("junk.wav"), "--transcript",
                                              kSinger, "--out", dir.file("junk.TextGrid")});
  EXPECT_NE(junk.code, 0);
  EXPECT_NE(junk.err.find("junk.wav"), std::string::npos) << junk.err;
  EXPECT_FALSE(std::filesystem::exists(dir.file("junk.TextGrid")));

  const test::CliResult wrong = test::run_cli(
      {"align", "--audio", dir.file("take.wav"), "--transcript", kShelf, "--out", dir.file("w.TextGrid")});
  EXPECT_NE(wrong.code, 0);
  EXPECT_NE(wrong.err.find("does not match the audio: alignment cost"), std::string::npos) << wrong.err;
  EXPECT_FALSE(std::filesystem::exists(dir.file("w.TextGrid")));

  // A take cut in half (its header promises the whole sentence) is refused: aligning it would place
  // words that are not in the audio.
  const std::string whole = test::read_file(dir.file("take.wav"));
  test::write_file(dir.file("cut.wav"), whole.substr(0, whole.size() / 2));
  const test::CliResult cut = test::run_cli({"align", "--audio", dir.file("cut.wav"), "--text",
                                             dir.file("take.txt"), "--out", dir.file("cut.TextGrid")});
  EXPECT_EQ(cut.code, 1);
  EXPECT_NE(cut.err.find("cut.wav@"), std::string::npos) << cut.err;
  EXPECT_NE(cut.err.find("the file is cut"), std::string::npos) << cut.err;
  EXPECT_FALSE(std::filesystem::exists(dir.file("cut.TextGrid")));
  // --out into a device node writes into it (never replaces it); a folder is refused before the work.
  const test::CliResult null = test::run_cli(
      {"align", "--audio", dir.file("take.wav"), "--text", dir.file("take.txt"), "--out", "/dev/null"});
  EXPECT_EQ(null.code, 0) << null.err;
  EXPECT_TRUE(std::filesystem::is_character_file("/dev/null"));
  const test::CliResult folder = test::run_cli({"align", "--audio", dir.file("take.wav"), "--text",
                                                dir.file("take.txt"), "--out", dir.path().string()});
  EXPECT_EQ(folder.code, 1);
  EXPECT_NE(folder.err.find("align --out " + dir.path().string() + ": is a folder"), std::string::npos)
      << folder.err;

  const test::CliResult both =
      test::run_cli({"align", "--audio", dir.file("take.wav"), "--out", dir.file("b.TextGrid")});
  EXPECT_NE(both.code, 0);
  EXPECT_NE(both.err.find("--text FILE or --transcript TEXT"), std::string::npos) << both.err;
}

}  // namespace
}  // namespace phonemenet
