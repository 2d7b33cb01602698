// The only translation unit that includes c10d (train/distributed.h says why). The c10d headers
// guard their Gloo and NCCL parts with USE_C10D_GLOO / USE_C10D_NCCL; libtorch_cpu exports the
// Gloo process group, so it is always on; NCCL only with -DPHONEMENET_NCCL=ON (CMake).
#ifndef USE_C10D_GLOO
#define USE_C10D_GLOO
#endif
#if defined(PHONEMENET_WITH_NCCL) && !defined(USE_C10D_NCCL)
#define USE_C10D_NCCL
#endif
#include "phonemenet/train/distributed.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#include <torch/torch.h>
#include <unistd.h>

#ifdef USE_C10D_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <atomic>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <sstream>
#include <thread>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/process.h"

namespace phonemenet {

namespace distributed_detail {

using std::chrono::milliseconds;

milliseconds to_ms(double seconds) {
  return milliseconds(static_cast<int64_t>(seconds * 1000.0));
}

/// "300" or "2.5" (no trailing zeros) for messages.
std::string seconds_text(double s) {
  std::ostringstream o;
  o << s;
  return o.str();
}

/// The first line of an exception (c10 errors carry a backtrace after it).
std::string first_line(const std::exception& e) {
  std::string s = describe_exception(e);
  const size_t nl = s.find('\n');
  if (nl != std::string::npos) s.resize(nl);
  return s;
}

int env_int(const char* name, bool required, int fallback, int lo, int hi) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') {
    if (required)
      throw ConfigError(std::string("environment: ") + name +
                        " is not set (WORLD_SIZE is, so RANK, MASTER_ADDR " + "and MASTER_PORT must be too)");
    return fallback;
  }
  char* end = nullptr;
  errno = 0;
  const long x = std::strtol(v, &end, 10);
  if (errno != 0 || end == v || *end != '\0' || x < lo || x > hi)
    throw ConfigError(std::string("environment: ") + name + ": expected an integer in " + std::to_string(lo) +
                      ".." + std::to_string(hi) + ", got " + quote(v));
  return static_cast<int>(x);
}

constexpr const char* kHeartbeatPrefix = "phonemenet/heartbeat/";

/// Ticks this rank's heartbeat counter in the store once a second, on its own store connection.
class Heartbeat {
 public:
  Heartbeat(const DistEnv& env, double timeout_s) {
    c10d::TCPStoreOptions o;
    o.port = static_cast<uint16_t>(env.master_port);
    o.isServer = false;
    o.waitWorkers = false;
    o.timeout = to_ms(std::min(timeout_s, 30.0));
    store_ = c10::make_intrusive<c10d::TCPStore>(env.master_addr, o);
    key_ = kHeartbeatPrefix + std::to_string(env.rank);
    store_->add(key_, 1);
    thread_ = std::thread([this] { loop(); });
  }
  ~Heartbeat() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  Heartbeat(const Heartbeat&) = delete;
  Heartbeat& operator=(const Heartbeat&) = delete;

 private:
  void loop() {
    std::unique_lock<std::mutex> lock(mutex_);
    while (!cv_.wait_for(lock, std::chrono::seconds(1), [this] { return stop_; })) {
      try {
        store_->add(key_, 1);
      } catch (const std::exception&) {
        return;  // the store host is gone; the next collective reports it
      }
    }
  }
  c10::intrusive_ptr<c10d::TCPStore> store_;
  std::string key_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;
  std::thread thread_;
};

