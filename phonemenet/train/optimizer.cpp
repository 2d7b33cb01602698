// train/optimizer.h: the fused Adam / AdamW step, gradient bookkeeping and clipping.
#include "phonemenet/train/optimizer.h"

#include <ATen/Parallel.h>
#include <c10/util/string_utils.h>
#include <torch/optim/adam.h>
#include <torch/optim/adamw.h>
#include <torch/torch.h>

#include <cmath>
#include <memory>

#include "phonemenet/train/adam_kernel.h"

namespace phonemenet {

namespace optimizer_detail {

bool fusable(const torch::Tensor& p) {
  return p.grad().defined() && p.device().is_cpu() && p.scalar_type() == torch::kFloat &&
         p.grad().scalar_type() == torch::kFloat && p.is_contiguous() && p.grad().is_contiguous() &&
         !p.grad().is_sparse();
}

// One parameter: the stock state initialisation, then the fused update split over the intra-op
// threads (each chunk is independent).
template <class State>
void fused_update(torch::optim::Optimizer& opt, const torch::Tensor& p, double lr, double beta1, double beta2,
                  double eps, double weight_decay, bool decoupled) {
  auto& slot = opt.state()[c10::guts::to_string(p.unsafeGetTensorImpl())];
  if (!slot) {
    auto st = std::make_unique<State>();
    st->step(0);
    st->exp_avg(torch::zeros_like(p, torch::MemoryFormat::Preserve));
    st->exp_avg_sq(torch::zeros_like(p, torch::MemoryFormat::Preserve));
    slot = std::move(st);
  }
  auto& st = static_cast<State&>(*slot);
  st.step(st.step() + 1);
  const double bias1 = 1 - std::pow(beta1, static_cast<double>(st.step()));
  const double bias2 = 1 - std::pow(beta2, static_cast<double>(st.step()));
  adam_kernel::Scalars s;
  s.beta1 = static_cast<float>(beta1);
  s.beta2 = static_cast<float>(beta2);
  s.one_minus_beta1 = static_cast<float>(1 - beta1);
  s.one_minus_beta2 = static_cast<float>(1 - beta2);
  s.sqrt_bias2 = static_cast<float>(std::sqrt(bias2));
  s.eps = static_cast<float>(eps);
  s.neg_step_size = static_cast<float>(-(lr / bias1));
  if (weight_decay != 0) {
    if (decoupled)
      s.decay = static_cast<float>(1 - lr * weight_decay);
    else
      s.l2 = static_cast<float>(weight_decay);
  }
  torch::Tensor m = st.exp_avg(), v = st.exp_avg_sq();
  TORCH_CHECK(m.is_contiguous() && v.is_contiguous() && m.numel() == p.numel() && v.numel() == p.numel(),
              "optimizer state does not match its parameter ", p.sizes());
  float* pd = p.data_ptr<float>();
  const float* gd = p.grad().data_ptr<float>();
  float* md = m.data_ptr<float>();
  float* vd = v.data_ptr<float>();
  at::parallel_for(0, p.numel(), 1 << 15, [&](int64_t begin, int64_t end) {
    adam_kernel::update(pd + begin, gd + begin, md + begin, vd + begin, end - begin, s);
  });
  // Written through raw pointers: bump the version counters as the stock in-place ops do (caches
  // keyed on them, e.g. PhonemeNet::fused_input_embedding, and autograd's saved-tensor check).
  for (const torch::Tensor& t : {p, m, v}) t.unsafeGetTensorImpl()->bump_version();
}

struct FusedCount {
  virtual ~FusedCount() = default;
  int64_t updates = 0;
};

template <class Base, class Options, class State, bool kDecoupled>
class Fused : public Base, public FusedCount {
 public:
  Fused(const std::vector<torch::Tensor>& params, Options o) : Base(params, o) {}
  torch::Tensor step(torch::optim::Optimizer::LossClosure closure = nullptr) override {
    torch::Tensor loss = {};
    if (closure) {  // first, so that the gradients it makes are the ones checked below
      at::AutoGradMode enable_grad(true);
      loss = closure();
    }
    bool all = true;
    for (const auto& group : this->param_groups()) {
      if (static_cast<const Options&>(group.options()).amsgrad()) all = false;
      for (const auto& p : group.params())
        if (p.grad().defined() && !fusable(p)) all = false;
    }
    if (!all) {
      Base::step();
      return loss;
    }
    torch::NoGradGuard no_grad;
    for (auto& group : this->param_groups()) {
      const auto& o = static_cast<const Options&>(group.options());
      for (auto& p : group.params()) {
        if (!p.grad().defined()) continue;
        fused_update<State>(*this, p, o.lr(), std::get<0>(o.betas()), std::get<1>(o.betas()), o.eps(),
                            o.weight_decay(), kDecoupled);
        ++updates;
      }
    }
    return loss;
  }
};

}  // namespace optimizer_detail

std::unique_ptr<torch::optim::Optimizer> make_optimizer(const StageTrainConfig& c,
                                                        const std::vector<torch::Tensor>& params,
                                                        bool fused) {
  using namespace torch::optim;
  if (c.optimizer == "adamw") {
    AdamWOptions o(c.lr);
    o.betas({c.betas[0], c.betas[1]}).eps(c.eps).weight_decay(c.weight_decay);
    if (!fused) return std::make_unique<AdamW>(params, o);
    return std::make_unique<optimizer_detail::Fused<AdamW, AdamWOptions, AdamWParamState, true>>(params, o);
  }
  AdamOptions o(c.lr);
  o.betas({c.betas[0], c.betas[1]}).eps(c.eps).weight_decay(c.weight_decay);
  if (!fused) return std::make_unique<Adam>(params, o);
  return std::make_unique<optimizer_detail::Fused<Adam, AdamOptions, AdamParamState, false>>(params, o);
}

int64_t fused_updates(const torch::optim::Optimizer& optimizer) {
  const auto* f = dynamic_cast<const optimizer_detail::FusedCount*>(&optimizer);
  return f ? f->updates : 0;
}

std::vector<bool> clear_grads(const std::vector<torch::Tensor>& params) {
  std::vector<bool> had;
  had.reserve(params.size());
  for (const auto& p : params) {
    torch::Tensor t = p;  // shares the TensorImpl
    had.push_back(t.grad().defined());
    t.mutable_grad().reset();
  }
  return had;
}

void fill_missing_grads(const std::vector<torch::Tensor>& params, const std::vector<bool>& had) {
  TORCH_CHECK(had.size() == params.size(), "fill_missing_grads: ", had.size(), " flags for ", params.size(),
              " parameters");
  for (size_t i = 0; i < params.size(); ++i) {
    torch::Tensor t = params[i];
    if (had[i] && !t.grad().defined()) t.mutable_grad() = torch::zeros_like(t, torch::MemoryFormat::Preserve);
  }
}

double clip_grad_norm(const std::vector<torch::Tensor>& params, double max_norm) {
  std::vector<torch::Tensor> grads, norms;
  for (const auto& p : params)
    if (p.grad().defined()) grads.push_back(p.grad());
  if (grads.empty()) return 0.0;
  torch::NoGradGuard no_grad;
  for (const auto& g : grads) norms.push_back(g.norm(2));
  const torch::Tensor total = torch::stack(norms).norm(2);
  const double norm = total.item<double>();
  if (!(max_norm > 0) || std::isinf(max_norm)) return norm;
  // The stock function's coefficient, as a tensor op in float (so clipped values match it).
  const torch::Tensor coef = torch::clamp(max_norm / (total + 1e-6), c10::nullopt, 1.0);
  if (!(coef.item<double>() >= 1.0))  // NaN included, as the stock function
    for (auto& g : grads) g.mul_(coef);
  return norm;
}

}  // namespace phonemenet
