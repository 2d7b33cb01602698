#pragma once
/// The optimizer step and gradient clipping the Trainer (and `phonemenet bench train`) run.
///
/// make_optimizer returns a torch::optim::Adam or AdamW (`train.<stage>.optimizer`): the same
/// options, parameter state (AdamParamState / AdamWParamState) and checkpoint format as the stock
/// classes, so runs and checkpoints are interchangeable with them. Only step() differs: every
/// contiguous float32 CPU parameter is updated in one fused pass over its data (read p, g, m, v
/// once, write p, m, v) instead of the stock step's nine tensor ops, each a full pass with
/// temporaries the size of the parameter. The arithmetic is the stock step's, in the same order:
///
///   Adam:   g ← g + wd·p                AdamW: p ← p·(1 − lr·wd)
///   m ← β1·m + (1 − β1)·g     v ← β2·v + (1 − β2)·g·g
///   p ← p − (lr / (1 − β1^t))·m / (√v / √(1 − β2^t) + ε)
///
/// (equal to the stock step up to float rounding; tests/unit/train/test_trainer.cpp). AMSGrad, and
/// any parameter that is not contiguous float32 on the CPU, take the stock step.
#include <torch/optim/optimizer.h>
#include <torch/types.h>

#include <memory>
#include <vector>

#include "phonemenet/config/train_config.h"

namespace phonemenet {

/// Adam or AdamW over `params` with c.lr, c.betas, c.eps, c.weight_decay. `fused` false gives the
/// stock torch::optim classes (benchmarks compare the two).
std::unique_ptr<torch::optim::Optimizer> make_optimizer(const StageTrainConfig& c,
                                                        const std::vector<torch::Tensor>& params,
                                                        bool fused = true);

/// Parameter updates the fused pass has made so far (0 for the stock classes, and for steps that
/// fell back to the stock step).
int64_t fused_updates(const torch::optim::Optimizer& optimizer);

/// Before backward: drops every gradient instead of zero-filling it (the stock zero_grad), so that
/// backward writes each gradient instead of adding it into zeros: one fill and one add pass over
/// every parameter saved per step. Returns which parameters had a gradient (for fill_missing_grads).
std::vector<bool> clear_grads(const std::vector<torch::Tensor>& params);

/// After backward: a parameter that had a gradient before clear_grads (`had`) but got none from
/// backward gets a zero one, exactly what it would hold after the stock zero_grad (so Adam still
/// applies its momentum to it, as torch::optim does); one that never had a gradient stays without,
/// and the optimizer skips it, as before.
void fill_missing_grads(const std::vector<torch::Tensor>& params, const std::vector<bool>& had);

/// Global L2 norm clipping with torch::nn::utils::clip_grad_norm_'s numbers (per-parameter norms,
/// then the norm of those; coefficient max_norm / (norm + 1e-6)), but the gradients are only
/// multiplied when the coefficient is not ≥ 1 (the stock function multiplies by 1.0 otherwise: a
/// full pass over every gradient each step; a NaN norm still makes every gradient NaN, as there). max_norm ≤
/// 0 or infinite: no clipping. Returns the norm before clipping (0 when no parameter has a gradient).
double clip_grad_norm(const std::vector<torch::Tensor>& params, double max_norm);

}  // namespace phonemenet