class ProcessGroupCollectives : public Collectives {
 public:
  ProcessGroupCollectives(const DistEnv& env, const DistOptions& o, std::string backend)
      : env_(env), opt_(o), backend_(std::move(backend)) {
    device_ = backend_ == "nccl" ? torch::Device(o.device) : torch::Device(torch::kCPU);
    const std::string where = env.master_addr + ":" + std::to_string(env.master_port);
    c10d::TCPStoreOptions so;
    so.port = static_cast<uint16_t>(env.master_port);
    so.isServer = env.rank == 0;
    so.numWorkers = static_cast<size_t>(env.world);
    so.waitWorkers = true;
    so.timeout = to_ms(o.timeout_s);
    try {
      store_ = c10::make_intrusive<c10d::TCPStore>(env.master_addr, so);
    } catch (const std::exception& e) {
      const std::string why = first_line(e);
      if (env.rank == 0 && (why.find("in use") != std::string::npos || why.find("bind") != std::string::npos))
        throw DataError("distributed: rank 0 cannot listen on MASTER_PORT " +
                        std::to_string(env.master_port) +
                        ": the port is in use (choose another MASTER_PORT): " + why);
      if (env.rank == 0)
        throw DataError("distributed: rank 0 hosts the store at " + where + " but not every one of the " +
                        std::to_string(env.world) + " ranks joined within run.dist_timeout_s = " +
                        seconds_text(o.timeout_s) + " s: " + why);
      throw DataError("distributed: rank " + std::to_string(env.rank) + " cannot reach the master at " +
                      where + " within run.dist_timeout_s = " + seconds_text(o.timeout_s) +
                      " s (check MASTER_ADDR/MASTER_PORT and that rank 0 runs): " + why);
    }
    auto prefixed = c10::make_intrusive<c10d::PrefixStore>("phonemenet/pg", store_);
    try {
      if (backend_ == "gloo") {
        auto go = c10d::ProcessGroupGloo::Options::create(to_ms(o.timeout_s));
        if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME"); ifname != nullptr && *ifname != '\0')
          go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
        else if (env.master_addr == "127.0.0.1" || env.master_addr == "localhost")
          go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
        else
          go->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
        go->threads = 2;
        pg_ = c10::make_intrusive<c10d::ProcessGroupGloo>(prefixed, env.rank, env.world, go);
      } else {
#ifdef USE_C10D_NCCL
        auto no = c10d::ProcessGroupNCCL::Options::create();
        no->timeout = to_ms(o.timeout_s);
        pg_ = c10::make_intrusive<c10d::ProcessGroupNCCL>(prefixed, env.rank, env.world, no);
#endif
      }
    } catch (const std::exception& e) {
      throw DataError("distributed: rank " + std::to_string(env.rank) + ": creating the " + backend_ +
                      " process group failed: " + first_line(e));
    }
    heartbeat_ = std::make_unique<Heartbeat>(env, o.timeout_s);
  }

  int rank() const override {
    return env_.rank;
  }
  int world() const override {
    return env_.world;
  }
  std::string backend() const override {
    return backend_;
  }

  void broadcast(std::vector<torch::Tensor>& tensors) override {
    torch::NoGradGuard no_grad;
    for_each_bucket(tensors, [this](torch::Tensor& flat) {
      std::vector<torch::Tensor> v{flat};
      c10d::BroadcastOptions bo;
      bo.rootRank = 0;
      finish("broadcast", {pg_->broadcast(v, bo)});
    });
  }

  void broadcast_bytes(std::string& bytes) override {
    auto len = torch::tensor({static_cast<int64_t>(bytes.size())}, torch::kInt64).to(device_);
    std::vector<torch::Tensor> v{len};
    finish("broadcast", {pg_->broadcast(v)});
    const int64_t n = len.to(torch::kCPU).item<int64_t>();
    auto buf = torch::empty({n}, torch::kUInt8);
    if (env_.rank == 0 && n > 0) std::memcpy(buf.data_ptr<uint8_t>(), bytes.data(), static_cast<size_t>(n));
    if (n > 0) {
      std::vector<torch::Tensor> b{buf.to(device_)};
      finish("broadcast", {pg_->broadcast(b)});
      buf = b[0].to(torch::kCPU).contiguous();
    }
    bytes.assign(reinterpret_cast<const char*>(buf.data_ptr<uint8_t>()), static_cast<size_t>(n));
  }

  void sum(std::vector<double>& values) override {
    if (values.empty()) return;
    auto t = torch::tensor(values, torch::kFloat64).to(device_);
    std::vector<torch::Tensor> v{t};
    finish("all_reduce", {pg_->allreduce(v)});
    t = v[0].to(torch::kCPU).contiguous();
    std::memcpy(values.data(), t.data_ptr<double>(), values.size() * sizeof(double));
  }

