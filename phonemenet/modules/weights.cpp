#include "phonemenet/modules/weights.h"

#include <map>
#include <sstream>

#include "phonemenet/core/errors.h"

namespace phonemenet {

namespace weights_detail {

std::string shape_text(const torch::Tensor& t) {
  std::ostringstream s;
  s << t.sizes();
  return s.str();
}

enum class Kind { kFloat, kInteger, kBool, kComplex };
Kind kind_of(const torch::Tensor& t) {
  if (t.is_complex()) return Kind::kComplex;
  if (t.is_floating_point()) return Kind::kFloat;
  if (t.scalar_type() == torch::kBool) return Kind::kBool;
  return Kind::kInteger;
}

void append_group(std::string& message, const std::vector<std::string>& items, const char* what) {
  if (items.empty()) return;
  if (!message.empty()) message += "; ";
  message += std::to_string(items.size()) + " " + what + " (";
  for (size_t i = 0; i < items.size(); ++i) message += (i ? ", " : "") + items[i];
  message += ")";
}

}  // namespace weights_detail

std::vector<std::pair<std::string, torch::Tensor>> named_tensors(const torch::nn::Module& module) {
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (const auto& p : module.named_parameters())
    if (p.value().defined()) out.emplace_back(p.key(), p.value());
  for (const auto& b : module.named_buffers())
    if (b.value().defined()) out.emplace_back(b.key(), b.value());
  return out;
}

void load_named_tensors(torch::nn::Module& module,
                        const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                        const std::string& source_name) {
  using weights_detail::shape_text;
  std::map<std::string, torch::Tensor> targets;
  std::vector<std::string> order;
  for (auto& [name, t] : named_tensors(module)) {
    targets.emplace(name, t);
    order.push_back(name);
  }
  std::vector<std::string> unexpected, duplicates, mismatched, wrong_kind, missing;
  std::map<std::string, const torch::Tensor*> given;
  for (const auto& [name, t] : tensors) {
    if (!given.emplace(name, &t).second) {
      duplicates.push_back(name);
      continue;
    }
    auto it = targets.find(name);
    if (it == targets.end()) {
      unexpected.push_back(name + " " + (t.defined() ? shape_text(t) : "undefined"));
    } else if (!t.defined() || t.sizes() != it->second.sizes()) {
      mismatched.push_back(name + ": file " + (t.defined() ? shape_text(t) : "undefined") + " vs module " +
                           shape_text(it->second));
    } else if (weights_detail::kind_of(t) != weights_detail::kind_of(it->second)) {
      std::ostringstream s;
      s << name << ": file " << t.scalar_type() << " vs module " << it->second.scalar_type();
      wrong_kind.push_back(s.str());
    }
  }
  for (const auto& name : order)
    if (!given.count(name)) missing.push_back(name + " " + shape_text(targets.at(name)));
  std::string message;
  weights_detail::append_group(message, missing, "missing");
  weights_detail::append_group(message, unexpected, "unexpected");
  weights_detail::append_group(message, mismatched, "shape mismatch");
  weights_detail::append_group(message, wrong_kind, "dtype mismatch");
  weights_detail::append_group(message, duplicates, "duplicate");
  if (!message.empty()) throw DataError(source_name + ": cannot load weights: " + message);
  torch::NoGradGuard no_grad;
  for (const auto& [name, t] : tensors) targets.at(name).copy_(t);
}

void set_requires_grad(torch::nn::Module& module, bool requires_grad) {
  for (auto& p : module.parameters()) p.set_requires_grad(requires_grad);
}

ParameterCounts parameter_counts(const torch::nn::Module& module) {
  ParameterCounts c;
  for (const auto& p : module.parameters()) {
    c.total += p.numel();
    if (p.requires_grad()) c.trainable += p.numel();
  }
  return c;
}

ModuleNode module_tree(const std::string& name, const torch::nn::Module& module, int depth) {
  ModuleNode n{name, module.name(), parameter_counts(module), {}};
  if (depth > 0)
    for (const auto& c : module.named_children())
      n.children.push_back(module_tree(c.key(), *c.value(), depth - 1));
  return n;
}

}  // namespace phonemenet
