// Corpus-level handling of real captures (tests/data/corpus/llf_real): repaired takes, takes split at
// long gaps, masked gaps, strict refusal, repair summaries (and their cache round trip); the BEAT
// loader on a hand-written fixture; split_file: auto and relative split paths; the rig fingerprint.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "datasets/cache.h"
#include "datasets/corpus.h"
#include "datasets/inspect.h"
#include "datasets/torch_dataset.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"
#include "tests/support.h"

namespace phonemenet {
namespace corpus_repairs_test_detail {

namespace fs = std::filesystem;

DataConfig real_config() {
  DataConfig d;
  d.root = test::test_data("corpus/llf_real");
  d.format = "arkit";
  d.skip_invalid = true;  // take2 cannot be split
  d.split_ratios = {1.0, 0.0, 0.0};
  return d;
}

const Sample* find(const PreparedCorpus& pc, const std::string& id) {
  for (const auto& s : pc.samples)
    if (s.utterance == id) return &s;
  return nullptr;
}

}  // namespace corpus_repairs_test_detail

using corpus_repairs_test_detail::find;
using corpus_repairs_test_detail::real_config;

TEST(CaptureRepairs, RealTakeIsRepairedAndSplitBetweenWords) {
  const PreparedCorpus pc = build_corpus(real_config());
  // take1 -> two utterances at the tracking-loss pause; take2 (gap inside "world") listed as invalid.
  ASSERT_EQ(pc.samples.size(), 2u);
  EXPECT_EQ(pc.utterances, 2);
  const Sample* a = find(pc, "R01/take1#1");
  const Sample* b = find(pc, "R01/take1#2");
  ASSERT_TRUE(a && b);
  EXPECT_EQ(a->num_frames(), 15);  // frames [0, 15) before the 9-row tracking-loss run
  EXPECT_EQ(b->num_frames(), 15);  // frames [24, 39)
  ASSERT_EQ(a->words.size(), 1u);
  EXPECT_EQ(a->words[0].text, "hello");
  ASSERT_EQ(b->words.size(), 1u);
  EXPECT_EQ(b->words[0].text, "world");
  EXPECT_EQ(b->words[0].start, 0);
  EXPECT_EQ(a->text, "hello world");  // both parts keep the take's sentence (one split)
  int64_t dur = 0;
  for (int64_t d : b->durations) dur += d;
  EXPECT_EQ(dur, b->num_frames());
  const int jaw = arkit_index("jawOpen"), eye = arkit_index("eyeLookOutLeft");
  EXPECT_NEAR(b->weights[0][jaw].item<float>(), 0.24f, 1e-5);
  EXPECT_NEAR(b->weights[6][jaw].item<float>(), 0.30f, 1e-5);  // the dropped row, interpolated
  EXPECT_EQ(a->weights[3][eye].item<float>(), 1.0f);           // 1.04 clamped
  ASSERT_EQ(pc.skipped.size(), 1u);
  EXPECT_NE(pc.skipped[0].file.find("take2.csv"), std::string::npos);
  EXPECT_NE(pc.skipped[0].reason.find("lies inside the word 'world'"), std::string::npos)
      << pc.skipped[0].reason;

  // Every repair is counted in the summary.
  const nlohmann::json r = corpus_summary_json(pc)["repairs"];
  EXPECT_EQ(r["takes_repaired"], 1);
  EXPECT_EQ(r["clamped"]["eyeLookOutLeft"], 2);
  EXPECT_EQ(r["clamped_total"], 2);
  EXPECT_EQ(r["tracking_loss_rows"], 9);
  EXPECT_EQ(r["duplicate_rows"], 1);
  EXPECT_EQ(r["rows_removed"], 10);
  EXPECT_EQ(r["dropped_frames"], 1);
  EXPECT_EQ(r["filled_frames"], 1);
  EXPECT_EQ(r["gaps"], 2);
  EXPECT_EQ(r["gaps_split"], 1);
  EXPECT_EQ(r["invalid_frames"], 9);
  EXPECT_EQ(r["takes_split"], 1);
  ASSERT_EQ(r["takes"].size(), 1u);
  EXPECT_EQ(r["takes"][0]["utterance"], "R01/take1");
  EXPECT_EQ(r["takes"][0]["segments"], 2);
  EXPECT_NE(corpus_summary_text(pc).find("9 tracking loss"), std::string::npos);

  // The cache keeps the summary.
  const PreparedCorpus back = parse_corpus_cache(encode_corpus_cache(pc, "fp"), "c");
  EXPECT_EQ(corpus_summary_json(back)["repairs"], r);
}

TEST(CaptureRepairs, MaskPolicyKeepsTheTakeWithInvalidFrames) {
  DataConfig d = real_config();
  d.gap_policy = "mask";
  const PreparedCorpus pc = build_corpus(d);
  ASSERT_EQ(pc.samples.size(), 2u);  // both takes kept whole
  EXPECT_TRUE(pc.skipped.empty());
  const Sample* t2 = find(pc, "R01/take2");
  ASSERT_TRUE(t2);
  ASSERT_TRUE(t2->valid.defined());
  EXPECT_EQ(t2->valid.numel(), 39);
  EXPECT_EQ((~t2->valid).sum().item<int64_t>(), 8);  // rows 26..33
  EXPECT_FALSE(t2->valid[26].item<bool>());
  EXPECT_TRUE(t2->valid[25].item<bool>());
  const nlohmann::json r = corpus_summary_json(pc)["repairs"];
  EXPECT_EQ(r["gaps_masked"], 2);
  EXPECT_EQ(r["masked_frames"], 17);
  // Masks survive chunking and the cache.
  const std::vector<Sample> chunks = chunk_sample(*t2, 30);  // cut in the pause before "world"
  ASSERT_EQ(chunks.size(), 2u);
  int64_t invalid = 0;
  for (const auto& c : chunks)
    if (c.valid.defined()) invalid += (~c.valid).sum().item<int64_t>();
  EXPECT_EQ(invalid, 8);
  const PreparedCorpus back = parse_corpus_cache(encode_corpus_cache(pc, "fp"), "c");
  const Sample* b2 = find(back, "R01/take2");
  ASSERT_TRUE(b2 && b2->valid.defined());
  EXPECT_TRUE(torch::equal(b2->valid, t2->valid));

  // Batches carry the mask as loss_mask (frame_mask stays the padding mask).
  auto shared = std::make_shared<const PreparedCorpus>(pc);
  CorpusDataset ds(
      shared, Split::kTrain, nullptr,
      [](const std::vector<std::string>& phones) { return std::vector<int64_t>(phones.size(), 1); }, 0,
      /*keep_weights=*/true);
  size_t k2 = 0;
  for (size_t i = 0; i < *ds.size(); ++i)
    if (ds.sample(i).utterance == "R01/take2") k2 = i;
  const CorpusBatch b = ds.get_batch({0, 1});
  ASSERT_TRUE(b.loss_mask.defined());
  ASSERT_EQ(b.loss_mask.sizes(), b.frame_mask.sizes());
  const int64_t row = static_cast<int64_t>(k2);
  EXPECT_EQ(b.frame_mask[row].sum().item<int64_t>(), 39);
  EXPECT_EQ(b.loss_mask[row].sum().item<int64_t>(), 31);  // 39 frames − 8 unmeasured
  EXPECT_FALSE(b.loss_mask[row][26].item<bool>());
  EXPECT_TRUE(b.loss_mask[row][25].item<bool>());
  // The other take (its own tracking-loss run masked): 17 unmeasured frames in all.
  EXPECT_EQ((b.frame_mask.logical_and(b.loss_mask.logical_not())).sum().item<int64_t>(), 17);
}

TEST(CaptureRepairs, StrictRefusesWithTheReaderMessages) {
  DataConfig d = real_config();
  d.strict = true;
  d.skip_invalid = false;
  PN_EXPECT_THROW_WITH(build_corpus(d), DataError,
                       "take1.csv:5: column 'EyeLookOutLeft': ARKit weight outside [0, 1], got '1.0400'");
  PN_EXPECT_THROW_WITH(build_corpus(d), DataError,
                       "take2.csv:28: wrong number of cells: 2 cells, header has 5");
}

TEST(CaptureRepairs, InspectReportsTakeRepairsAndCorpusSums) {
  const nlohmann::json t = inspect_path(test::test_data("llf/dropped_frames.csv"));
  EXPECT_EQ(t["kind"], "llf_csv");
  EXPECT_EQ(t["frames"], 30);
  EXPECT_EQ(t["fps"], 30.0);
  EXPECT_NEAR(t["seconds"].get<double>(), 1.0, 1e-9);
  EXPECT_EQ(t["repairs"]["dropped_frames"], 9);
  EXPECT_EQ(t["repairs"]["gaps"][0]["frame"], 6);
  EXPECT_EQ(t["repairs"]["gaps"][0]["frames"], 1);
  EXPECT_EQ(t["segments"].size(), 2u);
  InspectOptions strict;
  strict.strict = true;
  PN_EXPECT_THROW_WITH(inspect_path(test::test_data("llf/dropped_frames.csv"), strict), FormatError,
                       "inconsistent timecode delta");
  const nlohmann::json c = inspect_path(test::test_data("corpus/llf_real"));
  EXPECT_EQ(c["kind"], "corpus");
  EXPECT_EQ(c["repairs"]["takes_repaired"], 1);
  EXPECT_EQ(c["problems"].size(), 1u);  // take2
}

TEST(BeatCorpus, HandWrittenFixtureLoadsAt30Fps) {
  DataConfig d;
  d.root = test::test_data("corpus/beat");
  d.format = "beat";
  d.split_ratios = {1.0, 0.0, 0.0};
  const PreparedCorpus pc = build_corpus(d);
  ASSERT_EQ(pc.samples.size(), 1u);
  const Sample& s = pc.samples[0];
  EXPECT_EQ(pc.motion_kind, "weights");
  EXPECT_EQ(s.utterance, "2_scott/2_scott_0_1_1");
  EXPECT_EQ(s.text, "bad");
  EXPECT_EQ(s.num_frames(), 15);  // 0.5 s at 30 fps; 30 rows at 60 fps
  ASSERT_EQ(s.words.size(), 1u);
  EXPECT_EQ(s.words[0].start, 3);
  EXPECT_EQ(s.words[0].end, 12);
  const int jaw = arkit_index("jawOpen"), blink = arkit_index("eyeBlinkLeft"),
            tongue = arkit_index("tongueOut");
  for (int64_t t = 0; t < 15; ++t) {
    EXPECT_NEAR(s.weights[t][jaw].item<float>(), 2 * t / 100.0, 1e-6) << t;  // 60 -> 30 fps is [::2]
    EXPECT_FLOAT_EQ(s.weights[t][blink].item<float>(), 0.25f);
    EXPECT_EQ(s.weights[t][tongue].item<float>(), 0.0f);
  }
  const nlohmann::json j = inspect_path(d.root);
  EXPECT_EQ(j["format"], "beat");
  EXPECT_EQ(j["frames"], 15);
  EXPECT_TRUE(j["problems"].empty()) << j.dump();
}

TEST(SplitFile, AutoUsesRootSplitsYamlAndRelativePathsResolve) {
  namespace fs = std::filesystem;
  test::TempDir dir("splitauto");
  const fs::path root = dir.path() / "corpus", cfg = dir.path() / "experiments";
  fs::create_directories(root);
  fs::create_directories(cfg);
  DataConfig d;
  d.root = root.string();
  EXPECT_EQ(resolve_split_file(d), "");  // auto without ROOT/splits.yaml: ratios
  write_file_bytes((root / "splits.yaml").string(), "train: [a]\n");
  EXPECT_EQ(resolve_split_file(d), (root / "splits.yaml").string());
  d.split_file = "ratios";
  EXPECT_EQ(resolve_split_file(d), "");
  d.split_file = "";
  EXPECT_EQ(resolve_split_file(d), "");
  d.split_file = "splits.yaml";  // relative: under the root first
  EXPECT_EQ(resolve_split_file(d), (root / "splits.yaml").string());
  write_file_bytes((cfg / "held_out.txt").string(), "train a\n");
  d.split_file = "held_out.txt";
  d.config_dir = cfg.string();  // then beside the config file
  EXPECT_EQ(resolve_split_file(d), (cfg / "held_out.txt").string());
  d.split_file = "nowhere.yaml";
  PN_EXPECT_THROW_WITH(resolve_split_file(d), DataError, "data.split_file 'nowhere.yaml': not found (tried");
}

TEST(CacheFingerprint, CoversTheRigFolderContents) {
  namespace fs = std::filesystem;
  test::TempDir dir("rigfp");
  const fs::path rig = dir.path() / "rig";
  fs::create_directories(rig);
  write_file_bytes((rig / "rig.yaml").string(), "a: 1\n");
  DataConfig d;
  d.root = dir.path().string();
  d.format = "meshes";
  d.rig = rig.string();
  CorpusIndex idx;
  const std::string before = corpus_fingerprint(d, idx);
  EXPECT_EQ(corpus_fingerprint(d, idx), before);
  write_file_bytes((rig / "shape.obj").string(), "v 0 0 0\n");
  EXPECT_NE(corpus_fingerprint(d, idx), before);
}

}  // namespace phonemenet

