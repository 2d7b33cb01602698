// `phonemenet experiment run experiments/table2.yaml --scale tiny --seeds 2`: every method of the
// paper's Table 2 trained (stage 1 shared per seed), evaluated per seed and tabled with statistics;
// a second call skips everything; a changed config and the runner's own keys are refused.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <yaml-cpp/yaml.h>

#include <filesystem>
#include <iterator>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/strings.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

namespace fs = std::filesystem;

std::string table2() {
  return test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments/table2.yaml";
}

TEST(ExperimentIntegration, Table2AtTinyScaleWithTwoSeeds) {
  test::TempDir dir("experiment");
  const std::string out = dir.file("t2");
  const std::vector<std::string> base = {"--threads", "2",       "experiment", "run",   table2(), "--scale",
                                         "tiny",      "--seeds", "2",          "--out", out};
  // The runner owns run.dir / run.seed / model.vqvae_run / data.cache_dir.
  {
    auto a = base;
    a.insert(a.end(), {"--set", "run.dir=elsewhere"});
    const auto r = test::run_cli(a);
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("run.dir is set by the experiment runner"), std::string::npos) << r.err;
    auto b = base;
    b[6] = "huge";
    const auto s = test::run_cli(b);
    EXPECT_EQ(s.code, 1);
    EXPECT_NE(s.err.find("scale 'huge' is not in its scales (tiny, small, paper)"), std::string::npos)
        << s.err;
  }

  const auto r = test::run_cli(base);
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json summary = nlohmann::json::parse(r.out);
  EXPECT_EQ(summary["seeds"], 2);
  // A line of progress per run, with its estimate.
  EXPECT_NE(r.err.find("experiment [2/18] seed 0 PhonemeNet (phonemenet): trained in"), std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("(estimate "), std::string::npos);

  const nlohmann::json res = nlohmann::json::parse(read_file_bytes(out + "/results.json"));
  const std::vector<std::string> methods = {
      "zero",           "phoneme_mean",   "PhonemeNet",  "PhonemeNet/vq_recon", "wo_modulation", "wo_mlp",
      "wo_transformer", "repeat_adapter", "no_vq_prior", "FaceFormer",          "CodeTalker"};
  for (const auto& m : methods) {
    ASSERT_TRUE(res["methods"].contains(m)) << m;
    const auto& mve = res["methods"][m]["metrics"]["MVE"];
    EXPECT_EQ(mve["per_seed"].size(), 2u) << m;
    EXPECT_TRUE(mve["mean"].is_number()) << m;
    EXPECT_TRUE(mve["std"].is_number()) << m;
    EXPECT_TRUE(mve["interval_95"][0].is_number()) << m;
    if (m != "PhonemeNet") {
      EXPECT_TRUE(mve["vs_reference"]["p_value"].is_number()) << m;
    }
  }
  // Stochastic methods have their sample metrics; the audio baselines are deterministic.
  EXPECT_TRUE(res["methods"]["wo_mlp"]["metrics"].contains("MEE"));
  EXPECT_FALSE(res["methods"]["FaceFormer"]["metrics"].contains("MEE"));
  // Stage 1 is shared: one per seed, and each stage-2 run names it.
  for (int s = 0; s < 2; ++s) {
    const std::string seed = out + "/seed_" + std::to_string(s);
    EXPECT_TRUE(fs::exists(seed + "/stage1/vqvae/checkpoints/last.pt"));
    const nlohmann::json info = nlohmann::json::parse(read_file_bytes(seed + "/wo_mlp/phonemenet/run.json"));
    EXPECT_EQ(fs::path(info["vqvae_run"].get<std::string>()).lexically_normal(),
              fs::path(seed + "/stage1/vqvae").lexically_normal());
    EXPECT_TRUE(fs::exists(seed + "/eval/results.json"));
  }
  const std::string md = read_file_bytes(out + "/table.md");
  for (const auto& m : methods) EXPECT_NE(md.find("| " + m + " |"), std::string::npos) << m;
  EXPECT_NE(md.find("Paired comparison with **PhonemeNet**"), std::string::npos);
  EXPECT_NE(md.find("Per seed (seeds 0 1)"), std::string::npos);
  EXPECT_TRUE(fs::exists(out + "/table.csv"));
  EXPECT_TRUE(fs::exists(out + "/figures/bars.png"));
  EXPECT_FALSE(fs::exists(out + "/.calibrate"));
  const nlohmann::json plan = nlohmann::json::parse(read_file_bytes(out + "/experiment.json"));
  EXPECT_TRUE(plan["methods"]["CodeTalker"]["parameters"].get<int64_t>() > 0);
  EXPECT_TRUE(plan["jobs"]["seed_1"]["CodeTalker"]["measured_s"].is_number());

  // Again: every run finished, the estimates and the evaluations are reused.
  const auto again = test::run_cli(base);
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_NE(again.err.find("seed 1 CodeTalker (codetalker): finished before, skipped"), std::string::npos)
      << again.err;
  EXPECT_NE(again.err.find("seed 1 evaluation is up to date"), std::string::npos) << again.err;
  EXPECT_EQ(again.err.find("measured the step time"), std::string::npos) << again.err;
  // ... and kept: the rewritten report and plan still show every method's estimate.
  const nlohmann::json plan2 = nlohmann::json::parse(read_file_bytes(out + "/experiment.json"));
  EXPECT_EQ(plan2["methods"], plan["methods"]);
  EXPECT_EQ(plan2["jobs"]["seed_1"]["CodeTalker"]["estimate_s"],
            plan["jobs"]["seed_1"]["CodeTalker"]["estimate_s"]);
  EXPECT_TRUE(plan2["jobs"]["seed_1"]["CodeTalker"]["estimate_s"].is_number());
  EXPECT_EQ(read_file_bytes(out + "/table.md").find("| ? |"), std::string::npos);

  // A changed config for the same folder: the finished runs belong to another experiment.
  auto changed = base;
  changed.insert(changed.end(), {"--set", "train.phonemenet.lr=0.01"});
  const auto c = test::run_cli(changed);
  EXPECT_EQ(c.code, 1);
  EXPECT_NE(c.err.find("was trained with another config"), std::string::npos) << c.err;
  EXPECT_NE(c.err.find("lr:"), std::string::npos) << c.err;
}

