// Data-parallel training (train/distributed.h) with real c10d Gloo process groups between forked
// processes on 127.0.0.1: the sampler rule, 2 ranks × batch 1 == 1 process × batch 2 (also across a
// resume that changes the world size), a killed rank makes the survivor fail naming it within the
// timeout, and the one-line rendezvous errors.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <thread>

#include "phonemenet/config/experiment.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/distributed.h"
#include "phonemenet/train/trainer.h"
#include "tests/support.h"
#include "train_fixtures.h"

namespace phonemenet {
namespace {

using test::TempDir;

/// A deterministic stage whose batch loss is the mean of per-sample losses (no dropout), so a
/// batch of 2 in one process equals the average of two ranks with one sample each. Counts the
/// training samples it saw (an epoch accumulator the Trainer sums over ranks).
class ExactStage : public TrainStage {
 public:
  std::string name() const override { return "vqvae"; }
  torch::nn::Module& module() override { return *net; }
  std::vector<torch::Tensor> trainable_parameters() override { return net->parameters(); }
  void set_training(bool training) override { net->train(training); }
  LossTerms loss(const CorpusBatch& b) override {
    if (net->is_training()) seen += static_cast<double>(b.motion.size(0));
    auto h = torch::tanh(net->enc(b.motion));
    auto y = net->dec(h);
    auto m = b.frame_mask.unsqueeze(-1).to(torch::kFloat);
    auto frames = m.sum({1, 2});
    auto rec = (((y - b.motion).pow(2) * m).sum({1, 2}) / (frames * 6)).mean();
    auto reg = 1e-3 * ((h.pow(2) * m).sum({1, 2}) / (frames * 8)).mean();
    LossTerms l;
    l.total = rec + reg;
    l.terms = {{"rec", rec.detach()}, {"reg", reg.detach()}};
    return l;
  }
  void begin_epoch() override { seen = 0; }
  nlohmann::json epoch_statistics() override { return {{"seen", seen}}; }
  nlohmann::json save_epoch_state() override { return {{"seen", seen}}; }
  void load_epoch_state(const nlohmann::json& j) override { seen = j.value("seen", 0.0); }
  std::vector<double> epoch_accumulators() override { return {seen}; }
  void set_epoch_accumulators(const std::vector<double>& v) override { seen = v.at(0); }
  test::TinyNet net;
  double seen = 0;
};

struct RankJob {
  std::string dir;
  int rank = 0, world = 1, port = 0, batch = 1, epochs = 2;
  int64_t max_steps = 0;
  bool resume = false;
  double timeout_s = 30;
};

/// Trains ExactStage on the tiny corpus (7 training samples: the last global batch of 2 is short).
/// Rank r seeds torch with 3 + 100·r: only the broadcast from rank 0 makes the ranks agree.
std::vector<torch::Tensor> train_rank(const RankJob& job) {
  std::shared_ptr<Collectives> dp;
  if (job.world > 1) {
    DistEnv env;
    env.rank = env.local_rank = job.rank;
    env.world = job.world;
    env.master_port = job.port;
    DistOptions o;
    o.timeout_s = job.timeout_s;
    o.backend = "gloo";
    dp = connect_process_group(env, o);
  }
  torch::manual_seed(3 + 100 * job.rank);
  ExactStage stage;
  auto corpus = test::tiny_delta_corpus(7, 3);
  TrainerOptions o = test::tiny_options(job.dir, job.epochs, job.batch);
  o.train.max_steps = job.max_steps;
  o.resume = job.resume;
  o.collectives = dp;
  Trainer t(stage, test::tiny_dataset(corpus, Split::kTrain), test::tiny_dataset(corpus, Split::kVal), o);
  if (dp) t.gradient_hook = [dp](const std::vector<torch::Tensor>& p) { dp->average_gradients(p); };
  t.run();
  std::vector<torch::Tensor> p;
  for (auto& x : stage.net->parameters()) p.push_back(x.detach().clone());
  return p;
}

/// Forks a process that runs `job`; it exits 0, or 3 after writing the error to <dir>/error_<rank>.txt.
pid_t fork_rank(const RankJob& job) {
  std::fflush(stdout);
  std::fflush(stderr);
  const pid_t pid = fork();
  if (pid == 0) {
    try {
      train_rank(job);
      std::_Exit(0);
    } catch (const std::exception& e) {
      write_file_bytes(job.dir + "/error_" + std::to_string(job.rank) + ".txt", e.what());
      std::_Exit(3);
    }
  }
  return pid;
}

/// waitpid with a deadline (the child is killed and -1 returned when it is not done in time).
int wait_exit(pid_t pid, double seconds) {
  const auto end =
      std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<int>(seconds * 1000));
  while (std::chrono::steady_clock::now() < end) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid)
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ::kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return -1;
}

