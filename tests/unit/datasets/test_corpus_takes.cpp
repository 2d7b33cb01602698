// Live Link Face export folders (one folder per take: CSV, .mov with the take's audio, take.json) and
// data.alignments: auto, which aligns takes that have a transcript and audio but no TextGrid.
//
//   llf/S01/Slate_1_iPhone/   Slate_1_iPhone.csv  _neutral.csv (ignored)  frame_log.csv (ignored)
//                             Slate_1_iPhone.mov (audio)  Slate_1_iPhone.txt  take.json  thumbnail.jpg
//       Slate_2_iPhone/       only Slate_2_iPhone_cal.csv (the calibrated export is the take)
//       Slate_3_iPhone/       no transcript                  → skipped, with the reason
//       Slate_4_iPhone/       .mov without an audio stream   → skipped, with the reason
//       Slate_5_iPhone/       take.json + frame_log.csv only (MetaHuman Animator) → skipped
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>

#include "datasets/cache.h"
#include "datasets/corpus.h"
#include "datasets/corpus_audio.h"
#include "datasets/inspect.h"
#include "datasets/synthetic/corpus_writer.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/process.h"
#include "phonemenet/formats/audio_input.h"
#include "phonemenet/formats/textgrid.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

namespace fs = std::filesystem;
using test::TempDir;
using test::write_file;

// A .mov of `seconds` of grey video with `wav` as its AAC audio ("" = no audio stream).
void make_mov(const std::string& out, const std::string& wav, double seconds, const std::string& log) {
  std::vector<std::string> argv = {"/usr/bin/ffmpeg",
                                   "-nostdin",
                                   "-v",
                                   "error",
                                   "-f",
                                   "lavfi",
                                   "-i",
                                   "color=c=gray:s=32x32:r=30:d=" + std::to_string(seconds)};
  if (!wav.empty()) argv.insert(argv.end(), {"-i", wav, "-c:a", "aac", "-shortest"});
  argv.insert(argv.end(), {"-c:v", "mpeg4", "-y", out});
  ASSERT_EQ(run_program(argv, log), 0) << test::read_file(log);
}

struct Source {
  std::string csv, txt, wav, textgrid, id;
};

// A one-subject synthetic arkit corpus with audio; its takes are the raw material of the exports.
std::vector<Source> synth_takes(const TempDir& dir, int sentences) {
  synth::SynthOptions o;
  o.out = dir.file("src");
  o.kind = synth::CorpusKind::kMulti;
  o.subjects = 1;
  o.sentences = sentences;
  o.progress = false;
  synth::synthesize_corpus(o);
  std::vector<Source> out;
  for (const auto& e : fs::directory_iterator(fs::path(o.out) / "subjects" / "S01")) {
    if (e.path().extension() != ".csv") continue;
    fs::path p = e.path();
    out.push_back({p.string(), fs::path(p).replace_extension(".txt").string(),
                   fs::path(p).replace_extension(".wav").string(),
                   fs::path(p).replace_extension(".TextGrid").string(), p.stem().string()});
  }
  std::sort(out.begin(), out.end(), [](const Source& a, const Source& b) { return a.id < b.id; });
  return out;
}

double seconds_of(const std::string& wav) {
  return load_speech(wav, kSpeechSampleRate, false).seconds();
}