  void average_gradients(const std::vector<torch::Tensor>& params) override {
    torch::NoGradGuard no_grad;
    if (params.empty()) return;
    // Which gradients exist on this rank; summed over ranks with the gradients themselves.
    auto flags = torch::zeros({static_cast<int64_t>(params.size())}, torch::kFloat32);
    std::vector<torch::Tensor> grads;
    grads.reserve(params.size());
    for (size_t i = 0; i < params.size(); ++i) {
      torch::Tensor p = params[i];
      if (p.grad().defined()) {
        flags[static_cast<int64_t>(i)] = 1.0f;
      } else {
        p.mutable_grad() = torch::zeros_like(p);
      }
      grads.push_back(p.grad());
    }
    std::vector<c10::intrusive_ptr<c10d::Work>> works;
    std::vector<torch::Tensor> flag_v{flags.to(params.front().device())};
    works.push_back(pg_->allreduce(flag_v));
    std::vector<std::pair<torch::Tensor, std::vector<torch::Tensor>>> buckets;
    pack(grads, [&](torch::Tensor& flat, const std::vector<torch::Tensor>& members) {
      buckets.emplace_back(flat, members);
    });
    for (auto& [flat, members] : buckets) {
      std::vector<torch::Tensor> v{flat};
      works.push_back(pg_->allreduce(v));
    }
    finish("all_reduce", works);
    const double inv = 1.0 / static_cast<double>(env_.world);
    for (auto& [flat, members] : buckets) {
      flat.mul_(inv);
      unpack(flat, members);
    }
    const auto f = flag_v[0].to(torch::kCPU);
    const float* fp = f.data_ptr<float>();
    for (size_t i = 0; i < params.size(); ++i)
      if (fp[i] == 0.0f) {
        torch::Tensor p = params[i];
        p.mutable_grad().reset();
      }
  }

  void barrier() override {
    // An all-reduce of one number: bounded by the group timeout like every other collective.
    std::vector<double> one{1.0};
    sum(one);
  }

 private:
  /// Groups defined tensors into flat buckets (per dtype and device, about bucket_bytes each) and
  /// calls fn(flat, members) for each; the flat copy holds the members' values.
  template <typename Fn>
  void pack(const std::vector<torch::Tensor>& tensors, Fn&& fn) {
    std::vector<torch::Tensor> members;
    int64_t bytes = 0;
    auto flush = [&] {
      if (members.empty()) return;
      std::vector<torch::Tensor> flat_parts;
      for (const auto& m : members) flat_parts.push_back(m.reshape({-1}));
      torch::Tensor flat = torch::cat(flat_parts);
      fn(flat, members);
      members.clear();
      bytes = 0;
    };
    for (const auto& t : tensors) {
      if (!t.defined() || t.numel() == 0) continue;
      if (!members.empty() &&
          (members.front().scalar_type() != t.scalar_type() || members.front().device() != t.device() ||
           bytes + static_cast<int64_t>(t.nbytes()) > opt_.bucket_bytes))
        flush();
      members.push_back(t);
      bytes += static_cast<int64_t>(t.nbytes());
    }
    flush();
  }

  static void unpack(const torch::Tensor& flat, const std::vector<torch::Tensor>& members) {
    int64_t offset = 0;
    for (const auto& m : members) {
      const int64_t k = m.numel();
      torch::Tensor target = m;
      target.copy_(flat.narrow(0, offset, k).view_as(m));
      offset += k;
    }
  }

  template <typename Fn>
  void for_each_bucket(std::vector<torch::Tensor>& tensors, Fn&& fn) {
    pack(tensors, [&](torch::Tensor& flat, const std::vector<torch::Tensor>& members) {
      torch::Tensor f = flat.to(device_);
      fn(f);
      unpack(f.to(members.front().device()), members);
    });
  }

  void finish(const char* op, const std::vector<c10::intrusive_ptr<c10d::Work>>& works) {
    try {
      for (const auto& w : works) w->wait();
    } catch (const std::exception& e) {
      fail(op, e);
    }
  }

  [[noreturn]] void fail(const char* op, const std::exception& e) {
    const std::string why = first_line(e);
    throw DataError("distributed: rank " + std::to_string(env_.rank) + ": " + op + " failed: " + suspects() +
                    " (run.dist_timeout_s = " + seconds_text(opt_.timeout_s) + " s; " + backend_ + ": " +
                    why + ")");
  }

  /// Which ranks stopped ticking their heartbeat (read twice, 2.5 s apart).
  std::string suspects() {
    try {
      c10d::TCPStoreOptions o;
      o.port = static_cast<uint16_t>(env_.master_port);
      o.isServer = false;
      o.waitWorkers = false;
      o.timeout = milliseconds(3000);
      auto store = c10::make_intrusive<c10d::TCPStore>(env_.master_addr, o);
      auto read = [&] {
        std::vector<int64_t> v;
        for (int r = 0; r < env_.world; ++r) v.push_back(store->add(kHeartbeatPrefix + std::to_string(r), 0));
        return v;
      };
      const auto a = read();
      std::this_thread::sleep_for(milliseconds(2500));
      const auto b = read();
      std::string dead;
      for (int r = 0; r < env_.world; ++r)
        if (r != env_.rank && b[static_cast<size_t>(r)] == a[static_cast<size_t>(r)])
          dead += (dead.empty() ? "" : ", ") + std::to_string(r);
      if (dead.empty()) return "every rank is alive, the backend reported an error";
      return (dead.find(',') == std::string::npos ? "rank " : "ranks ") + dead + " stopped responding";
    } catch (const std::exception&) {
      return "rank 0 stopped responding (its store at " + env_.master_addr + ":" +
             std::to_string(env_.master_port) + " is unreachable)";
    }
  }