/// Restores the working directory at scope exit.
struct InDirectory {
  explicit InDirectory(const std::string& dir) : old(fs::current_path()) { fs::current_path(dir); }
  ~InDirectory() { fs::current_path(old); }
  fs::path old;
};

// experiments/encoder.yaml as its header says, from a folder standing in for the repository root:
// `pretrain encoder --scale tiny --out results/pretrain/tiny`, then the three encoder rows.
TEST(ExperimentIntegration, EncoderRowsWithThePretrainedEncoderAtTinyScale) {
  test::TempDir dir("encoder_rows");
  const std::string src = test::env_or("PHONEMENET_SOURCE_DIR", ".");
  const std::string spec = fs::absolute(src + "/experiments/encoder.yaml").string();
  const std::string pre = fs::absolute(src + "/experiments/pretrain_encoder.yaml").string();
  InDirectory cd(dir.path().string());
  // Without the pretrained file the runner stops before training, naming it and how to make it.
  const std::vector<std::string> run = {"--threads", "2",       "experiment", "run",   spec, "--scale",
                                        "tiny",      "--seeds", "1",          "--out", "enc"};
  const auto missing = test::run_cli(run);
  EXPECT_EQ(missing.code, 1);
  EXPECT_NE(missing.err.find("results/pretrain/tiny/encoder.safetensors"), std::string::npos) << missing.err;
  EXPECT_NE(missing.err.find("pretrain encoder"), std::string::npos) << missing.err;
  fs::remove_all("enc");
  // A scale's `sets` must name a method and may not set the runner's keys.
  for (const auto& [sets, expected] : std::vector<std::pair<std::string, std::string>>{
           {"{nobody: [train.phonemenet.lr=0.1]}", "sets.nobody: not one of the methods"},
           {"{a: [run.seed=3]}", "run.seed is set by the experiment runner"},
           {"{a: [just-text]}", "expected key=value"}}) {
    test::write_file("bad.yaml", "scales:\n  tiny:\n    config: " + src +
                                     "/experiments/scales/tiny.yaml\n    sets: " + sets +
                                     "\nmethods:\n  a: {stage: phonemenet}\n");
    const auto bad =
        test::run_cli({"experiment", "run", "bad.yaml", "--scale", "tiny", "--out", "bad", "--dry-run"});
    EXPECT_EQ(bad.code, 1) << sets;
    EXPECT_NE(bad.err.find(expected), std::string::npos) << bad.err;
  }

  const auto p = test::run_cli({"--threads", "2", "pretrain", "encoder", "--config", pre, "--scale", "tiny",
                                "--out", "results/pretrain/tiny", "--no-progress"});
  ASSERT_EQ(p.code, 0) << p.err;
  const auto r = test::run_cli(run);
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json res = nlohmann::json::parse(read_file_bytes("enc/results.json"));
  for (const char* m : {"pretrained_frozen", "scratch", "random_frozen", "zero", "phoneme_mean"})
    EXPECT_TRUE(res["methods"].contains(m)) << m;
  EXPECT_TRUE(res["methods"]["scratch"]["metrics"]["LVE"]["vs_reference"]["p_value"].is_number());
  auto info = [](const std::string& m) {
    return nlohmann::json::parse(read_file_bytes("enc/seed_0/" + m + "/phonemenet/run.json"));
  };
  const nlohmann::json pf = info("pretrained_frozen"), sc = info("scratch"), rf = info("random_frozen");
  EXPECT_TRUE(pf["text_encoder_frozen"].get<bool>());
  EXPECT_EQ(pf["text_encoder_weights"]["file"], "results/pretrain/tiny/encoder.safetensors");
  EXPECT_EQ(pf["text_encoder_weights"]["metadata"]["format"], "phonemenet-text-encoder");
  EXPECT_FALSE(sc["text_encoder_frozen"].get<bool>());
  EXPECT_FALSE(sc.contains("text_encoder_weights"));
  EXPECT_TRUE(rf["text_encoder_frozen"].get<bool>());
  EXPECT_FALSE(rf.contains("text_encoder_weights"));
  const std::string md = read_file_bytes("enc/table.md");
  for (const char* m : {"pretrained_frozen", "scratch", "random_frozen"})
    EXPECT_NE(md.find(std::string("| ") + m + " |"), std::string::npos) << m;
}