/// Runs `world` forked ranks of `job` and expects all of them to succeed.
void run_ranks(RankJob job) {
  std::filesystem::create_directories(job.dir);
  job.port = free_local_port();
  std::vector<pid_t> pids;
  for (int r = 0; r < job.world; ++r) {
    RankJob j = job;
    j.rank = r;
    pids.push_back(fork_rank(j));
  }
  for (int r = 0; r < job.world; ++r) {
    const int code = wait_exit(pids[static_cast<size_t>(r)], 120);
    const std::string err = job.dir + "/error_" + std::to_string(r) + ".txt";
    EXPECT_EQ(code, 0) << "rank " << r << ": " << (std::filesystem::exists(err) ? read_file_bytes(err) : "");
  }
}

std::vector<torch::Tensor> checkpoint_params(const std::string& dir) {
  ExactStage stage;
  load_checkpoint(dir + "/checkpoints/last.pt", stage.module(), nullptr);
  std::vector<torch::Tensor> p;
  for (auto& x : stage.net->parameters()) p.push_back(x.detach().clone());
  return p;
}

double max_abs_diff(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
  EXPECT_EQ(a.size(), b.size());
  double m = 0;
  for (size_t i = 0; i < a.size() && i < b.size(); ++i)
    m = std::max(m, (a[i] - b[i]).abs().max().item<double>());
  return m;
}

TEST(DistributedSampler, RanksSplitEachGlobalBatchOfOneProcess) {
  const size_t n = 11, batch = 2;
  const int world = 3;
  const auto one = epoch_batches(n, batch * world, 5, 2, true);
  std::vector<std::vector<ShardBatch>> ranks;
  for (int r = 0; r < world; ++r) ranks.push_back(shard_batches(n, batch, world, r, 5, 2, true));
  ASSERT_EQ(one.size(), 2u);  // 6 + 5
  std::set<size_t> all;
  for (size_t s = 0; s < one.size(); ++s) {
    std::vector<size_t> joined;
    for (int r = 0; r < world; ++r) {
      const ShardBatch& b = ranks[static_cast<size_t>(r)].at(s);
      EXPECT_EQ(b.global, one[s].size());
      joined.insert(joined.end(), b.local.begin(), b.local.end());
    }
    EXPECT_EQ(joined, one[s]) << "step " << s;
    all.insert(joined.begin(), joined.end());
  }
  EXPECT_EQ(all.size(), n);
  EXPECT_EQ(ranks[2][1].local.size(), 1u);  // the short last batch: 2 + 2 + 1
  // world 1 is epoch_batches; an offset continues the same order.
  const auto single = shard_batches(n, 4, 1, 0, 5, 2, true);
  const auto ref = epoch_batches(n, 4, 5, 2, true);
  ASSERT_EQ(single.size(), ref.size());
  for (size_t i = 0; i < ref.size(); ++i) EXPECT_EQ(single[i].local, ref[i]);
  const auto tail = shard_batches(n, 4, 1, 0, 5, 2, true, 8);
  ASSERT_EQ(tail.size(), 1u);
  EXPECT_EQ(tail[0].local, ref[2]);
  // A world larger than the split leaves ranks idle but still in step.
  const auto idle = shard_batches(3, 1, 4, 3, 5, 0, false);
  ASSERT_EQ(idle.size(), 1u);
  EXPECT_TRUE(idle[0].local.empty());
  EXPECT_EQ(idle[0].global, 3u);
}

