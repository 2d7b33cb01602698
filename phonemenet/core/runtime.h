#pragma once
/// Process-wide runtime setup: intra-op threads, seeds, device, and a check of the
/// BLAS library LibTorch actually calls (Debian's libtorch uses whatever
/// libblas.so.3 is selected; the reference BLAS is ~50x slower than OpenBLAS).
#include <cstdint>
#include <string>

namespace phonemenet {

/// `run:` where outputs go and how the process runs (read by config/experiment.h).
struct RunConfig {
  std::string dir = "runs/default";  ///< run directory (checkpoints, logs, resolved config)
  int64_t seed = 0;                  ///< seeds torch and every generator derived from it
  int threads = 0;                   ///< intra-op threads; 0 = all hardware threads
  std::string device = "cpu";        ///< cpu | cuda | cuda:N
  /// Data-parallel runs (train/distributed.h; used only when WORLD_SIZE is set or with --nproc):
  std::string dist_backend = "auto";  ///< gloo | nccl | auto (nccl on CUDA when built in, else gloo)
  double dist_timeout_s = 300;        ///< rendezvous and per-collective timeout; a dead peer fails within it
};

/// What BLAS is loaded and how fast it is.
struct BlasInfo {
  std::string library;      ///< resolved path of the library that defines sgemm_ ("" if none found)
  std::string name;         ///< "OpenBLAS 0.3.21 (openmp)", "reference BLAS (netlib)", "MKL", "unknown"
  bool reference = false;   ///< true for the slow netlib reference implementation
  double gflops = 0.0;      ///< measured float32 GEMM throughput (256x256x256), 0 when not probed
  std::string str() const;  ///< one line for --version and logs
};

/// Finds the library behind `sgemm_` with dladdr and, when `probe` is true, times a
/// 256x256 float GEMM. Never throws.
BlasInfo detect_blas(bool probe = true);

/// Summary of what setup_runtime applied.
struct RuntimeInfo {
  int threads = 1;
  int64_t seed = 0;
  std::string device = "cpu";
  BlasInfo blas;
};

/// Sets intra-op threads (0 = hardware threads), seeds torch's CPU (and CUDA) generators,
/// checks that the requested device exists (DataError otherwise), detects the BLAS,
/// logs all of it at info level and warns loudly on the reference BLAS.
RuntimeInfo setup_runtime(const RunConfig& run);

/// Threads only (used by the CLI's --threads before any config is read). 0 = auto_threads().
int set_threads(int threads);

/// The threads "auto" picks: OMP_NUM_THREADS when set, else the cores no other task is running on
/// now (hardware threads minus the other runnable tasks of /proc/loadavg, at least 1), so two
/// programs on the cores do not each start a full pool. `why` (optional) says what it saw.
/// Thread counts change float summation order: give a fixed count for bit-reproducible runs.
int auto_threads(std::string* why = nullptr);

/// How freed memory goes back to the system (glibc only; a no-op elsewhere).
///   retain (default): large blocks come from the heap instead of fresh mmap'd pages and freed
///     memory is kept (M_MMAP_MAX 0, M_TRIM_THRESHOLD 2 GiB). A training step frees and re-allocates
///     the same ~100 MB of activations and gradients every step; with glibc's defaults each of those
///     comes back as fresh zero-filled pages (page faults were 21 % of a paper-size step's samples),
///     and retaining them made the stage-1 step 2.2x and the stage-2 step 1.5x faster
///     (docs/performance.md). The process's resident size stays near its peak.
///   system: glibc's defaults.
/// Chosen by the PHONEMENET_MALLOC environment variable ("" = retain); any other value throws
/// ConfigError naming it. Returns the policy applied.
std::string tune_malloc();

/// "1.13.1" style version of the LibTorch we run against.
std::string torch_version();

}  // namespace phonemenet
