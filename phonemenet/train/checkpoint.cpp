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
#include <zlib.h>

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

uint32_t le(const std::string& b, size_t at, int n) {
  uint32_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = v << 8 | static_cast<unsigned char>(b[at + static_cast<size_t>(i)]);
  return v;
}

uint64_t le64(const std::string& b, size_t at) {
  return static_cast<uint64_t>(le(b, at, 4)) | static_cast<uint64_t>(le(b, at + 4, 4)) << 32;
}

/// What is wrong with a checkpoint's zip archive before PyTorch reads it, "" when nothing is:
///   - an entry whose bytes fail their CRC-32 (the writer stores one per entry): damage;
///   - TorchScript code that defines methods. A phonemenet checkpoint's code/ entries only declare
///     the attribute containers (`class Module(Module): __parameters__ = [] ...`); a `def` there
///     (`__setstate__`, `forward`) is code torch::jit::load would run while loading the file.
/// Offsets are read from the end-of-central-directory record as the loader (miniz) reads them, so this
/// sees the same archive it will load; zip64 records are followed. A file that is not a zip is left
/// to PyTorch's reader (its error is kept).
std::string checkpoint_zip_problem(const std::string& b) {
  if (b.size() < 64) return "";  // not a zip PyTorch wrote: its reader says what is wrong
  size_t eocd = std::string::npos;
  for (size_t at = b.size() - 22;; --at) {
    if (le(b, at, 4) == 0x06054b50u) {
      eocd = at;
      break;
    }
    if (at == 0 || b.size() - at > 22 + 65535) break;
  }
  if (eocd == std::string::npos) return "";
  uint64_t entries = le(b, eocd + 10, 2), cd = le(b, eocd + 16, 4);
  if ((entries == 0xFFFF || cd == 0xFFFFFFFFu) && eocd >= 20 && le(b, eocd - 20, 4) == 0x07064b50u) {
    const uint64_t rec = le64(b, eocd - 20 + 8);  // the zip64 end-of-central-directory record
    if (rec > b.size() - 56 || le(b, static_cast<size_t>(rec), 4) != 0x06064b50u)
      return "its zip64 directory is damaged";
    entries = le64(b, static_cast<size_t>(rec) + 32);
    cd = le64(b, static_cast<size_t>(rec) + 48);
  }
  if (cd > b.size()) return "its zip directory lies past the end of the file (cut short)";
  size_t at = static_cast<size_t>(cd);
  for (uint64_t k = 0; k < entries; ++k) {
    if (at > b.size() - 46 || le(b, at, 4) != 0x02014b50u) return "its zip directory is damaged";
    const uint32_t crc = le(b, at + 16, 4), method = le(b, at + 10, 2);
    const uint64_t csize = le(b, at + 20, 4), usize = le(b, at + 24, 4), name_len = le(b, at + 28, 2),
                   extra = le(b, at + 30, 2), comment = le(b, at + 32, 2), local = le(b, at + 42, 4);
    if (name_len > b.size() - at - 46) return "its zip directory is damaged";
    const std::string name = b.substr(at + 46, name_len);
    at += 46 + name_len + extra + comment;
    if (at > b.size()) return "its zip directory is damaged";
    const bool code = name.find("/code/") != std::string::npos && name.size() > 3 &&
                      name.compare(name.size() - 3, 3, ".py") == 0;
    if (csize == 0xFFFFFFFFu || usize == 0xFFFFFFFFu ||
        local == 0xFFFFFFFFu) {  // zip64 sizes: a weight, never code
      if (code) return "its entry " + quote(name) + " is too large to be a checkpoint's declarations";
      continue;
    }
    if (local > b.size() - 30 || le(b, local, 4) != 0x04034b50u)
      return "its entry " + quote(name) + " has no local header (damaged)";
    const uint64_t data = local + 30 + le(b, local + 26, 2) + le(b, local + 28, 2);
    if (data > b.size() || csize > b.size() - data) return "its entry " + quote(name) + " is cut short";
    std::string inflated;  // a deflated entry's bytes (method 8); stored entries are read in place
    if (method == 8) {
      if (usize > (uint64_t{1} << 31)) continue;  // a large weight: its CRC is PyTorch's to check
      inflated.resize(static_cast<size_t>(usize));
      z_stream zs{};
      if (inflateInit2(&zs, -MAX_WBITS) != Z_OK) return "";
      zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(b.data() + data));
      zs.avail_in = static_cast<uInt>(csize);
      zs.next_out = reinterpret_cast<Bytef*>(inflated.data());
      zs.avail_out = static_cast<uInt>(usize);
      const int rc = inflate(&zs, Z_FINISH);
      const bool ok = rc == Z_STREAM_END && zs.total_out == usize;
      inflateEnd(&zs);
      if (!ok) return "its entry " + quote(name) + " does not inflate (damaged)";
    } else if (method != 0) {
      return "its entry " + quote(name) + " uses zip method " + std::to_string(method) + " (damaged)";
    }
    const char* bytes_at = method == 8 ? inflated.data() : b.data() + data;
    const uint64_t n = method == 8 ? inflated.size() : csize;
    const uLong got =
        crc32(crc32(0L, Z_NULL, 0), reinterpret_cast<const Bytef*>(bytes_at), static_cast<uInt>(n));
    if (got != crc)
      return "its entry " + quote(name) +
             " fails its CRC-32 check (the file changed on disk or in transfer); use another checkpoint of "
             "the run (last.pt / best.pt) or copy it again";
    if (code) {
      const std::string text(bytes_at, static_cast<size_t>(n));
      for (const std::string& line : split_lines(text)) {
        const std::string t = trim(line);
        if (t.compare(0, 4, "def ") == 0 || t.compare(0, 1, "@") == 0 || t.find("import") == 0)
          return "it holds TorchScript code (" + quote(name) + ": " + quote(t) +
                 ") that loading would run; phonemenet checkpoints hold no code, so it was not written by "
                 "phonemenet and is not loaded";
      }
    }
  }
  return "";
}