TEST(LiveLinkExports, TakeFoldersPrepareWithAlignmentsFromTheirAudio) {
  TempDir dir("llfexport");
  const std::vector<Source> src = synth_takes(dir, 4);
  ASSERT_GE(src.size(), 4u);
  const fs::path root = dir.path() / "llf";
  auto take = [&](int n) {
    const fs::path t = root / "S01" / ("Slate_" + std::to_string(n) + "_iPhone");
    fs::create_directories(t);
    return t;
  };
  const std::string log = dir.file("ffmpeg.log");
  // 1: the app's full export, transcript added.
  fs::path t1 = take(1);
  fs::copy_file(src[0].csv, t1 / "Slate_1_iPhone.csv");
  write_file((t1 / "Slate_1_iPhone_neutral.csv").string(), "not a take\n");  // would fail if read
  write_file((t1 / "frame_log.csv").string(), "Timecode,Frame\n");
  write_file((t1 / "take.json").string(), R"({"slateName": "Slate", "takeNumber": 1, "frames": 300})");
  write_file((t1 / "thumbnail.jpg").string(), "\xff\xd8\xff");
  make_mov((t1 / "Slate_1_iPhone.mov").string(), src[0].wav, seconds_of(src[0].wav) + 1, log);
  fs::copy_file(src[0].txt, t1 / "Slate_1_iPhone.txt");
  // 2: only the calibrated CSV.
  fs::path t2 = take(2);
  fs::copy_file(src[1].csv, t2 / "Slate_2_iPhone_cal.csv");
  write_file((t2 / "take.json").string(), R"({"slateName": "Slate", "takeNumber": 2})");
  make_mov((t2 / "Slate_2_iPhone.mov").string(), src[1].wav, seconds_of(src[1].wav) + 1, log);
  fs::copy_file(src[1].txt, t2 / "notes.txt");  // the only .txt: the transcript
  // 3: no transcript.
  fs::path t3 = take(3);
  fs::copy_file(src[2].csv, t3 / "Slate_3_iPhone.csv");
  make_mov((t3 / "Slate_3_iPhone.mov").string(), src[2].wav, seconds_of(src[2].wav) + 1, log);
  // 4: recorded without sound.
  fs::path t4 = take(4);
  fs::copy_file(src[3].csv, t4 / "Slate_4_iPhone.csv");
  fs::copy_file(src[3].txt, t4 / "Slate_4_iPhone.txt");
  make_mov((t4 / "Slate_4_iPhone.mov").string(), "", 2, log);
  // 5: a MetaHuman Animator take: no blendshape CSV.
  fs::path t5 = take(5);
  write_file((t5 / "take.json").string(), "{}");
  write_file((t5 / "frame_log.csv").string(), "Timecode,Frame\n");

  DataConfig d;
  d.root = root.string();
  d.format = "arkit";
  d.split_ratios = {1.0, 0.0, 0.0};
  // Without data.alignments: auto the takes lacking a TextGrid are problems that say what to set.
  PN_EXPECT_THROW_WITH(build_corpus(d), DataError,
                       "set data.alignments: auto to align Slate_1_iPhone.txt to Slate_1_iPhone.mov");

  d.alignments = "auto";
  const PrepareResult r = prepare_corpus(d, dir.file("cache/corpus.pncache"));
  const PreparedCorpus& pc = r.corpus;
  EXPECT_EQ(pc.utterances, 2);
  EXPECT_EQ(pc.subjects, (std::vector<std::string>{"S01"}));
  std::map<std::string, std::string> skipped;
  for (const auto& s : pc.skipped) skipped[fs::path(s.file).filename().string()] = s.reason;
  ASSERT_EQ(skipped.size(), 3u);
  EXPECT_NE(skipped["Slate_3_iPhone"].find("has no transcript (.txt) and no TextGrid"), std::string::npos);
  EXPECT_NE(skipped["Slate_4_iPhone.mov"].find("cannot be aligned"), std::string::npos);
  EXPECT_NE(skipped["Slate_4_iPhone.mov"].find("no audio stream"), std::string::npos);
  EXPECT_NE(skipped["Slate_5_iPhone"].find("no blendshape CSV"), std::string::npos);
  const nlohmann::json j = corpus_summary_json(pc);
  EXPECT_EQ(j["skipped"], 3);
  EXPECT_EQ(j["alignments"]["derived"], 2);

  // The derived TextGrids are written (MFA layout) and agree with the takes' true alignments.
  for (int k = 0; k < 2; ++k) {
    const std::string id = "S01/Slate_" + std::to_string(k + 1) + "_iPhone";
    const fs::path tg_file = dir.path() / "cache" / "alignments" / (id + ".TextGrid");
    ASSERT_TRUE(fs::exists(tg_file)) << tg_file;
    const TextGrid got = read_textgrid(tg_file.string()),
                   truth = read_textgrid(src[static_cast<size_t>(k)].textgrid);
    std::vector<TextGridInterval> gw, tw;
    for (const auto& iv : got.tiers.at(0).intervals)
      if (!iv.text.empty()) gw.push_back(iv);
    for (const auto& iv : truth.tiers.at(0).intervals)
      if (!iv.text.empty()) tw.push_back(iv);
    ASSERT_EQ(gw.size(), tw.size()) << id;
    std::vector<double> err;
    for (size_t w = 0; w < gw.size(); ++w) {
      EXPECT_EQ(gw[w].text, tw[w].text);
      err.push_back(std::abs(gw[w].xmin - tw[w].xmin));
      err.push_back(std::abs(gw[w].xmax - tw[w].xmax));
    }
    std::sort(err.begin(), err.end());
    EXPECT_LT(err[err.size() / 2], 0.05) << id;
    // The utterance carries the take's words.
    const auto it = std::find_if(pc.samples.begin(), pc.samples.end(),
                                 [&](const Sample& s) { return s.utterance == id; });
    ASSERT_NE(it, pc.samples.end()) << id;
    EXPECT_FALSE(it->phones.empty());
  }
  // The baselines read the same audio from the .mov.
  const CorpusIndex idx = index_corpus(d);
  ASSERT_EQ(idx.utterances.size(), 3u);  // 1, 2 and the silent 4 (skipped only when aligning)
  EXPECT_EQ(fs::path(utterance_audio_file(idx, idx.utterances[0])).filename(), "Slate_1_iPhone.mov");
  // Prepared again: from the cache, same summary.
  const PrepareResult again = prepare_corpus(d, dir.file("cache/corpus.pncache"));
  EXPECT_TRUE(again.from_cache);
  EXPECT_EQ(corpus_summary_json(again.corpus)["alignments"]["derived"], 2);
  EXPECT_EQ(again.corpus.skipped.size(), 3u);

  // The silent take with a TextGrid: an utterance (the alignment needs no sound), listed as having no
  // audio for the audio-driven baselines.
  fs::copy_file(src[3].textgrid, t4 / "Slate_4_iPhone.TextGrid");
  const PreparedCorpus with4 = prepare_corpus(d, dir.file("cache/corpus.pncache")).corpus;
  EXPECT_EQ(with4.utterances, 3);
  EXPECT_EQ(with4.skipped.size(), 2u);
  const ChunkAudio audio = load_chunk_audio(with4, d, {Split::kTrain}, 3);
  EXPECT_EQ(audio.utterances, 2);
  ASSERT_EQ(audio.missing.size(), 1u);
  EXPECT_NE(audio.missing[0].reason.find("Slate_4_iPhone.mov: the file has no audio stream"),
            std::string::npos)
      << audio.missing[0].reason;
}