TEST(DistributedEnv, ReadsTorchrunVariablesStrictly) {
  ::unsetenv("WORLD_SIZE");
  EXPECT_FALSE(dist_env_from_environment().has_value());
  ::setenv("WORLD_SIZE", "2", 1);
  ::setenv("RANK", "1", 1);
  ::setenv("LOCAL_RANK", "1", 1);
  ::setenv("MASTER_ADDR", "10.0.0.1", 1);
  ::setenv("MASTER_PORT", "29555", 1);
  const auto env = dist_env_from_environment();
  ASSERT_TRUE(env.has_value());
  EXPECT_EQ(env->rank, 1);
  EXPECT_EQ(env->world, 2);
  EXPECT_EQ(env->master_addr, "10.0.0.1");
  EXPECT_EQ(env->master_port, 29555);
  ::setenv("RANK", "2", 1);
  PN_EXPECT_THROW_WITH(dist_env_from_environment(), ConfigError, "RANK = 2 but WORLD_SIZE = 2");
  ::setenv("RANK", "0", 1);
  ::setenv("MASTER_PORT", "http", 1);
  PN_EXPECT_THROW_WITH(dist_env_from_environment(), ConfigError,
                       "MASTER_PORT: expected an integer in 1..65535");
  for (const char* v : {"WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"}) ::unsetenv(v);
}

TEST(DistributedEnv, RunKeysAreCheckedAndSafeOnResume) {
  const std::string cfg = test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments/quickstart.yaml";
  const ExperimentConfig c = load_experiment(cfg, {"run.dist_backend=gloo", "run.dist_timeout_s=12.5"});
  EXPECT_EQ(c.run.dist_backend, "gloo");
  EXPECT_DOUBLE_EQ(c.run.dist_timeout_s, 12.5);
  PN_EXPECT_THROW_WITH(load_experiment(cfg, {"run.dist_backend=mpi"}), ConfigError,
                       "run.dist_backend: expected gloo, nccl or auto, got 'mpi'");
  PN_EXPECT_THROW_WITH(load_experiment(cfg, {"run.dist_timeout_s=0"}), ConfigError, "run.dist_timeout_s");
  const auto& safe = safe_resume_keys();
  EXPECT_NE(std::find(safe.begin(), safe.end(), "run.dist_timeout_s"), safe.end());
}

TEST(Distributed, TwoRanksOfBatchOneEqualOneProcessOfBatchTwo) {
  TempDir ref_dir("ref"), dp_dir("dp");
  RankJob ref;
  ref.dir = ref_dir.path().string();
  ref.batch = 2;
  ref.max_steps = 6;  // 4 steps per epoch (2, 2, 2, 1): epoch 1, its validation and 2 steps of epoch 2
  const auto reference = train_rank(ref);
  RankJob dp = ref;
  dp.dir = dp_dir.path().string();
  dp.batch = 1;
  dp.world = 2;
  run_ranks(dp);
  const auto distributed = checkpoint_params(dp.dir);
  EXPECT_LE(max_abs_diff(reference, distributed), 1e-6);
  // Rank 0 logged the global losses, codebook-like statistics and the validation of one process.
  const auto a = test::metrics_lines(ref.dir, "epoch"), b = test::metrics_lines(dp.dir, "epoch");
  ASSERT_EQ(a.size(), 1u);
  ASSERT_EQ(b.size(), 1u);
  EXPECT_EQ(b[0]["stats"]["seen"], 7);
  EXPECT_NEAR(a[0]["train"]["loss"].get<double>(), b[0]["train"]["loss"].get<double>(), 1e-6);
  EXPECT_NEAR(a[0]["val"]["loss"].get<double>(), b[0]["val"]["loss"].get<double>(), 1e-6);
  EXPECT_EQ(b[0]["step"], 4);
  EXPECT_FALSE(std::filesystem::exists(dp.dir + "/error_0.txt"));
}

