// End to end through the CLI: synthesise a tiny corpus, train a few steps of stage 1 and stage 2
// with tiny model sizes, load the finished run for inference, plot, and the bad-input paths.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <thread>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/infer/synthesize.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/text/tokenizer.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/run_loader.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

namespace fs = std::filesystem;

std::string quickstart() {
  return test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments/quickstart.yaml";
}

/// Tiny sizes for every model family (seconds on one core).
std::vector<std::string> tiny_sets(const std::string& corpus, const std::string& run) {
  return {"--set", "data.root=" + corpus,
          "--set", "run.dir=" + run,
          "--set", "run.threads=1",
          "--set", "model.vqvae.hidden=16",
          "--set", "model.vqvae.layers=1",
          "--set", "model.vqvae.heads=2",
          "--set", "model.vqvae.mlp=32",
          "--set", "model.vqvae.face_quan_num=2",
          "--set", "model.vqvae.n_embed=16",
          "--set", "model.text_encoder.d_model=16",
          "--set", "model.text_encoder.layers=1",
          "--set", "model.text_encoder.ffn=32",
          "--set", "model.aligner.d_model=16",
          "--set", "model.aligner.layers=1",
          "--set", "model.aligner.heads=2",
          "--set", "model.aligner.ffn=32",
          "--set", "model.modulation.latent_dim=4",
          "--set", "model.modulation.mlp_hidden=8",
          "--set", "model.modulation.local_layers=1",
          "--set", "model.modulation.local_heads=2",
          "--set", "model.modulation.local_ffn=16",
          "--set", "train.vqvae.epochs=2",
          "--set", "train.phonemenet.epochs=2",
          "--set", "train.vqvae.val_every=1",
          "--set", "train.phonemenet.val_every=1",
          "--set", "train.vqvae.max_steps=6",
          "--set", "train.phonemenet.max_steps=6",
          "--set", "train.vqvae.log_every=1",
          "--set", "train.phonemenet.log_every=1"};
}

/// `data synth` of a 2-subject, 4-sentence multi corpus (seed 3) into `corpus`.
void synth_tiny_corpus(const std::string& corpus) {
  const auto synth = test::run_cli({"-q", "data", "synth", "--out", corpus, "--kind", "multi", "--subjects",
                                    "2", "--sentences", "4", "--seed", "3"});
  ASSERT_EQ(synth.code, 0) << synth.err;
}

test::CliResult train(const std::string& stage, const std::vector<std::string>& sets,
                      const std::vector<std::string>& extra = {}) {
  std::vector<std::string> args = {"-q", "train", "--config", quickstart(), "--stage", stage};
  args.insert(args.end(), sets.begin(), sets.end());
  args.insert(args.end(), extra.begin(), extra.end());
  return test::run_cli(args);
}

// SIGINT checkpoints and exits 130 with the resume command, so `train ... && touch stage.done`
// does not mark an interrupted stage done.
TEST(TrainIntegration, InterruptedTrainingExits130WithTheResumeCommand) {
  test::TempDir dir("train_sigint");
  const std::string corpus = dir.file("corpus"), run = dir.file("run");
  synth_tiny_corpus(corpus);
  if (HasFatalFailure()) return;
  std::vector<std::string> args = {test::phonemenet_bin(), "train",   "--config",
                                   quickstart(),           "--stage", "vqvae"};
  for (const auto& a : tiny_sets(corpus, run)) args.push_back(a);
  for (const char* a : {"--set", "train.vqvae.epochs=100000", "--set", "train.vqvae.max_steps=0", "--set",
                        "data.split_ratios=[0.5, 0.25, 0.25]"})
    args.emplace_back(a);
  const std::string err_file = dir.file("stderr.txt");
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const int fd = ::open(err_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 2);
    const int nul = ::open("/dev/null", O_WRONLY);
    ::dup2(nul, 1);
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    std::_Exit(127);
  }
  // Wait for a step to be logged, then interrupt.
  const std::string metrics = run + "/vqvae/metrics.jsonl";
  bool stepped = false;
  for (int i = 0; i < 600 && !stepped; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    stepped = fs::exists(metrics) && read_file_bytes(metrics).find("\"step\"") != std::string::npos;
  }
  ::kill(pid, SIGINT);
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(stepped) << read_file_bytes(err_file);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 130) << read_file_bytes(err_file);
  const std::string err = read_file_bytes(err_file);
  EXPECT_NE(err.find("error: interrupted;"), std::string::npos) << err;
  EXPECT_NE(err.find("--stage vqvae"), std::string::npos) << err;
  EXPECT_NE(err.find("--resume"), std::string::npos) << err;
  EXPECT_TRUE(fs::exists(run + "/vqvae/checkpoints/last.pt"));
}

