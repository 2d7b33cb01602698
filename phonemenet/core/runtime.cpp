#include "phonemenet/core/runtime.h"

#include <ATen/Context.h>
#include <ATen/Parallel.h>
#include <climits>
#include <dlfcn.h>
#if defined(__GLIBC__)
#include <malloc.h>
#endif
#include <spdlog/spdlog.h>
#include <torch/cuda.h>
#include <torch/types.h>
#include <torch/utils.h>
#include <torch/version.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <string>
#include <thread>

#include "phonemenet/core/errors.h"

namespace phonemenet {

std::string BlasInfo::str() const {
  std::string s = name;
  if (!library.empty()) s += " [" + library + "]";
  if (gflops > 0) {
    char buf[64];
    std::snprintf(buf, sizeof(buf), ", %.1f GFLOP/s sgemm 256", gflops);
    s += buf;
  }
  return s;
}

std::string torch_version() {
  return TORCH_VERSION;
}

namespace runtime_detail {

std::string library_of(const char* symbol) {
  void* sym = dlsym(RTLD_DEFAULT, symbol);
  if (!sym) return "";
  Dl_info dl{};
  if (!dladdr(sym, &dl) || !dl.dli_fname) return "";
  char resolved[PATH_MAX];
  return realpath(dl.dli_fname, resolved) ? std::string(resolved) : std::string(dl.dli_fname);
}

}  // namespace runtime_detail

BlasInfo detect_blas(bool probe) {
  BlasInfo info;
  info.name = "unknown";
  info.library = runtime_detail::library_of("sgemm_");
  // Judge by the library that defines sgemm_ itself: OpenBLAS's LAPACK may be loaded
  // (and export openblas_get_config) while the reference BLAS answers sgemm_.
  using ConfigFn = char* (*)();
  ConfigFn openblas_config = nullptr;
  if (!info.library.empty()) {
    if (void* handle = dlopen(info.library.c_str(), RTLD_NOW | RTLD_NOLOAD)) {
      openblas_config = reinterpret_cast<ConfigFn>(dlsym(handle, "openblas_get_config"));
      dlclose(handle);
    }
  }
  if (openblas_config) {
    std::string cfg = openblas_config();
    info.name = cfg.rfind("OpenBLAS", 0) == 0 ? cfg : "OpenBLAS " + cfg;
    auto sp = info.name.find(' ', 9);  // keep "OpenBLAS x.y.z", drop the build flags
    if (sp != std::string::npos) info.name = info.name.substr(0, sp);
    if (info.library.find("openmp") != std::string::npos)
      info.name += " (openmp)";
    else if (info.library.find("pthread") != std::string::npos)
      info.name += " (pthread)";
    else if (info.library.find("serial") != std::string::npos)
      info.name += " (serial)";
  } else if (!runtime_detail::library_of("MKL_Get_Version").empty() &&
             runtime_detail::library_of("MKL_Get_Version") == info.library) {
    info.name = "MKL";
  } else if (!runtime_detail::library_of("bli_info_get_version_str").empty() &&
             runtime_detail::library_of("bli_info_get_version_str") == info.library) {
    info.name = "BLIS";
  } else if (!info.library.empty() && (info.library.find("/blas/") != std::string::npos ||
                                       info.library.find("libblas.so") != std::string::npos ||
                                       info.library.find("librefblas") != std::string::npos)) {
    info.name = "reference BLAS (netlib)";
    info.reference = true;
  }
  if (probe) {
    try {
      torch::NoGradGuard no_grad;
      auto gen = at::detail::createCPUGenerator(1234);
      torch::Tensor a = at::randn({256, 256}, gen), b = at::randn({256, 256}, gen);
      torch::Tensor c = torch::mm(a, b);  // warm-up
      int reps = 0;
      auto t0 = std::chrono::steady_clock::now();
      double elapsed = 0;
      do {
        c = torch::mm(a, b);
        ++reps;
        elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      } while (elapsed < 0.05 && reps < 2000);
      info.gflops = 2.0 * 256 * 256 * 256 * reps / elapsed / 1e9;
    } catch (const std::exception&) {
      info.gflops = 0;
    }
  }
  return info;
}

int auto_threads(std::string* why) {
  const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  if (const char* env = std::getenv("OMP_NUM_THREADS"); env != nullptr && std::atoi(env) > 0) {
    if (why) *why = "OMP_NUM_THREADS=" + std::string(env);
    return std::atoi(env);
  }
  // Runnable tasks now (the 4th field of /proc/loadavg, "running/total", counts this one too); the
  // fewest of a few reads 5 ms apart, since a task that just woke up is not a load.
  int others = -1;
  for (int k = 0; k < 3; ++k) {
    if (k > 0) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    std::ifstream in("/proc/loadavg");
    std::string a, b, c, running;
    if (!(in >> a >> b >> c >> running)) break;
    const int r = std::atoi(running.c_str());
    others = others < 0 ? r - 1 : std::min(others, r - 1);
  }
  if (others < 0) {
    if (why) *why = "all " + std::to_string(cores) + " cores (no /proc/loadavg)";
    return cores;
  }
  const int n = std::clamp(cores - others, 1, cores);
  if (why)
    *why =
        std::to_string(cores) + " cores, " + std::to_string(std::max(0, others)) + " other runnable task(s)";
  return n;
}

int set_threads(int threads) {
  std::string why;
  const int n = threads > 0 ? threads : auto_threads(&why);
  at::set_num_threads(n);
  if (threads <= 0) spdlog::debug("threads: auto -> {} ({})", n, why);
  return at::get_num_threads();
}

std::string tune_malloc() {
  const char* env = std::getenv("PHONEMENET_MALLOC");
  const std::string policy = env && *env ? env : "retain";
  if (policy != "retain" && policy != "system")
    throw ConfigError("PHONEMENET_MALLOC=" + quote(policy) + ": expected retain or system");
#if defined(__GLIBC__)
  if (policy == "retain") {
    mallopt(M_MMAP_MAX, 0);
    mallopt(M_TRIM_THRESHOLD, std::numeric_limits<int>::max());
  }
#endif
  return policy;
}

RuntimeInfo setup_runtime(const RunConfig& run) {
  RuntimeInfo info;
  info.threads = set_threads(run.threads);
  info.seed = run.seed;
  info.device = run.device;
  torch::manual_seed(static_cast<uint64_t>(run.seed));
  if (run.device != "cpu") {
    if (!torch::cuda::is_available()) {
      throw DataError("run.device: " + quote(run.device) +
                      " requested but this LibTorch build has no usable CUDA device (use device: cpu)");
    }
    torch::Device dev(run.device);
    if (dev.has_index() && dev.index() >= static_cast<int>(torch::cuda::device_count())) {
      throw DataError("run.device: " + quote(run.device) + " but only " +
                      std::to_string(torch::cuda::device_count()) + " CUDA device(s) exist");
    }
    torch::cuda::manual_seed_all(static_cast<uint64_t>(run.seed));
  }
  info.blas = detect_blas(true);
  spdlog::info("runtime: threads={} seed={} device={} torch={}", info.threads, info.seed, info.device,
               torch_version());
  spdlog::info("runtime: BLAS {}", info.blas.str());
  if (info.blas.reference) {
    spdlog::warn(
        "runtime: the reference BLAS is loaded ({}); GEMMs run ~50x slower. Install "
        "libopenblas0-openmp and select it: update-alternatives --config libblas.so.3-x86_64-linux-gnu",
        info.blas.library);
  }
  return info;
}

}  // namespace phonemenet
