#pragma once
/// Data-parallel training on PyTorch's c10d process groups (TCPStore rendezvous, Gloo on CPU, NCCL
/// when built against a CUDA libtorch with -DPHONEMENET_NCCL=ON). The c10d headers stay inside
/// distributed.cpp; this header exposes only plain types and an abstract `Collectives`.
///
/// Who is who comes from the environment, as torchrun and `srun` wrappers set it:
///   RANK (0..WORLD_SIZE-1), WORLD_SIZE, LOCAL_RANK (optional), MASTER_ADDR, MASTER_PORT.
/// Rank 0 hosts the TCPStore on MASTER_PORT; every rank reaches it at MASTER_ADDR.
///
/// Failure behaviour: every collective is bounded by `timeout_s` (run.dist_timeout_s). When one
/// fails (a peer died, hung, or the network broke) the caller gets a DataError that names the
/// rank(s) that stopped responding (each rank ticks a heartbeat counter in the store once a second;
/// a stale counter or an unreachable store host names the culprit) and the backend's message.
/// A port already in use on rank 0 or an unreachable master are one-line DataErrors too.
///
/// `phonemenet train --nproc N` is `launch_local_workers`: it re-executes the CLI N times with the
/// variables above set, waits, forwards SIGINT/SIGTERM, and when one worker fails kills the rest
/// and exits non-zero naming that rank.
#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace phonemenet {

/// The position of this process in a distributed run (from the environment).
struct DistEnv {
  int rank = 0;
  int world = 1;
  int local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
};

/// DistEnv from RANK / WORLD_SIZE / LOCAL_RANK / MASTER_ADDR / MASTER_PORT, or nullopt when
/// WORLD_SIZE is not set. Throws ConfigError naming the variable for a malformed or out-of-range
/// value (RANK missing, RANK >= WORLD_SIZE, port outside 1..65535, ...).
std::optional<DistEnv> dist_env_from_environment();

/// Collective operations over all ranks of a run. Every rank must call the same operations in the
/// same order. Failures throw DataError (see the file comment).
class Collectives {
 public:
  virtual ~Collectives() = default;
  virtual int rank() const = 0;
  virtual int world() const = 0;
  /// "gloo" | "nccl".
  virtual std::string backend() const = 0;
  /// Overwrites each tensor with rank 0's values (tensors: same shapes and dtypes on every rank).
  virtual void broadcast(std::vector<torch::Tensor>& tensors) = 0;
  /// Overwrites `bytes` with rank 0's string (any length).
  virtual void broadcast_bytes(std::string& bytes) = 0;
  /// Element-wise sum over all ranks, in place (float64; every rank gets the sums).
  virtual void sum(std::vector<double>& values) = 0;
  /// Averages the gradients of `params` over all ranks, in place: the grads are packed into
  /// buckets of about `bucket_bytes` (one per dtype and device), each bucket is all-reduced
  /// asynchronously, divided by the world size and copied back. A gradient undefined on every
  /// rank stays undefined (the optimizer then skips it, as in a single process); undefined on
  /// some ranks only, it counts as zeros there.
  virtual void average_gradients(const std::vector<torch::Tensor>& params) = 0;
  /// Waits for every rank.
  virtual void barrier() = 0;
};

struct DistOptions {
  std::string backend = "auto";  ///< gloo | nccl | auto (nccl on a CUDA device when built in, else gloo)
  double timeout_s = 300;        ///< bound of the rendezvous and of every collective
  std::string device = "cpu";    ///< training device (auto picks the backend from it)
  int64_t bucket_bytes = 25 << 20;
};

/// True when this build can use NCCL (configured with -DPHONEMENET_NCCL=ON against a CUDA libtorch).
bool nccl_available();

/// Rendezvous through the TCPStore and the process group. Throws ConfigError for an unknown or
/// unavailable backend, DataError for a port in use, an unreachable master or a rendezvous timeout.
std::shared_ptr<Collectives> connect_process_group(const DistEnv& env, const DistOptions& options);

/// A port on 127.0.0.1 that was free a moment ago (bind to port 0, read it, close).
int free_local_port();

/// `--nproc` launcher. `argv` is the worker command line (argv[0] = this executable, usually
/// /proc/self/exe); each worker gets RANK = LOCAL_RANK = i, WORLD_SIZE = nproc, MASTER_ADDR =
/// 127.0.0.1 and MASTER_PORT = `port` (0 = a free port). Worker i > 0 has stdout sent to
/// /dev/null (only rank 0 prints the result). Returns 0 when every worker exits 0. When one fails
/// it sends SIGTERM (then SIGKILL after `grace_s`) to the others, waits for them and throws
/// DataError "--nproc: rank R (pid P) exited with status S" (or "was killed by signal S").
/// SIGINT/SIGTERM to the launcher are forwarded to every worker. A worker that exits 130 was
/// interrupted and checkpointed (`train`): no one is killed for it, and the launcher returns 130
/// once every worker has ended.
int launch_local_workers(const std::vector<std::string>& argv, int nproc, int port, double grace_s = 10);

/// `--nproc N` of a command: this executable (/proc/self/exe) re-executed with `args` (its command
/// line after the program name) as N local workers (launch_local_workers), on MASTER_PORT when the
/// environment sets it, else a free port. ConfigError when WORLD_SIZE is set (this process is itself
/// a worker of a launched run) or MASTER_PORT is not a port 1..65535 (the message names the value).
int relaunch_as_local_workers(const std::vector<std::string>& args, int nproc);

}  // namespace phonemenet
