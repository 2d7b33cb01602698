#pragma once
/// Named tensors in and out of a torch::nn::Module, with the checks torch::load lacks
/// (it accepts wrong shapes silently and ignores extra keys; see reference/aesthetics.md §4.5).
///
/// Typical use (the file is read outside modules/):
///   SafetensorsFile f = read_safetensors(path);
///   load_named_tensors(*encoder, f.tensors, path);
#include <torch/nn/module.h>
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace phonemenet {

/// Every defined parameter, then every defined buffer, of `module` (recursive, dotted names as in
/// named_parameters()).
/// The tensors share storage with the module (detach() them before writing if you like).
std::vector<std::pair<std::string, torch::Tensor>> named_tensors(const torch::nn::Module& module);

/// Copies `tensors` into the module's parameters and buffers by name, under NoGradGuard,
/// converting dtype and device to the module's. Before copying anything it checks that the names
/// are exactly the module's (no missing, no unexpected, no duplicates), that every shape matches,
/// and that no floating tensor is given as integers (or vice versa); ALL problems are reported in
/// one DataError: "<source_name>: cannot load weights: 1 missing (a.weight [3, 4]); 1 unexpected
/// (b.bias [5]); 1 shape mismatch (c.weight: file [2] vs module [3])". Nothing is copied on error.
void load_named_tensors(torch::nn::Module& module,
                        const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                        const std::string& source_name);

/// Sets requires_grad on every parameter of `module` (frozen = set_requires_grad(m, false)).
void set_requires_grad(torch::nn::Module& module, bool requires_grad);

/// Elements of the parameters of `module` (recursive): all, and those with requires_grad.
struct ParameterCounts {
  int64_t total = 0, trainable = 0;
  int64_t frozen() const { return total - trainable; }
};
ParameterCounts parameter_counts(const torch::nn::Module& module);

/// One node of a module tree (`phonemenet model summary`): the module's name, type and counts, and
/// its children `depth` levels down (a leaf has no children).
struct ModuleNode {
  std::string name, type;
  ParameterCounts counts;
  std::vector<ModuleNode> children;
};
ModuleNode module_tree(const std::string& name, const torch::nn::Module& module, int depth);

}  // namespace phonemenet