TEST(TrainIntegration, BothStagesOnASynthesisedCorpus) {
  test::TempDir dir("train_int");
  const std::string corpus = dir.file("corpus"), run = dir.file("run");
  synth_tiny_corpus(corpus);
  if (HasFatalFailure()) return;
  // Split 4 sentences 2/1/1 so both train and val have samples.
  const auto sets = [&] {
    auto s = tiny_sets(corpus, run);
    s.insert(s.end(), {"--set", "data.split_ratios=[0.5, 0.25, 0.25]"});
    return s;
  }();

  // Stage 2 before stage 1: the stage-1 run is missing; nothing is written.
  const auto early = train("phonemenet", sets);
  EXPECT_EQ(early.code, 1);
  EXPECT_NE(early.err.find("stage-1 run directory not found"), std::string::npos) << early.err;
  EXPECT_FALSE(fs::exists(run + "/phonemenet"));

  const auto s1 = train("vqvae", sets);
  ASSERT_EQ(s1.code, 0) << s1.err;
  const auto j1 = nlohmann::json::parse(s1.out);
  EXPECT_EQ(j1["steps"], 6);
  for (const char* f : {"config.yaml", "run.json", "metrics.jsonl", "train.log", "checkpoints/last.pt"})
    EXPECT_TRUE(fs::exists(run + "/vqvae/" + f)) << f;
  const auto info = nlohmann::json::parse(read_file_bytes(run + "/vqvae/run.json"));
  EXPECT_EQ(info["stage"], "vqvae");
  EXPECT_EQ(info["subjects"].size(), 2u);
  EXPECT_GT(info["vertices"].get<int64_t>(), 100);
  bool stats = false;
  for (const auto& line : split_lines(read_file_bytes(run + "/vqvae/metrics.jsonl"))) {
    if (trim(line).empty()) continue;
    const auto j = nlohmann::json::parse(line);
    if (j["kind"] == "epoch") stats = stats || j["stats"].contains("dead_codes");
  }
  EXPECT_TRUE(stats);

  // Synthesis before stage 2 exists: one error naming the missing stage.
  const auto no_stage2 =
      test::run_cli({"-q", "synthesize", "--run", run, "--text", "Bob.", "--out", dir.file("syn0")});
  EXPECT_EQ(no_stage2.code, 1);
  EXPECT_NE(no_stage2.err.find("no phonemenet run here"), std::string::npos) << no_stage2.err;

  // Stage 2 with another code layout than the stage-1 run: one error naming it.
  const auto bad = train("phonemenet", sets, {"--set", "model.vqvae.n_embed=32"});
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.err.find("code layout"), std::string::npos) << bad.err;

  const auto s2 = train("phonemenet", sets);
  ASSERT_EQ(s2.code, 0) << s2.err;
  EXPECT_EQ(nlohmann::json::parse(s2.out)["steps"], 6);

  // --resume with a changed learning rate lists the key; with more epochs it continues.
  const auto changed = train("phonemenet", sets, {"--resume", "--set", "train.phonemenet.lr=0.5"});
  EXPECT_EQ(changed.code, 1);
  EXPECT_NE(changed.err.find("train.phonemenet.lr"), std::string::npos) << changed.err;
  const auto more = train("phonemenet", sets, {"--resume", "--set", "train.phonemenet.max_steps=8"});
  ASSERT_EQ(more.code, 0) << more.err;
  EXPECT_EQ(nlohmann::json::parse(more.out)["steps"], 8);

  // evaluate --diagnose: the run's row plus its teacher-forced and VQ-VAE reconstruction rows.
  {
    auto evaluate = [&](const std::string& out, const std::vector<std::string>& extra) {
      std::vector<std::string> args = {"-q",
                                       "evaluate",
                                       "--config",
                                       quickstart(),
                                       "--run",
                                       run,
                                       "--diagnose",
                                       "--no-baselines",
                                       "--plot-sequences",
                                       "0",
                                       "--samples",
                                       "2",
                                       "--diversity-pairs",
                                       "1",
                                       "--out",
                                       out};
      args.insert(args.end(), sets.begin(), sets.end());
      args.insert(args.end(), extra.begin(), extra.end());
      return test::run_cli(args);
    };
    const auto ev = evaluate(dir.file("eval"), {});
    ASSERT_EQ(ev.code, 0) << ev.err;
    const auto methods =
        nlohmann::json::parse(read_file_bytes(dir.file("eval") + "/results.json"))["methods"];
    for (const char* row : {"run", "run/teacher_forced", "run/train_fed", "run/vq_recon"}) {
      ASSERT_TRUE(methods.contains(row)) << row << " in " << methods.dump();
      EXPECT_TRUE(std::isfinite(methods[row]["MVE"].get<double>())) << row;
    }
    // Code accuracy of the rows that predict codes: a share, per utterance too.
    for (const char* row : {"run", "run/teacher_forced", "run/train_fed"}) {
      const auto& d = methods[row]["diagnostics"];
      ASSERT_TRUE(d.is_object()) << row << ": " << methods[row].dump();
      const double acc = d["code_accuracy"].get<double>();
      EXPECT_GE(acc, 0.0) << row;
      EXPECT_LE(acc, 1.0) << row;
      EXPECT_EQ(d["code_accuracy_per_sequence"].size(), methods[row]["per_sequence"].size()) << row;
    }
    EXPECT_NE(methods["run"]["MVE"], methods["run/vq_recon"]["MVE"]);
    const auto tts = evaluate(dir.file("eval_tts"), {"--durations", "tts"});
    EXPECT_EQ(tts.code, 1);
    EXPECT_NE(tts.err.find("--durations alignment"), std::string::npos) << tts.err;
  }

  // The finished run loads for inference and generates finite motion.
  LoadedRun loaded = load_run(run);
  EXPECT_EQ(loaded.subjects.size(), 2u);
  EXPECT_EQ(loaded.vertices, info["vertices"].get<int64_t>());
  Tokenizer tok(loaded.symbols);
  const auto ids = torch::tensor(tok.encode({"HH", "AH0", "L", "OW1"}), torch::kLong).unsqueeze(0);
  const auto durations = torch::tensor({3, 4, 3, 5}, torch::kLong).unsqueeze(0);
  torch::NoGradGuard ng;
  const GenerateOutput g = loaded.model->generate(ids, torch::tensor({4}, torch::kLong), durations,
                                                  torch::tensor({1}, torch::kLong), GenerateOptions());
  EXPECT_EQ(g.deltas.size(2), 15);
  EXPECT_EQ(g.deltas.size(3), loaded.vertices * 3);
  EXPECT_TRUE(torch::isfinite(g.deltas).all().item<bool>());

  // Text synthesis, whole and split into pieces at word boundaries (a window far shorter than the
  // sentence): the same frame count, every frame written.
  const std::string text = "Bob paid me a visit, then we moved the map over a bit.";
  const SynthesisResult whole = synthesize_text(loaded, text, SynthesisOptions().subject("S02"));
  EXPECT_EQ(whole.pieces, 1);
  const int64_t T = whole.deltas.size(1);
  ASSERT_GT(T, 90);
  const SynthesisResult split =
      synthesize_text(loaded, text, SynthesisOptions().subject("S02").max_frames(40));
  EXPECT_GE(split.pieces, 3);
  ASSERT_EQ(split.deltas.sizes(), whole.deltas.sizes());
  EXPECT_TRUE(torch::isfinite(split.deltas).all().item<bool>());
  EXPECT_GT(split.deltas.abs().sum(2).min().item<float>(), 0.f);  // no frame left unwritten (zero)
  PN_EXPECT_THROW_WITH(synthesize_text(loaded, text, SynthesisOptions().subject("S09")), DataError,
                       "unknown subject 'S09'; the run knows S01, S02");
  PN_EXPECT_THROW_WITH(synthesize_text(loaded, text, SynthesisOptions().max_frames(3)), DataError,
                       "cannot fit a window of 3 frames");
  // Bad text through the CLI: empty, and characters G2P cannot pronounce.
  for (const std::string& bad : {std::string("   "), std::string("\xE2\x98\x83 \xE2\x98\x83")}) {
    const auto r =
        test::run_cli({"-q", "synthesize", "--run", run, "--text", bad, "--out", dir.file("syn1")});
    EXPECT_EQ(r.code, 1) << bad;
    EXPECT_NE(r.err.find("error: "), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << "one line: " << r.err;
  }

  // A very long text is refused before any work, naming its length (10 kB ran for minutes before).
  std::string long_text;
  while (long_text.size() < 10000) long_text += "Bob paid me a visit. ";
  const auto too_long =
      test::run_cli({"-q", "synthesize", "--run", run, "--text", long_text, "--out", dir.file("syn_l")});
  EXPECT_EQ(too_long.code, 1);
  EXPECT_NE(too_long.err.find("characters, more than the 2000 of one utterance"), std::string::npos)
      << too_long.err;
  // Messages that name the cause: an empty --text, a folder given as a text file or a config.
  const auto empty =
      test::run_cli({"-q", "synthesize", "--run", run, "--text", "", "--out", dir.file("syn_e")});
  EXPECT_EQ(empty.code, 1);
  EXPECT_NE(empty.err.find("--text is empty"), std::string::npos) << empty.err;
  const auto folder = test::run_cli(
      {"-q", "synthesize", "--run", run, "--text-file", dir.path().string(), "--out", dir.file("s")});
  EXPECT_EQ(folder.code, 1);
  EXPECT_NE(folder.err.find("is a folder, not a file"), std::string::npos) << folder.err;
  const auto cfg_dir = test::run_cli({"-q", "model", "summary", "--config", dir.path().string()});
  EXPECT_NE(cfg_dir.code, 0);
  EXPECT_NE(cfg_dir.err.find("is a folder, not a file"), std::string::npos) << cfg_dir.err;
  // Options are validated before any work: a NaN or infinite temperature, absurd thread counts.
  for (const char* t : {"nan", "inf", "-1"}) {
    const auto r = test::run_cli(
        {"-q", "synthesize", "--run", run, "--text", "Bob.", "--temperature", t, "--out", dir.file("syn_t")});
    EXPECT_EQ(r.code, 2) << t;
    EXPECT_NE(r.err.find("--temperature"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(std::string("got ") + t), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir.file("syn_t")));
  }
  const auto bench =
      test::run_cli({"-q", "bench", "inference", "--config", quickstart(), "--modes", "exact,turbo"});
  EXPECT_NE(bench.code, 0);
  EXPECT_NE(bench.err.find("'turbo'"), std::string::npos) << bench.err;
  EXPECT_EQ(bench.err.find("bench inference: exact"), std::string::npos) << "reported before any mode runs";
  const auto threads = test::run_cli({"--threads", "999", "g2p", "Bob."});
  EXPECT_EQ(threads.code, 2);
  EXPECT_NE(threads.err.find("got 999"), std::string::npos) << threads.err;

  // Plot both stages.
  const auto plot = test::run_cli({"-q", "plot", run, "--out", dir.file("curves.png")});
  EXPECT_EQ(plot.code, 0) << plot.err;
  EXPECT_GT(fs::file_size(dir.file("curves.png")), 1000u);
}