void open_archive_bytes(torch::serialize::InputArchive& archive, const std::string& bytes,
                        const std::string& path) {
  // The archive is checked first: every entry's CRC-32 (a flipped bit in data.pkl, the config or the
  // trainer state, would otherwise load as a different value or make PyTorch's reader fail in ways it
  // calls its own bugs: "INTERNAL ASSERT FAILED ... please report a bug to PyTorch"), and no TorchScript
  // methods (torch::jit::load runs a module's __setstate__ while loading: a downloaded run could run code).
  const std::string problem = checkpoint_zip_problem(bytes);
  if (!problem.empty()) {
    const bool damage = problem.find("TorchScript code") == std::string::npos;
    throw DataError(path + (damage ? ": the checkpoint is damaged: " : ": refusing the checkpoint: ") +
                    problem);
  }
  try {
    archive.load_from(bytes.data(), bytes.size(), torch::Device(torch::kCPU));
  } catch (const c10::Error& e) {
    std::string why = describe_exception(e);
    if (why.find("INTERNAL ASSERT") != std::string::npos || why.find("report a bug") != std::string::npos)
      why = "its contents do not decode (damaged, or not written by phonemenet)";
    throw DataError(path + ": unreadable checkpoint: " + why);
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

std::vector<std::string> config_differences(const std::string& yaml_a, const std::string& yaml_b,
                                            const std::string& defaults_yaml) {
  std::map<std::string, std::string> a, b, defaults;
  checkpoint_detail::flatten_yaml(YAML::Load(yaml_a), "", a);
  checkpoint_detail::flatten_yaml(YAML::Load(yaml_b), "", b);
  if (!defaults_yaml.empty()) checkpoint_detail::flatten_yaml(YAML::Load(defaults_yaml), "", defaults);
  std::vector<std::string> diff;
  for (const auto& [k, v] : a) {
    auto it = b.find(k);
    if (it == b.end() || it->second != v) diff.push_back(k);
  }
  for (const auto& [k, v] : b) {
    if (a.find(k) != a.end()) continue;
    const auto d = defaults.find(k);
    if (d == defaults.end() || d->second != v) diff.push_back(k);
  }
  std::sort(diff.begin(), diff.end());
  return diff;
}

std::vector<std::string> config_differences(const std::string& yaml_a, const std::string& yaml_b) {
  return config_differences(yaml_a, yaml_b, "");
}

}  // namespace phonemenet