namespace phonemenet {

TEST(CaptureRepairsCli, InspectAndPrepareReportRepairsAndStrictRefuses) {
  test::TempDir dir("cli_repairs");
  const std::string take = test::test_data("llf/tracking_loss.csv");
  test::CliResult r = test::run_cli({"data", "inspect", take});
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["frames"], 30);
  EXPECT_EQ(j["repairs"]["rows_removed"], 12);
  EXPECT_EQ(j["repairs"]["gaps"][0]["frame"], 10);
  EXPECT_EQ(j["repairs"]["gaps"][0]["frames"], 12);
  r = test::run_cli({"data", "inspect", "--strict", take});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("wrong number of cells: 2 cells"), std::string::npos) << r.err;

  const std::string cfg = dir.file("exp.yaml");
  test::write_file(cfg,
                   "data:\n  root: " + test::test_data("corpus/llf_real") +
                       "\n  format: arkit\n  skip_invalid: true\n  split_ratios: [1, 0, 0]\nrun:\n  dir: " +
                       dir.file("run") + "\n");
  r = test::run_cli({"data", "prepare", "--config", cfg});
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json p = nlohmann::json::parse(r.out);
  EXPECT_EQ(p["utterances"], 2);
  EXPECT_EQ(p["repairs"]["rows_removed"], 10);
  EXPECT_EQ(p["repairs"]["clamped"]["eyeLookOutLeft"], 2);
  EXPECT_EQ(p["repairs"]["takes_split"], 1);
  r = test::run_cli({"data", "prepare", "--config", cfg, "--strict", "--set", "data.skip_invalid=false"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("ARKit weight outside [0, 1], got '1.0400'"), std::string::npos) << r.err;
}

TEST(CaptureRepairsCli, SynthThenPrepareWithAnotherRootNeedsNoSplitFile) {
  test::TempDir dir("synth_root");
  const std::string root = dir.file("corpus");
  test::CliResult r = test::run_cli({"data", "synth", "--out", root, "--kind", "multi", "--subjects", "2",
                                     "--sentences", "4", "--seed", "3"});
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string quickstart = test::test_data("../../experiments/quickstart.yaml");
  r = test::run_cli({"data", "prepare", "--config", quickstart, "--set", "data.root=" + root, "--set",
                     "run.dir=" + dir.file("run")});
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json p = nlohmann::json::parse(r.out);
  EXPECT_EQ(p["utterances"], 8);
  EXPECT_EQ(p["repairs"]["takes_repaired"], 0);
}

}  // namespace phonemenet
