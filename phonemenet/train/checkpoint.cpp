#include "phonemenet/train/checkpoint.h"

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/Context.h>
#include <fcntl.h>
#include <sys/file.h>
#include <torch/serialize/input-archive.h>
#include <torch/serialize/output-archive.h>
#include <torch/torch.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <mutex>
#include <set>
#include <sstream>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/modules/weights.h"

namespace phonemenet {

namespace checkpoint_detail {

constexpr int64_t kFormatVersion = 1;

void flatten_yaml(const YAML::Node& node, const std::string& prefix,
                  std::map<std::string, std::string>& out) {
  if (node.IsMap()) {
    for (const auto& kv : node) {
      const std::string key = kv.first.as<std::string>();
      flatten_yaml(kv.second, prefix.empty() ? key : prefix + "." + key, out);
    }
    return;
  }
  YAML::Emitter e;
  e << YAML::Flow << node;
  out[prefix] = e.c_str();
}

/// Content checksum of the model tensors: FNV-1a 64 over every tensor in name order (its name,
/// dtype, shape and bytes), as 16 hex digits. Flipped bits anywhere in a tensor change it.
std::string model_checksum(const std::map<std::string, torch::Tensor>& tensors) {
  uint64_t h = fnv1a_64("phonemenet model checksum v1");
  for (const auto& [name, t] : tensors) {
    const torch::Tensor c = t.detach().cpu().contiguous();
    h = fnv1a_64(name + "|" + std::string(c10::toString(c.scalar_type())) + "|" + c10::str(c.sizes()) + "|",
                 h);
    h = fnv1a_64(c.data_ptr(), c.nbytes(), h);
  }
  return hex64(h);
}

/// The stored model tensors hold only finite values (a NaN/Inf weight gives NaN motion): DataError
/// naming the file, the first bad tensors and their counts otherwise.
void check_finite_tensors(const std::map<std::string, torch::Tensor>& tensors, const std::string& path) {
  std::string bad;
  int64_t n_bad = 0;
  for (const auto& [name, t] : tensors) {
    if (!t.is_floating_point()) continue;
    const int64_t finite = torch::isfinite(t).sum().item<int64_t>();
    if (finite == t.numel()) continue;
    if (++n_bad <= 3)
      bad += (bad.empty() ? "" : ", ") + quote(name) + " (" + std::to_string(t.numel() - finite) + " of " +
             std::to_string(t.numel()) + ")";
  }
  if (n_bad > 0)
    throw DataError(path + ": " + std::to_string(n_bad) + " tensor(s) hold NaN or infinite values: " + bad +
                    (n_bad > 3 ? ", ..." : "") + "; the checkpoint is corrupt or its training diverged");
}

}  // namespace checkpoint_detail

RunDirLock::RunDirLock(const std::string& dir, const std::string& what) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  const std::string path = (fs::path(dir) / ".lock").string();
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw DataError(path + ": cannot open the run directory's lock file: " + std::strerror(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    std::string holder;
    try {
      holder = trim(read_file_bytes(path));
    } catch (const std::exception&) {
    }
    ::close(fd_);
    fd_ = -1;
    if (err == ENOLCK || err == ENOSYS || err == EOPNOTSUPP || err == EINVAL) {
      why_not_ = "the filesystem of " + path + " does not support flock (" + std::strerror(err) +
                 "), so the run directory is not locked";
      return;
    }
    if (err == EWOULDBLOCK)
      throw DataError(dir + ": the run directory is in use by " +
                      (holder.empty() ? "another process" : holder) + " (lock " + path +
                      "); wait for it to finish or stop it, or choose another run.dir");
    throw DataError(path + ": cannot lock the run directory: " + std::strerror(err));
  }
  char host[256] = {0};
  ::gethostname(host, sizeof host - 1);
  const std::time_t now = std::time(nullptr);
  char when[32];
  std::strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  const std::string info =
      "pid " + std::to_string(::getpid()) + " on host " + host + " since " + when + " (" + what + ")\n";
  if (::ftruncate(fd_, 0) == 0) {
    const ssize_t n = ::pwrite(fd_, info.data(), info.size(), 0);
    (void)n;  // the lock holds without the description
  }
}

RunDirLock::~RunDirLock() {
  if (fd_ >= 0) {
    if (::ftruncate(fd_, 0) != 0) {  // the description is stale once released
    }
    ::flock(fd_, LOCK_UN);
    ::close(fd_);
  }
}

std::map<std::string, std::vector<int64_t>> module_tensor_shapes(const torch::nn::Module& module) {
  std::map<std::string, std::vector<int64_t>> shapes;
  for (const auto& kv : module.named_parameters(true)) shapes[kv.key()] = kv.value().sizes().vec();
  for (const auto& kv : module.named_buffers(true)) shapes[kv.key()] = kv.value().sizes().vec();
  return shapes;
}

std::string checkpoint_bytes(const torch::nn::Module& module, const torch::optim::Optimizer* optimizer,
                             const CheckpointMeta& meta) {
  torch::serialize::OutputArchive archive;
  c10::Dict<std::string, at::Tensor> tensors;
  std::map<std::string, torch::Tensor> sorted;
  for (const auto& kv : module.named_parameters(true)) sorted[kv.key()] = kv.value().detach().cpu();
  for (const auto& kv : module.named_buffers(true)) sorted[kv.key()] = kv.value().detach().cpu();
  for (const auto& [name, t] : sorted) tensors.insert(name, t);
  archive.write("format_version", c10::IValue(checkpoint_detail::kFormatVersion));
  archive.write("model_checksum", c10::IValue(checkpoint_detail::model_checksum(sorted)));
  archive.write("stage", c10::IValue(meta.stage));
  archive.write("config", c10::IValue(meta.config_yaml));
  archive.write("state", c10::IValue(meta.state.dump()));
  archive.write("model", c10::IValue(tensors));
  if (meta.rng_cpu.defined()) archive.write("rng_cpu", meta.rng_cpu, true);
  if (meta.rng_cuda.defined()) archive.write("rng_cuda", meta.rng_cuda, true);
  if (optimizer != nullptr) {
    torch::serialize::OutputArchive opt(archive.compilation_unit());
    optimizer->save(opt);
    archive.write("optimizer", opt);
  }
  std::ostringstream out;
  archive.save_to(out);
  return out.str();
}

void save_checkpoint(const std::string& path, const torch::nn::Module& module,
                     const torch::optim::Optimizer* optimizer, const CheckpointMeta& meta) {
  write_file_atomic(path, checkpoint_bytes(module, optimizer, meta));
}

namespace checkpoint_detail {

CheckpointMeta read_meta(torch::serialize::InputArchive& archive, const std::string& path) {
  CheckpointMeta meta;
  c10::IValue v;
  if (!archive.try_read("format_version", v) || v.toInt() != kFormatVersion)
    throw DataError(path + ": not a phonemenet checkpoint (format_version " + std::to_string(kFormatVersion) +
                    " expected)");
  archive.read("stage", v);
  meta.stage = v.toStringRef();
  archive.read("config", v);
  meta.config_yaml = v.toStringRef();
  archive.read("state", v);
  meta.state = nlohmann::json::parse(v.toStringRef());
  torch::Tensor t;
  if (archive.try_read("rng_cpu", t, true)) meta.rng_cpu = t;
  torch::Tensor c;
  if (archive.try_read("rng_cuda", c, true)) meta.rng_cuda = c;
  return meta;
}

void open_archive_bytes(torch::serialize::InputArchive& archive, const std::string& bytes,
                        const std::string& path) {
  try {
    archive.load_from(bytes.data(), bytes.size(), torch::Device(torch::kCPU));
  } catch (const c10::Error& e) {
    throw DataError(path + ": unreadable checkpoint: " + describe_exception(e));
  }
}

void open_archive(torch::serialize::InputArchive& archive, const std::string& path) {
  if (!std::filesystem::is_regular_file(path)) throw DataError(path + ": checkpoint not found");
  open_archive_bytes(archive, read_file_bytes(path), path);
}

}  // namespace checkpoint_detail

CheckpointMeta read_checkpoint_meta(const std::string& path) {
  torch::serialize::InputArchive archive;
  checkpoint_detail::open_archive(archive, path);
  return checkpoint_detail::read_meta(archive, path);
}

namespace checkpoint_detail {

CheckpointMeta load_from_archive(torch::serialize::InputArchive& archive, const std::string& path,
                                 torch::nn::Module& module, torch::optim::Optimizer* optimizer);

}  // namespace checkpoint_detail

CheckpointMeta load_checkpoint(const std::string& path, torch::nn::Module& module,
                               torch::optim::Optimizer* optimizer) {
  torch::serialize::InputArchive archive;
  checkpoint_detail::open_archive(archive, path);
  return checkpoint_detail::load_from_archive(archive, path, module, optimizer);
}

CheckpointMeta load_checkpoint_bytes(const std::string& bytes, const std::string& name,
                                     torch::nn::Module& module, torch::optim::Optimizer* optimizer) {
  torch::serialize::InputArchive archive;
  checkpoint_detail::open_archive_bytes(archive, bytes, name);
  return checkpoint_detail::load_from_archive(archive, name, module, optimizer);
}

CheckpointMeta checkpoint_detail::load_from_archive(torch::serialize::InputArchive& archive,
                                                    const std::string& path, torch::nn::Module& module,
                                                    torch::optim::Optimizer* optimizer) {
  CheckpointMeta meta = checkpoint_detail::read_meta(archive, path);
  c10::IValue v;
  archive.read("model", v);
  std::map<std::string, torch::Tensor> stored;
  for (const auto& kv : v.toGenericDict()) stored[kv.key().toStringRef()] = kv.value().toTensor();
  // Content checks before anything is copied: the checksum (checkpoints written before it existed
  // carry none and are checked for finite values only) and finite values.
  c10::IValue sum;
  if (archive.try_read("model_checksum", sum)) {
    const std::string computed = checkpoint_detail::model_checksum(stored);
    if (!sum.isString() || sum.toStringRef() != computed)
      throw DataError(path + ": model checksum mismatch (stored " +
                      (sum.isString() ? quote(sum.toStringRef()) : std::string("a non-string")) +
                      ", computed " + quote(computed) +
                      "): the file was modified or corrupted after it was written");
  }
  checkpoint_detail::check_finite_tensors(stored, path);

  std::vector<std::pair<std::string, torch::Tensor>> tensors(stored.begin(), stored.end());
  load_named_tensors(module, tensors, path);  // names, shapes and dtypes checked; all problems listed
  if (optimizer != nullptr) {
    torch::serialize::InputArchive opt;
    if (!archive.try_read("optimizer", opt)) throw DataError(path + ": checkpoint has no optimizer state");
    optimizer->load(opt);
  }
  return meta;
}

torch::Tensor get_rng_state(const torch::Device& device) {
  at::Generator gen =
      device.is_cpu() ? at::detail::getDefaultCPUGenerator() : at::globalContext().defaultGenerator(device);
  std::lock_guard<std::mutex> lock(gen.mutex());
  return gen.get_state();
}

void set_rng_state(const torch::Device& device, const torch::Tensor& state) {
  at::Generator gen =
      device.is_cpu() ? at::detail::getDefaultCPUGenerator() : at::globalContext().defaultGenerator(device);
  std::lock_guard<std::mutex> lock(gen.mutex());
  gen.set_state(state);
}

std::vector<std::string> config_differences(const std::string& yaml_a, const std::string& yaml_b) {
  std::map<std::string, std::string> a, b;
  checkpoint_detail::flatten_yaml(YAML::Load(yaml_a), "", a);
  checkpoint_detail::flatten_yaml(YAML::Load(yaml_b), "", b);
  std::vector<std::string> diff;
  for (const auto& [k, v] : a) {
    auto it = b.find(k);
    if (it == b.end() || it->second != v) diff.push_back(k);
  }
  for (const auto& [k, v] : b)
    if (a.find(k) == a.end()) diff.push_back(k);
  std::sort(diff.begin(), diff.end());
  return diff;
}

}  // namespace phonemenet