TEST(Distributed, ResumeWithAnotherWorldSizeContinuesTheSameRun) {
  TempDir ref_dir("ref"), dir("resume");
  RankJob ref;
  ref.dir = ref_dir.path().string();
  ref.batch = 2;
  ref.max_steps = 7;
  const auto reference = train_rank(ref);
  // 1 process × batch 2 for 3 steps, then 2 ranks × batch 1 to step 7.
  RankJob first = ref;
  first.dir = dir.path().string();
  first.max_steps = 3;
  train_rank(first);
  RankJob second = first;
  second.batch = 1;
  second.world = 2;
  second.max_steps = 7;
  second.resume = true;
  run_ranks(second);
  EXPECT_LE(max_abs_diff(reference, checkpoint_params(dir.path().string())), 1e-6);
  EXPECT_EQ(read_checkpoint_meta(dir.path().string() + "/checkpoints/last.pt").state["step"], 7);
}

TEST(Distributed, AKilledRankMakesTheOtherFailNamingItWithinTheTimeout) {
  TempDir dir("kill");
  RankJob job;
  job.dir = dir.path().string();
  job.world = 2;
  job.epochs = 100000;  // runs until killed
  job.timeout_s = 10;
  job.port = free_local_port();
  RankJob r1 = job;
  r1.rank = 1;
  const pid_t p0 = fork_rank(job), p1 = fork_rank(r1);
  // Wait until rank 0 has trained a few steps, then kill rank 1.
  const std::string metrics = job.dir + "/metrics.jsonl";
  auto steps_logged = [&] {
    if (!std::filesystem::exists(metrics)) return 0;
    int k = 0;
    for (const auto& line : split_lines(read_file_bytes(metrics)))
      if (line.find("\"kind\":\"step\"") != std::string::npos) ++k;
    return k;
  };
  for (int i = 0; i < 600 && steps_logged() < 5; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  ASSERT_GE(steps_logged(), 5) << "rank 0 did not start training";
  ::kill(p1, SIGKILL);
  waitpid(p1, nullptr, 0);
  const int code = wait_exit(p0, job.timeout_s + 10);  // bounded by the configured timeout (+ diagnosis)
  EXPECT_EQ(code, 3) << "rank 0 should fail with an error, not hang (-1) or crash";
  const std::string err = read_file_bytes(job.dir + "/error_0.txt");
  EXPECT_NE(err.find("rank 1 stopped responding"), std::string::npos) << err;
  EXPECT_EQ(err.find('\n'), std::string::npos) << "one line: " << err;
}

TEST(Distributed, PortInUseAndUnreachableMasterAreOneLineErrors) {
  // A listening socket on a port: rank 0 cannot host the store there.
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  ASSERT_GE(fd, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(a);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
  ASSERT_EQ(::listen(fd, 4), 0);
  ASSERT_EQ(::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len), 0);
  DistEnv env;
  env.world = 2;
  env.master_port = ntohs(a.sin_port);
  DistOptions o;
  o.timeout_s = 2;
  try {
    connect_process_group(env, o);
    ADD_FAILURE() << "expected an error for a port in use";
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("cannot listen on MASTER_PORT " + std::to_string(env.master_port)), std::string::npos)
        << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
  ::close(fd);
  // Nobody hosts the store on a free port: rank 1 gives up after the timeout.
  env.rank = 1;
  env.master_port = free_local_port();
  try {
    connect_process_group(env, o);
    ADD_FAILURE() << "expected an error for an unreachable master";
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("rank 1 cannot reach the master at 127.0.0.1:" + std::to_string(env.master_port)),
              std::string::npos)
        << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
  o.backend = "nccl";
  o.device = "cuda";
  if (!nccl_available())
    PN_EXPECT_THROW_WITH(connect_process_group(env, o), ConfigError, "nccl is not built in");
}

}  // namespace
}  // namespace phonemenet