// experiments/fidelity.yaml (issue 40): each deviation from the paper as one overlay against the
// default, all on one shared stage 1, with the diagnostic rows and the per-phoneme mean keyed with
// and without stress; every run's stored config holds its one change.
TEST(ExperimentIntegration, FidelityRowsAtTinyScale) {
  test::TempDir dir("fidelity_rows");
  const std::string src = test::env_or("PHONEMENET_SOURCE_DIR", ".");
  const std::string out = dir.file("f");
  const auto r = test::run_cli({"--threads", "2", "experiment", "run", src + "/experiments/fidelity.yaml",
                                "--scale", "tiny", "--seeds", "1", "--out", out});
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json res = nlohmann::json::parse(read_file_bytes(out + "/results.json"));
  for (const char* m : {"zero", "phoneme_mean", "phoneme_mean_unstressed", "PhonemeNet",
                        "PhonemeNet/train_fed", "PhonemeNet/teacher_forced", "PhonemeNet/vq_recon",
                        "teacher_forcing", "unstressed", "diagonal", "element_mean", "feature_weight_20",
                        "lip_weight_1", "lip_weight_10", "posterior_motion", "local_kl_sum"}) {
    ASSERT_TRUE(res["methods"].contains(m)) << m;
    EXPECT_TRUE(res["methods"][m]["metrics"]["LVE"]["mean"].is_number()) << m;
  }
  EXPECT_TRUE(res["methods"]["diagonal"]["metrics"]["LVE"]["vs_reference"]["p_value"].is_number());
  // The stored config's value at a dotted key (yaml-cpp): a key by its section, so that stage 1's
  // train.vqvae.lip_weight is not taken for stage 2's.
  auto value = [&](const std::string& m, const std::string& dotted) {
    YAML::Node n = YAML::LoadFile(out + "/seed_0/" + m + "/phonemenet/config.yaml");
    for (const std::string& k : split(dotted, '.')) {
      if (!n.IsMap() || !n[k]) return std::string("<absent>");
      n = n[k];
    }
    return n.as<std::string>();
  };
  for (const auto& [m, key, want] : std::vector<std::tuple<std::string, std::string, std::string>>{
           {"teacher_forcing", "train.phonemenet.feedback", "truth"},
           {"unstressed", "model.text_encoder.symbols", "speechbrain"},
           {"diagonal", "model.aligner.band", "0"},
           {"element_mean", "model.reduction", "element_mean"},
           {"feature_weight_20", "model.feature_weight", "20"},
           {"lip_weight_1", "train.phonemenet.lip_weight", "1"},
           {"lip_weight_10", "train.phonemenet.lip_weight", "10"},
           {"posterior_motion", "model.modulation.posterior", "motion"},
           {"local_kl_sum", "model.modulation.local_kl", "sum"}}) {
    EXPECT_EQ(value(m, key), want) << m;
    EXPECT_NE(value("PhonemeNet", key), want) << "the default has " << key << ": " << want;
  }
  EXPECT_FALSE(fs::exists(out + "/seed_0/diagonal/vqvae"));  // no overlay changes stage 1
}