// Manual check of a trained quickstart (skipped unless PHONEMENET_QUICKSTART_RUN names its run.dir):
// synthesises a sentence, projects the predicted deltas onto the rig's jawOpen direction (an
// estimated jawOpen weight per frame), writes <run>/jaw_open.csv and expects the jaw to move.
TEST(TrainIntegration, QuickstartRunMovesTheJaw) {
  const std::string dir = test::env_or("PHONEMENET_QUICKSTART_RUN", "");
  if (dir.empty()) GTEST_SKIP() << "set PHONEMENET_QUICKSTART_RUN to a trained quickstart run.dir";
  LoadedRun run = load_run(dir);
  const G2pResult g = text_to_phones("The quick brown fox jumps over the lazy dog, and papa bought a map.");
  Tokenizer tok(run.symbols);
  const auto ids = torch::tensor(tok.encode(g.phone_symbols()), torch::kLong).unsqueeze(0);
  const auto durations = torch::tensor(g.frames, torch::kLong).unsqueeze(0);
  const auto phone_lengths = torch::tensor({ids.size(1)}, torch::kLong);
  torch::NoGradGuard ng;
  const GenerateOutput out =
      run.model->generate(ids, phone_lengths, durations, torch::tensor({0}, torch::kLong), GenerateOptions());
  const torch::Tensor deltas = out.deltas[0][0];  // [T, Vm*3]
  const torch::Tensor jaw = run.rig->basis()[arkit_index("jawOpen")];
  const torch::Tensor w = deltas.matmul(jaw) / jaw.dot(jaw);  // [T]
  std::string csv = "frame,jaw_open\n";
  for (int64_t t = 0; t < w.size(0); ++t)
    csv += std::to_string(t) + "," + std::to_string(w[t].item<double>()) + "\n";
  write_file_bytes(dir + "/jaw_open.csv", csv);
  const double lo = w.min().item<double>(), hi = w.max().item<double>(), sd = w.std().item<double>();
  std::printf("jaw_open over %lld frames: min %.4f max %.4f std %.4f (csv %s/jaw_open.csv)\n",
              static_cast<long long>(w.size(0)), lo, hi, sd, dir.c_str());
  EXPECT_GT(hi - lo, 0.1);
}

}  // namespace
}  // namespace phonemenet
