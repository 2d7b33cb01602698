#pragma once
/// Training checkpoints: one file holding the model (every parameter and buffer by name), the
/// optimizer state, the torch RNG states, the trainer's position (step, epoch, batch within the
/// epoch, running sums) and the resolved config. Files are written atomically (temp file in the
/// same folder, fsync, rename, fsync of the folder), so a `kill -9` leaves either the old or the
/// new checkpoint, never a torn one.
///
/// Loading checks every stored tensor's name and shape against the module built from the current
/// config (LibTorch would accept mismatched shapes silently) and lists every mismatch in one error.
#include <nlohmann/json.hpp>
#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>
#include <torch/types.h>

#include <map>
#include <string>
#include <vector>

#include "phonemenet/core/bytes.h"  // write_file_atomic

namespace phonemenet {

/// Everything in a checkpoint except the module and optimizer tensors.
struct CheckpointMeta {
  std::string stage;        ///< "vqvae" | "phonemenet"
  std::string config_yaml;  ///< resolved config of the run that wrote it
  nlohmann::json state;     ///< trainer position (step, epoch, batch, sums, best, ...)
  torch::Tensor rng_cpu;    ///< CPU generator state (uint8), undefined = not stored
  torch::Tensor rng_cuda;   ///< CUDA generator state of the training device, or undefined
};

/// Serialises module + optimizer (may be null) + meta to bytes / to a file (atomically).
std::string checkpoint_bytes(const torch::nn::Module& module, const torch::optim::Optimizer* optimizer,
                             const CheckpointMeta& meta);
void save_checkpoint(const std::string& path, const torch::nn::Module& module,
                     const torch::optim::Optimizer* optimizer, const CheckpointMeta& meta);

/// Reads a checkpoint: copies every parameter and buffer into `module` after checking that the
/// file has exactly the module's names with the module's shapes (DataError "path: ... missing
/// 'a.b' ...; unexpected 'c'; 'd' has shape [3, 4], the model [5, 4]" otherwise), loads the
/// optimizer state when `optimizer` is not null, and returns the meta. Tensors are moved to the
/// module's device. Throws DataError for a missing or unreadable file.
CheckpointMeta load_checkpoint(const std::string& path, torch::nn::Module& module,
                               torch::optim::Optimizer* optimizer);

/// load_checkpoint from the bytes of a checkpoint (checkpoint_bytes); `name` stands for the file in
/// messages. Data-parallel ranks load rank 0's state this way.
CheckpointMeta load_checkpoint_bytes(const std::string& bytes, const std::string& name,
                                     torch::nn::Module& module, torch::optim::Optimizer* optimizer);

/// An exclusive writer's lock on a run directory: flock(2) on DIR/.lock, held for the object's
/// life and released by the kernel when the process ends (kill -9 included), so a stale file never
/// blocks. The file names the holder (pid, host, start time, what it does). A second writer, in
/// this or another process, gets DataError naming the directory and the holder; `what` describes
/// this writer in the file ("train --stage vqvae"). On a filesystem without flock (some NFS and
/// Lustre mounts: ENOLCK, ENOSYS, EOPNOTSUPP) nothing is locked and held() is false: the caller
/// warns (why_not_held()) instead of refusing to train.
class RunDirLock {
 public:
  RunDirLock(const std::string& dir, const std::string& what);
  ~RunDirLock();
  RunDirLock(const RunDirLock&) = delete;
  RunDirLock& operator=(const RunDirLock&) = delete;
  bool held() const { return fd_ >= 0; }
  const std::string& why_not_held() const { return why_not_; }

 private:
  int fd_ = -1;
  std::string why_not_;
};

/// Only the meta (config, state) of a checkpoint, without touching any module.
CheckpointMeta read_checkpoint_meta(const std::string& path);

/// Named parameters + buffers of a module with their shapes (what load_checkpoint compares).
std::map<std::string, std::vector<int64_t>> module_tensor_shapes(const torch::nn::Module& module);

/// Current RNG state of the default generator of `device` (CPU, or that CUDA device).
torch::Tensor get_rng_state(const torch::Device& device);
void set_rng_state(const torch::Device& device, const torch::Tensor& state);

/// Key paths ("train.vqvae.lr") whose values differ between two YAML documents (added and removed
/// keys included), sorted.
std::vector<std::string> config_differences(const std::string& yaml_a, const std::string& yaml_b);
/// The same, except that a key absent from yaml_a (a config written before the key existed) whose
/// value in yaml_b equals its value in defaults_yaml (every key at its default) is not a difference:
/// new keys default to the behaviour they were added beside, so the older run trained with it.
std::vector<std::string> config_differences(const std::string& yaml_a, const std::string& yaml_b,
                                            const std::string& defaults_yaml);

}  // namespace phonemenet