// experiments/branches.yaml: the ablation rows on a corpus whose takes vary in style around their
// subject's (data synth --take-variation), recorded in the corpus and in the experiment's marker.
TEST(ExperimentIntegration, BranchesOnATakeVariationCorpusAtTinyScale) {
  test::TempDir dir("branches_rows");
  const std::string src = test::env_or("PHONEMENET_SOURCE_DIR", ".");
  const std::string out = dir.file("b");
  const auto r = test::run_cli({"--threads", "2", "experiment", "run", src + "/experiments/branches.yaml",
                                "--scale", "tiny", "--seeds", "1", "--out", out});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(read_file_bytes(out + "/corpus/corpus.yaml").find("take_variation: 0.5"), std::string::npos);
  EXPECT_EQ(nlohmann::json::parse(read_file_bytes(out + "/corpus.json"))["take_variation"], 0.5);
  const nlohmann::json res = nlohmann::json::parse(read_file_bytes(out + "/results.json"));
  for (const char* m : {"PhonemeNet", "wo_modulation", "wo_mlp", "wo_transformer"})
    EXPECT_TRUE(res["methods"].contains(m)) << m;
  // The learning-curve spec parses and plans at each of its scales.
  for (const char* scale : {"n40", "n160", "n640"}) {
    const auto dry = test::run_cli({"experiment", "run", src + "/experiments/learning_curve.yaml", "--scale",
                                    scale, "--seeds", "1", "--out", dir.file(scale), "--dry-run"});
    EXPECT_EQ(dry.code, 0) << scale << ": " << dry.err;
  }
}

// experiments/causal.yaml: the causal method's overlay changes model.vqvae, so it trains its own
// stage 1 (seed_0/causal/vqvae, causal) while paper_decoder reads the shared one; both rows, with
// their stage-1 reconstructions, are in the table.
TEST(ExperimentIntegration, CausalDecoderRowTrainsItsOwnStage1) {
  test::TempDir dir("causal_rows");
  const std::string src = test::env_or("PHONEMENET_SOURCE_DIR", ".");
  const std::string out = dir.file("c");
  const std::vector<std::string> run = {
      "--threads", "2", "experiment", "run", src + "/experiments/causal.yaml", "--scale", "tiny",
      "--seeds",   "1", "--out",      out};
  const auto r = test::run_cli(run);
  ASSERT_EQ(r.code, 0) << r.err;
  auto json = [&](const std::string& rel) { return nlohmann::json::parse(read_file_bytes(out + "/" + rel)); };
  const std::string own = out + "/seed_0/causal/vqvae", shared = out + "/seed_0/stage1/vqvae";
  EXPECT_NE(read_file_bytes(own + "/config.yaml").find("causal: true"), std::string::npos);
  EXPECT_NE(read_file_bytes(shared + "/config.yaml").find("causal: false"), std::string::npos);
  EXPECT_FALSE(fs::exists(out + "/seed_0/paper_decoder/vqvae"));
  EXPECT_EQ(json("seed_0/causal/phonemenet/run.json")["vqvae_run"].get<std::string>(), own);
  EXPECT_EQ(json("seed_0/paper_decoder/phonemenet/run.json")["vqvae_run"].get<std::string>(), shared);
  const nlohmann::json res = json("results.json");
  for (const char* m : {"paper_decoder", "causal", "paper_decoder/vq_recon", "causal/vq_recon"})
    EXPECT_TRUE(res["methods"].contains(m)) << m;
  EXPECT_TRUE(res["methods"]["causal"]["metrics"]["LVE"]["vs_reference"]["p_value"].is_number());
  EXPECT_EQ(res["experiment"]["jobs"]["seed_0"]["stage1_causal"]["dir"].get<std::string>(), own);
  EXPECT_TRUE(res["training_time"]["stage1_causal"]["measured_s"][0].is_number());
  const std::string md = read_file_bytes(out + "/table.md");
  EXPECT_NE(md.find("| stage1_causal | vqvae |"), std::string::npos) << md;
  EXPECT_NE(md.find("except causal"), std::string::npos) << md;
  // A second call trains nothing: both stage 1s are found finished with the same configs.
  const auto again = test::run_cli(run);
  ASSERT_EQ(again.code, 0) << again.err;
  const nlohmann::json plan = json("experiment.json");
  for (const char* j : {"stage1", "stage1_causal", "paper_decoder", "causal"})
    EXPECT_EQ(plan["jobs"]["seed_0"][j]["state"], "finished") << j;
  // A method may not take a stage-1 job's name.
  test::write_file(dir.file("bad.yaml"),
                   "scales:\n  tiny:\n    config: " + src +
                       "/experiments/scales/tiny.yaml\nmethods:\n  stage1_x: {stage: phonemenet}\n");
  const auto bad = test::run_cli(
      {"experiment", "run", dir.file("bad.yaml"), "--scale", "tiny", "--out", dir.file("bad"), "--dry-run"});
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.err.find("is reserved"), std::string::npos) << bad.err;
}