TEST(LiveLinkExports, LayoutsAndBadFolders) {
  TempDir dir("llflayout");
  const std::vector<Source> src = synth_takes(dir, 2);
  // Take folders straight under the root: one subject, named in corpus.yaml.
  const fs::path root = dir.path() / "flat";
  for (int k = 0; k < 2; ++k) {
    const fs::path t = root / ("Take_" + std::to_string(k));
    fs::create_directories(t);
    fs::copy_file(src[static_cast<size_t>(k)].csv, t / ("Take_" + std::to_string(k) + ".csv"));
    fs::copy_file(src[static_cast<size_t>(k)].textgrid, t / ("Take_" + std::to_string(k) + ".TextGrid"));
    write_file((t / "take.json").string(), "{}");
  }
  write_file((root / "corpus.yaml").string(), "subject: ana\n");
  DataConfig d;
  d.root = root.string();
  d.format = "arkit";
  d.split_ratios = {1.0, 0.0, 0.0};
  const PreparedCorpus pc = build_corpus(d);
  EXPECT_EQ(pc.subjects, (std::vector<std::string>{"ana"}));
  EXPECT_EQ(pc.utterances, 2);
  EXPECT_EQ(pc.samples.front().utterance.rfind("ana/Take_", 0), 0u) << pc.samples.front().utterance;

  // `data inspect` of one take folder, and of the tree.
  const nlohmann::json one = inspect_corpus_json((root / "Take_0").string());
  EXPECT_EQ(one["kind"], "take folder");
  EXPECT_EQ(one["utterances"], 1);
  EXPECT_EQ(fs::path(one["files"]["csv"].get<std::string>()).filename(), "Take_0.csv");
  EXPECT_EQ(inspect_corpus_json(root.string())["utterances"], 2);

  // Damaged take.json: a problem naming the file and the parser's message.
  write_file((root / "Take_1" / "take.json").string(), "{\"slateName\": ");
  PN_EXPECT_THROW_WITH(build_corpus(d), DataError, "take.json: unreadable take metadata");
  write_file((root / "Take_1" / "take.json").string(), "{}");
  // Two plain CSVs: which one is the take cannot be told.
  fs::copy_file(src[0].csv, root / "Take_1" / "other.csv");
  PN_EXPECT_THROW_WITH(build_corpus(d), DataError, "several blendshape CSVs, cannot tell which is the take");
  fs::remove(root / "Take_1" / "other.csv");
  // A .mov that is not a video: ffmpeg's message, naming the file.
  fs::copy_file(src[1].txt, root / "Take_1" / "Take_1.txt");
  fs::remove(root / "Take_1" / "Take_1.TextGrid");
  write_file((root / "Take_1" / "Take_1.mov").string(), "not a movie");
  d.alignments = "auto";
  PN_EXPECT_THROW_WITH(build_corpus(d), DataError, "Take_1.mov: ffmpeg could not read its audio");
}

}  // namespace
}  // namespace phonemenet