  DistEnv env_;
  DistOptions opt_;
  std::string backend_;
  torch::Device device_ = torch::kCPU;
  c10::intrusive_ptr<c10d::TCPStore> store_;
  c10::intrusive_ptr<c10d::ProcessGroup> pg_;
  std::unique_ptr<Heartbeat> heartbeat_;
};

// Launcher state, touched by the signal handler.
std::atomic<int> g_forward_signal{0};

extern "C" void on_launcher_signal(int sig) {
  g_forward_signal.store(sig);
}

std::string describe_status(int status) {
  if (WIFEXITED(status)) return "exited with status " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) {
    const char* name = strsignal(WTERMSIG(status));
    return "was killed by signal " + std::to_string(WTERMSIG(status)) + " (" + (name ? name : "?") + ")";
  }
  return "stopped with status " + std::to_string(status);
}

}  // namespace distributed_detail

std::optional<DistEnv> dist_env_from_environment() {
  using distributed_detail::env_int;
  const char* ws = std::getenv("WORLD_SIZE");
  if (ws == nullptr || *ws == '\0') return std::nullopt;
  DistEnv e;
  e.world = env_int("WORLD_SIZE", true, 1, 1, 65536);
  e.rank = env_int("RANK", true, 0, 0, 65535);
  if (e.rank >= e.world)
    throw ConfigError("environment: RANK = " + std::to_string(e.rank) + " but WORLD_SIZE = " +
                      std::to_string(e.world) + " (ranks are 0.." + std::to_string(e.world - 1) + ")");
  e.local_rank = env_int("LOCAL_RANK", false, 0, 0, 65535);
  if (e.world > 1) {
    const char* addr = std::getenv("MASTER_ADDR");
    if (addr == nullptr || *addr == '\0')
      throw ConfigError("environment: MASTER_ADDR is not set (the host of rank 0, e.g. 10.0.0.1)");
    e.master_addr = addr;
    e.master_port = env_int("MASTER_PORT", true, 0, 1, 65535);
  }
  return e;
}

bool nccl_available() {
#ifdef USE_C10D_NCCL
  return true;
#else
  return false;
#endif
}

std::shared_ptr<Collectives> connect_process_group(const DistEnv& env, const DistOptions& o) {
  const bool cuda = o.device.rfind("cuda", 0) == 0;
  std::string backend = o.backend;
  if (backend == "auto") backend = cuda && nccl_available() ? "nccl" : "gloo";
  if (backend != "gloo" && backend != "nccl")
    throw ConfigError("run.dist_backend: expected gloo, nccl or auto, got " + quote(o.backend));
  if (backend == "nccl" && !nccl_available())
    throw ConfigError(
        "run.dist_backend: nccl is not built in (configure with -DPHONEMENET_NCCL=ON against a CUDA "
        "libtorch); "
        "use gloo");
  if (backend == "nccl" && !cuda)
    throw ConfigError("run.dist_backend: nccl needs run.device cuda, got " + quote(o.device));
  if (!(o.timeout_s > 0))
    throw ConfigError("run.dist_timeout_s: expected > 0, got " +
                      distributed_detail::seconds_text(o.timeout_s));
  auto c = std::make_shared<distributed_detail::ProcessGroupCollectives>(env, o, backend);
  spdlog::info("distributed: rank {} of {} joined {} at {}:{} ({})", env.rank, env.world, backend,
               env.master_addr, env.master_port, o.device);
  return c;
}

int relaunch_as_local_workers(const std::vector<std::string>& args, int nproc) {
  if (const char* ws = std::getenv("WORLD_SIZE"); ws != nullptr && *ws != '\0')
    throw ConfigError(
        "--nproc: WORLD_SIZE is already set in the environment (this is a worker of a launched "
        "run); use either --nproc or the RANK/WORLD_SIZE/MASTER_* variables");
  const int port = distributed_detail::env_int("MASTER_PORT", false, 0, 1, 65535);  // 0: a free one
  std::vector<std::string> argv = {executable_path()};
  argv.insert(argv.end(), args.begin(), args.end());
  return launch_local_workers(argv, nproc, port);
}