// --out of the user's is refused (experiment run and evaluate); the experiment's own folder is reused;
// a seed's evaluation is redone, saying why, when the spec's evaluate section changes, a method is
// removed or its results.json is cut short, and is up to date otherwise. Two tiny PhonemeNet methods
// and one seed (no audio, no plots, no figures 7/8) keep it short.
TEST(ExperimentIntegration, OutputFolderAndEvaluationFreshness) {
  test::TempDir dir("freshness");
  const std::string src = fs::absolute(test::env_or("PHONEMENET_SOURCE_DIR", ".")).string();
  const std::string spec = dir.file("spec.yaml");
  auto write_spec = [&](const std::string& evaluate, const std::string& methods) {
    test::write_file(spec,
                     "scales:\n  tiny:\n    config: " + src +
                         "/experiments/scales/tiny.yaml\n"
                         "    corpus: {synth: {subjects: 2, sentences: 10, held_out: 0.4, audio: false}}\n"
                         "    evaluate: " +
                         evaluate + "\n    figures: {enabled: false}\nmethods:\n" + methods);
  };
  const std::string two = "  a: {stage: phonemenet}\n  b: {stage: phonemenet}\n";
  write_spec("{samples: 2, diversity_pairs: 1, plot_sequences: 0}", two);
  const std::string out = dir.file("x");
  const std::vector<std::string> run = {"--threads", "2",       "experiment", "run",   spec, "--scale",
                                        "tiny",      "--seeds", "1",          "--out", out};
  auto json = [&](const std::string& rel) { return nlohmann::json::parse(read_file_bytes(out + "/" + rel)); };

  // A folder with the user's table.md: refused before any work, the table untouched, nothing beside it.
  const std::string mine = dir.file("mine");
  fs::create_directories(mine);
  test::write_file(mine + "/table.md", "my table\n");
  auto theirs = run;
  theirs.back() = mine;
  const auto refused = test::run_cli(theirs);
  EXPECT_EQ(refused.code, 1);
  EXPECT_NE(
      refused.err.find("error: experiment run --out " + mine + ": the folder holds '" + mine + "/table.md'"),
      std::string::npos)
      << refused.err;
  EXPECT_EQ(read_file_bytes(mine + "/table.md"), "my table\n");
  EXPECT_EQ(std::distance(fs::directory_iterator(mine), fs::directory_iterator()), 1);

  const auto first = test::run_cli(run);
  ASSERT_EQ(first.code, 0) << first.err;
  EXPECT_TRUE(fs::exists(out + "/.phonemenet-experiment"));
  EXPECT_TRUE(fs::exists(out + "/seed_0/eval/.phonemenet-evaluate"));
  const nlohmann::json inputs = json("seed_0/eval/results.json")["inputs"];
  EXPECT_TRUE(inputs["fingerprint"].is_string());
  EXPECT_EQ(inputs["evaluate"]["samples"], 2);
  EXPECT_EQ(inputs["checkpoints"].size(), 3u);  // stage 1, a, b

  // evaluate --out into the user's folder, or into the experiment's (its table.md): refused, untouched.
  const std::string cfg = out + "/seed_0/a/phonemenet/config.yaml";
  const std::string table = read_file_bytes(out + "/table.md");
  for (const auto& [folder, expected] : std::vector<std::pair<std::string, std::string>>{
           {mine, "the folder holds '" + mine + "/table.md'"},
           {out, "was written by phonemenet experiment run (.phonemenet-experiment)"}}) {
    const auto ev = test::run_cli({"-q", "evaluate", "--config", cfg, "--plot-sequences", "0", "--samples",
                                   "2", "--diversity-pairs", "1", "--out", folder});
    EXPECT_EQ(ev.code, 1);
    EXPECT_NE(ev.err.find(expected), std::string::npos) << ev.err;
  }
  EXPECT_EQ(read_file_bytes(mine + "/table.md"), "my table\n");
  EXPECT_EQ(read_file_bytes(out + "/table.md"), table);
  // An unsigned seed given as a negative number is bad usage, not 2^64 - 5.
  EXPECT_EQ(test::run_cli({"evaluate", "--config", cfg, "--seed", "-5", "--out", dir.file("e")}).code, 2);
  EXPECT_FALSE(fs::exists(dir.file("e")));

  // Its own folder again: nothing trained, the evaluation up to date.
  const auto again = test::run_cli(run);
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_NE(again.err.find("seed 0 evaluation is up to date"), std::string::npos) << again.err;

  // The spec's evaluation settings change: evaluated again, saying which.
  write_spec("{samples: 4, diversity_pairs: 2, plot_sequences: 0}", two);
  const auto settings = test::run_cli(run);
  ASSERT_EQ(settings.code, 0) << settings.err;
  EXPECT_NE(settings.err.find("seed 0 is evaluated again: the spec's evaluate section changed ("),
            std::string::npos)
      << settings.err;
  EXPECT_NE(settings.err.find("samples 2 -> 4"), std::string::npos) << settings.err;
  EXPECT_EQ(json("seed_0/eval/results.json")["inputs"]["evaluate"]["samples"], 4);
  EXPECT_EQ(json("seed_0/eval/results.json")["methods"]["a"]["samples"], 4);

  // A method removed: evaluated again without it.
  write_spec("{samples: 4, diversity_pairs: 2, plot_sequences: 0}", "  a: {stage: phonemenet}\n");
  const auto removed = test::run_cli(run);
  ASSERT_EQ(removed.code, 0) << removed.err;
  EXPECT_NE(removed.err.find("seed 0 is evaluated again: method b was removed"), std::string::npos)
      << removed.err;
  EXPECT_FALSE(json("seed_0/eval/results.json")["methods"].contains("b"));
  EXPECT_FALSE(json("results.json")["methods"].contains("b"));
  EXPECT_TRUE(json("results.json")["methods"].contains("a"));

  // A results.json cut short is damaged: redone, not stuck.
  const std::string results = out + "/seed_0/eval/results.json";
  const std::string whole = read_file_bytes(results);
  test::write_file(results, whole.substr(0, whole.size() / 2));
  const auto cut = test::run_cli(run);
  ASSERT_EQ(cut.code, 0) << cut.err;
  EXPECT_NE(cut.err.find("seed 0 is evaluated again: " + results + " is damaged"), std::string::npos)
      << cut.err;
  EXPECT_EQ(json("seed_0/eval/results.json")["inputs"]["fingerprint"],
            nlohmann::json::parse(whole)["inputs"]["fingerprint"]);

  // An encoder file that is absent (as the paper configs' pretrained one is on a fresh machine): a dry
  // run estimates with a random frozen encoder of the same shape and says so; a real run refuses
  // before training anything.
  const std::vector<std::string> enc = {
      "experiment",    "run",   spec,
      "--scale",       "tiny",  "--out",
      dir.file("enc"), "--set", "model.text_encoder.weights=" + dir.file("absent.safetensors")};
  std::vector<std::string> dry = enc;
  dry.push_back("--dry-run");
  const auto d = test::run_cli(dry);
  ASSERT_EQ(d.code, 0) << d.err;
  EXPECT_NE(d.err.find("absent.safetensors' (methods a) does not exist"), std::string::npos) << d.err;
  EXPECT_NE(d.err.find("estimated with a random frozen encoder"), std::string::npos) << d.err;
  const auto real = test::run_cli(enc);
  EXPECT_EQ(real.code, 1);
  EXPECT_NE(real.err.find("phonemenet pretrain encoder"), std::string::npos) << real.err;
  EXPECT_FALSE(fs::exists(dir.file("enc/seed_0/a")));
}

}  // namespace
}  // namespace phonemenet
