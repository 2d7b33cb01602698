#include "phonemenet/train/adam_kernel.h"

#include <cmath>

namespace phonemenet::adam_kernel {

// Each line is one of the stock step's tensor ops, rounded to float as that op is.
void update(float* __restrict p, const float* __restrict g, float* __restrict m, float* __restrict v,
            int64_t n, const Scalars& s) {
  const float b1 = s.beta1, b2 = s.beta2, c1 = s.one_minus_beta1, c2 = s.one_minus_beta2;
  const float sq = s.sqrt_bias2, eps = s.eps, step = s.neg_step_size, l2 = s.l2, decay = s.decay;
  if (l2 != 0.0f) {
    for (int64_t i = 0; i < n; ++i) {
      const float gi = g[i] + l2 * p[i];
      const float mi = b1 * m[i] + c1 * gi;
      const float vi = b2 * v[i] + c2 * gi * gi;
      m[i] = mi;
      v[i] = vi;
      p[i] = p[i] + step * mi / (std::sqrt(vi) / sq + eps);
    }
    return;
  }
  for (int64_t i = 0; i < n; ++i) {
    const float gi = g[i];
    const float pi = p[i] * decay;
    const float mi = b1 * m[i] + c1 * gi;
    const float vi = b2 * v[i] + c2 * gi * gi;
    m[i] = mi;
    v[i] = vi;
    p[i] = pi + step * mi / (std::sqrt(vi) / sq + eps);
  }
}

}  // namespace phonemenet::adam_kernel