int free_local_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw DataError(std::string("distributed: socket() failed: ") + std::strerror(errno));
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof(a);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    throw DataError("distributed: cannot find a free port on 127.0.0.1: " + why);
  }
  ::close(fd);
  return ntohs(a.sin_port);
}

int launch_local_workers(const std::vector<std::string>& argv, int nproc, int port, double grace_s) {
  using distributed_detail::describe_status;
  using distributed_detail::g_forward_signal;
  if (argv.empty()) throw ConfigError("--nproc: empty worker command line");
  if (nproc < 1) throw ConfigError("--nproc: expected >= 1, got " + std::to_string(nproc));
  if (port == 0) port = free_local_port();
  spdlog::info("launching {} workers on 127.0.0.1:{}", nproc, port);
  std::fflush(stdout);
  std::fflush(stderr);
  g_forward_signal.store(0);
  struct sigaction sa {};
  sa.sa_handler = distributed_detail::on_launcher_signal;
  sigemptyset(&sa.sa_mask);
  struct sigaction old_int {
  }, old_term{};
  sigaction(SIGINT, &sa, &old_int);
  sigaction(SIGTERM, &sa, &old_term);

  std::vector<pid_t> pids(static_cast<size_t>(nproc), -1);
  for (int r = 0; r < nproc; ++r) {
    const pid_t pid = fork();
    if (pid < 0) {
      for (pid_t p : pids)
        if (p > 0) ::kill(p, SIGKILL);
      throw DataError(std::string("--nproc: fork failed: ") + std::strerror(errno));
    }
    if (pid == 0) {
      ::signal(SIGINT, SIG_DFL);
      ::signal(SIGTERM, SIG_DFL);
      ::setenv("RANK", std::to_string(r).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(r).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(nproc).c_str(), 1);
      ::setenv("LOCAL_WORLD_SIZE", std::to_string(nproc).c_str(), 1);
      ::setenv("MASTER_ADDR", "127.0.0.1", 1);
      ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
      if (r > 0) {
        const int devnull = ::open("/dev/null", O_WRONLY);
        if (devnull >= 0) ::dup2(devnull, STDOUT_FILENO);
      }
      std::vector<char*> args;
      std::vector<std::string> copy = argv;
      for (auto& s : copy) args.push_back(s.data());
      args.push_back(nullptr);
      ::execv(args[0], args.data());
      std::fprintf(stderr, "error: --nproc: cannot run %s: %s\n", args[0], std::strerror(errno));
      std::_Exit(127);
    }
    pids[static_cast<size_t>(r)] = pid;
    spdlog::info("rank {}: pid {}", r, pid);
  }

  int running = nproc;
  std::string failure;
  bool interrupted = false;  // a worker exited 130: it was stopped by a signal and checkpointed
  auto stop_others = [&](int sig) {
    for (pid_t p : pids)
      if (p > 0) ::kill(p, sig);
  };
  auto deadline = std::chrono::steady_clock::time_point::max();
  while (running > 0) {
    if (const int sig = g_forward_signal.exchange(0); sig != 0) stop_others(sig);
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, WNOHANG);
    if (pid > 0) {
      for (int r = 0; r < nproc; ++r) {
        if (pids[static_cast<size_t>(r)] != pid) continue;
        pids[static_cast<size_t>(r)] = -1;
        --running;
        const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
        if (WIFEXITED(status) && WEXITSTATUS(status) == 130) {
          // Interrupted (SIGINT/SIGTERM): the others stop the same way; rank 0 is writing the
          // checkpoint, so nobody is killed.
          interrupted = true;
          continue;
        }
        if (!ok && failure.empty()) {
          failure =
              "rank " + std::to_string(r) + " (pid " + std::to_string(pid) + ") " + describe_status(status);
          spdlog::error("--nproc: {}; stopping the other workers", failure);
          stop_others(SIGTERM);
          deadline = std::chrono::steady_clock::now() + distributed_detail::to_ms(grace_s);
        }
      }
      continue;
    }
    if (pid < 0 && errno != EINTR) break;
    if (std::chrono::steady_clock::now() > deadline) {
      stop_others(SIGKILL);
      deadline = std::chrono::steady_clock::time_point::max();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  sigaction(SIGINT, &old_int, nullptr);
  sigaction(SIGTERM, &old_term, nullptr);
  if (!failure.empty()) throw DataError("--nproc: " + failure + " (the other workers were stopped)");
  return interrupted ? 130 : 0;  // rank 0 printed the resume command
}

}  // namespace phonemenet
