// `phonemenet train --nproc 2` end to end through the built executable: two Gloo workers train stage 1
// on a synthesised corpus (rank 0 alone writes the run and prints the result), and killing one
// worker makes the launcher exit 1 naming its rank.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <regex>
#include <thread>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/strings.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

namespace fs = std::filesystem;

std::vector<std::string> tiny_train_args(const std::string& corpus, const std::string& run) {
  const std::string cfg = test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments/quickstart.yaml";
  std::vector<std::string> a = {"--threads", "1",     "train",   "--config", cfg,
                                "--stage",   "vqvae", "--nproc", "2"};
  for (const char* kv :
       {"model.vqvae.hidden=16", "model.vqvae.layers=1", "model.vqvae.heads=2", "model.vqvae.mlp=32",
        "model.vqvae.face_quan_num=2", "model.vqvae.n_embed=16", "train.vqvae.val_every=1",
        "train.vqvae.log_every=1", "run.dist_timeout_s=20", "data.split_ratios=[0.5, 0.25, 0.25]"}) {
    a.emplace_back("--set");
    a.emplace_back(kv);
  }
  a.insert(a.end(), {"--set", "data.root=" + corpus, "--set", "run.dir=" + run});
  return a;
}

/// Starts the executable with `args`, stdout and stderr to files.
pid_t spawn(const std::vector<std::string>& args, const std::string& out, const std::string& err) {
  std::vector<std::string> argv = {test::phonemenet_bin()};
  argv.insert(argv.end(), args.begin(), args.end());
  std::fflush(stdout);
  std::fflush(stderr);
  const pid_t pid = fork();
  if (pid == 0) {
    const int o = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(o, STDOUT_FILENO);
    ::dup2(e, STDERR_FILENO);
    std::vector<char*> v;
    for (auto& s : argv) v.push_back(s.data());
    v.push_back(nullptr);
    ::execv(v[0], v.data());
    std::_Exit(127);
  }
  return pid;
}

/// Exit code, or -1 (after SIGKILL) when the process is not done within `seconds`.
int wait_exit(pid_t pid, double seconds) {
  const auto end =
      std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<int>(seconds * 1000));
  while (std::chrono::steady_clock::now() < end) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid)
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ::kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return -1;
}

std::string file_or_empty(const std::string& path) {
  return fs::exists(path) ? read_file_bytes(path) : std::string();
}

class DistributedCli : public ::testing::Test {
 protected:
  void SetUp() override {
    corpus_ = dir_.file("corpus");
    const auto synth = test::run_cli({"-q", "data", "synth", "--out", corpus_, "--kind", "multi",
                                      "--subjects", "2", "--sentences", "4", "--seed", "3"});
    ASSERT_EQ(synth.code, 0) << synth.err;
  }
  test::TempDir dir_{"dist_cli"};
  std::string corpus_;
};

TEST_F(DistributedCli, TwoWorkersTrainStageOneAndRankZeroReports) {
  const std::string run = dir_.file("run");
  auto args = tiny_train_args(corpus_, run);
  args.insert(args.end(), {"--set", "train.vqvae.epochs=2", "--set", "train.vqvae.max_steps=4"});
  const pid_t pid = spawn(args, dir_.file("out.txt"), dir_.file("err.txt"));
  const int code = wait_exit(pid, 300);
  const std::string out = file_or_empty(dir_.file("out.txt")), err = file_or_empty(dir_.file("err.txt"));
  ASSERT_EQ(code, 0) << err;
  const auto j = nlohmann::json::parse(out);  // exactly one JSON document: rank 0's
  EXPECT_EQ(j["steps"], 4);
  const auto info = nlohmann::json::parse(read_file_bytes(run + "/vqvae/run.json"));
  EXPECT_EQ(info["world_size"], 2);
  EXPECT_TRUE(fs::exists(run + "/vqvae/checkpoints/last.pt"));
  EXPECT_NE(file_or_empty(run + "/vqvae/train.log").find("data parallel over 2 processes"),
            std::string::npos);
}

TEST_F(DistributedCli, KillingOneWorkerMakesTheRunFailNamingIt) {
  const std::string run = dir_.file("run");
  auto args = tiny_train_args(corpus_, run);
  args.insert(args.end(), {"--set", "train.vqvae.epochs=100000"});
  const pid_t pid = spawn(args, dir_.file("out.txt"), dir_.file("err.txt"));
  // The launcher logs "rank 1: pid N"; wait for it and for rank 0's first logged steps.
  const std::regex pid_re("rank 1: pid ([0-9]+)");
  std::smatch m;
  pid_t worker = -1;
  const std::string metrics = run + "/vqvae/metrics.jsonl";
  for (int i = 0; i < 3000; ++i) {
    const std::string err = file_or_empty(dir_.file("err.txt"));
    if (worker < 0 && std::regex_search(err, m, pid_re)) worker = static_cast<pid_t>(std::stol(m[1].str()));
    if (worker > 0 && file_or_empty(metrics).find("\"kind\":\"step\"") != std::string::npos) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_GT(worker, 0) << file_or_empty(dir_.file("err.txt"));
  ASSERT_NE(file_or_empty(metrics).find("\"kind\":\"step\""), std::string::npos) << "training did not start";
  ::kill(worker, SIGKILL);
  const int code = wait_exit(pid, 20 + 20);  // run.dist_timeout_s = 20, plus the launcher's grace
  const std::string err = file_or_empty(dir_.file("err.txt"));
  EXPECT_EQ(code, 1) << err;
  EXPECT_NE(err.find("error: --nproc: rank 1 (pid " + std::to_string(worker) + ") was killed by signal 9"),
            std::string::npos)
      << err;
}

}  // namespace
}  // namespace phonemenet
