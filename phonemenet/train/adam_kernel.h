#pragma once
/// The fused Adam/AdamW update over one float array (train/optimizer.h says what it computes).
/// No LibTorch here: this file is compiled with -O3 -fno-math-errno so that the loop vectorises.
#include <cstdint>

namespace phonemenet::adam_kernel {

struct Scalars {
  float beta1 = 0.9f, beta2 = 0.999f;                     ///< β1, β2
  float one_minus_beta1 = 0.1f, one_minus_beta2 = 1e-3f;  ///< 1 − β1, 1 − β2 (as the stock step rounds them)
  float sqrt_bias2 = 1.0f;                                ///< √(1 − β2^t)
  float eps = 1e-8f;
  float neg_step_size = -1e-3f;  ///< −lr / (1 − β1^t)
  float l2 = 0.0f;               ///< Adam's weight decay: g ← g + l2·p (0 = none)
  float decay = 1.0f;            ///< AdamW's: p ← p·decay first (1 = none)
};

/// p, g, m (exp_avg), v (exp_avg_sq) are n floats each and do not overlap.
void update(float* p, const float* g, float* m, float* v, int64_t n, const Scalars& s);

}  // namespace phonemenet::adam_kernel
