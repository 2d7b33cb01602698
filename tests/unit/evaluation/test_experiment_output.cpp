// The folders evaluate / experiment run write (their markers, a user's folder refused), the record of a
// seed's evaluation inputs (what changed, a damaged results.json), and seeds that must not wrap.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "evaluation/experiment_output.h"
#include "evaluation/experiment_runner.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

namespace fs = std::filesystem;

std::vector<std::string> listing(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

TEST(ReportFolder, ForeignFoldersAreRefusedOursEmptyAndNewAreTaken) {
  test::TempDir dir("report_folder");
  // New and empty folders are taken; claiming writes the marker.
  EXPECT_NO_THROW(check_report_folder(dir.file("new"), ReportFolder::kEvaluation, "evaluate --out"));
  EXPECT_FALSE(fs::exists(dir.file("new")));
  fs::create_directories(dir.file("empty"));
  claim_report_folder(dir.file("empty"), ReportFolder::kEvaluation, "evaluate --out");
  EXPECT_TRUE(fs::exists(dir.file("empty/.phonemenet-evaluate")));
  EXPECT_NE(read_file_bytes(dir.file("empty/.phonemenet-evaluate")).find("phonemenet evaluate"),
            std::string::npos);
  EXPECT_NO_THROW(check_report_folder(dir.file("empty"), ReportFolder::kEvaluation, "evaluate --out"));
  // An evaluation's folder is not an experiment's, and the other way round.
  PN_EXPECT_THROW_WITH(
      check_report_folder(dir.file("empty"), ReportFolder::kExperiment, "experiment run --out"), DataError,
      "was written by phonemenet evaluate (.phonemenet-evaluate)");
  // The user's table.md: refused, naming it, and left alone.
  fs::create_directories(dir.file("mine"));
  test::write_file(dir.file("mine/notes.txt"), "x\n");
  test::write_file(dir.file("mine/table.md"), "my table\n");
  for (const ReportFolder kind : {ReportFolder::kEvaluation, ReportFolder::kExperiment})
    PN_EXPECT_THROW_WITH(claim_report_folder(dir.file("mine"), kind, "--out"), DataError,
                         "mine/table.md' and was not written by phonemenet");
  EXPECT_EQ(listing(dir.file("mine")), (std::vector<std::string>{"notes.txt", "table.md"}));
  // A results.json that is not an evaluation's (no protocol) is the user's too; a file as --out is refused.
  fs::create_directories(dir.file("json"));
  test::write_file(dir.file("json/results.json"), "{\"methods\": {}}\n");
  PN_EXPECT_THROW_WITH(check_report_folder(dir.file("json"), ReportFolder::kEvaluation, "evaluate --out"),
                       DataError, "results.json' and was not written");
  PN_EXPECT_THROW_WITH(
      check_report_folder(dir.file("mine/table.md"), ReportFolder::kEvaluation, "evaluate --out"), DataError,
      "exists and is not a folder");
  // Outputs from before the markers are recognised by what only that command writes.
  fs::create_directories(dir.file("old_eval"));
  test::write_file(dir.file("old_eval/table.md"), "| zero |\n");
  test::write_file(dir.file("old_eval/results.json"),
                   "{\"methods\": {}, \"protocol\": {}, \"sequences\": 3, \"frames\": 90}\n");
  EXPECT_NO_THROW(claim_report_folder(dir.file("old_eval"), ReportFolder::kEvaluation, "evaluate --out"));
  EXPECT_TRUE(fs::exists(dir.file("old_eval/.phonemenet-evaluate")));
  fs::create_directories(dir.file("old_exp"));
  test::write_file(dir.file("old_exp/experiment.json"),
                   "{\"spec\": \"t.yaml\", \"scale\": \"tiny\", \"seeds\": 1, \"jobs\": {}}\n");
  EXPECT_NO_THROW(
      check_report_folder(dir.file("old_exp"), ReportFolder::kExperiment, "experiment run --out"));
}

/// Inputs as experiment_runner.cpp records them, with their fingerprint.
nlohmann::json inputs(int64_t samples, const std::vector<std::string>& methods, const std::string& ck) {
  nlohmann::json in;
  in["evaluate"] = {{"samples", samples}, {"diversity_pairs", samples / 2}, {"plot_sequences", 0}};
  in["config"] = "00aa";
  in["methods"] = nlohmann::json::object();
  for (const auto& m : methods)
    in["methods"][m] = {{"stage", "phonemenet"}, {"diagnose", false}, {"config", "c"}};
  in["checkpoints"] = {{"seed_0/a/phonemenet/checkpoints/best.pt", ck}};
  in["fingerprint"] = hex64(fnv1a_64(in.dump()));
  return in;
}

TEST(EvaluationStaleness, NamesWhatChangedAndTakesADamagedFileForStale) {
  test::TempDir dir("staleness");
  const std::string path = dir.file("results.json");
  const std::vector<std::string> rows = {"zero", "phoneme_mean", "a", "b"};
  nlohmann::json have;
  EXPECT_EQ(evaluation_staleness(path, inputs(2, {"a", "b"}, "1:x"), rows, have),
            "it has no results.json yet");
  nlohmann::json r;
  for (const auto& m : rows) r["methods"][m] = {{"per_sequence", nlohmann::json::object()}};
  r["inputs"] = inputs(2, {"a", "b"}, "1:x");
  const std::string good = r.dump(2);
  test::write_file(path, good);
  EXPECT_EQ(evaluation_staleness(path, inputs(2, {"a", "b"}, "1:x"), rows, have), "");
  EXPECT_EQ(have, r);
  EXPECT_NE(evaluation_staleness(path, inputs(4, {"a", "b"}, "1:x"), rows, have)
                .find("the spec's evaluate section changed (diversity_pairs 1 -> 2, samples 2 -> 4)"),
            std::string::npos);
  EXPECT_EQ(evaluation_staleness(path, inputs(2, {"a"}, "1:x"), {"zero", "phoneme_mean", "a"}, have),
            "method b was removed");
  EXPECT_EQ(evaluation_staleness(path, inputs(2, {"a", "b", "c"}, "1:x"), rows, have), "method c was added");
  EXPECT_EQ(evaluation_staleness(path, inputs(2, {"a", "b"}, "1:y"), rows, have),
            "checkpoint seed_0/a/phonemenet/checkpoints/best.pt changed");
  // Damaged: cut short, no record of its inputs, a row missing.
  test::write_file(path, good.substr(0, good.size() / 2));
  EXPECT_NE(evaluation_staleness(path, inputs(2, {"a", "b"}, "1:x"), rows, have).find("is damaged"),
            std::string::npos);
  nlohmann::json no_inputs = r;
  no_inputs.erase("inputs");
  test::write_file(path, no_inputs.dump());
  EXPECT_NE(
      evaluation_staleness(path, inputs(2, {"a", "b"}, "1:x"), rows, have).find("no record of its inputs"),
      std::string::npos);
  nlohmann::json no_row = r;
  no_row["methods"].erase("b");
  test::write_file(path, no_row.dump());
  EXPECT_NE(evaluation_staleness(path, inputs(2, {"a", "b"}, "1:x"), rows, have).find("no row 'b'"),
            std::string::npos);
}

TEST(EvaluationStaleness, FileChecksumFollowsTheContent) {
  test::TempDir dir("checksum");
  test::write_file(dir.file("a.pt"), "abc");
  const std::string a = file_checksum(dir.file("a.pt"));
  EXPECT_EQ(a, "3:" + hex64(fnv1a_64(std::string("abc"))));
  test::write_file(dir.file("a.pt"), "abd");
  EXPECT_NE(file_checksum(dir.file("a.pt")), a);
  PN_EXPECT_THROW_WITH(file_checksum(dir.file("none.pt")), DataError, "none.pt");
}

// A negative seed is refused with the file, the key and the value, not wrapped to 2^64 - |seed|.
TEST(SeedKeys, NegativeSeedsAreConfigErrors) {
  test::TempDir dir("seeds");
  test::write_file(dir.file("spec.yaml"),
                   "corpus:\n  synth: {seed: -5}\nmethods:\n  a: {stage: phonemenet}\n");
  ExperimentRunOptions o;
  o.spec = dir.file("spec.yaml");
  o.out = dir.file("out");
  try {
    run_experiment(o);
    ADD_FAILURE() << "a negative corpus.synth.seed was accepted";
  } catch (const ConfigError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("spec.yaml:2: corpus.synth.seed: expected a seed >= 0, got -5"), std::string::npos)
        << what;
  }
  EXPECT_FALSE(fs::exists(o.out));
  test::write_file(dir.file("x.yaml"), "{}\n");
  test::write_file(
      dir.file("spec.yaml"),
      "scales:\n  tiny:\n    config: x.yaml\n    corpus: {synth: {seed: -1}}\nmethods:\n  a: {}\n");
  PN_EXPECT_THROW_WITH(run_experiment(o), ConfigError,
                       "scales.tiny.corpus.synth.seed: expected a seed >= 0, got -1");
  for (const auto& [kv, key] : std::vector<std::pair<std::string, std::string>>{
           {"run.seed=-3", "run.seed: expected a seed >= 0, got -3"},
           {"data.split_seed=-2", "data.split_seed: expected a seed >= 0, got -2"}}) {
    test::write_file(dir.file("cfg.yaml"), "data:\n  root: x\n");
    PN_EXPECT_THROW_WITH(load_experiment(dir.file("cfg.yaml"), {kv}), ConfigError, key);
  }
}

}  // namespace
}  // namespace phonemenet
