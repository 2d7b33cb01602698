#pragma once
// Small tensor helpers the module tests share.
#include <gtest/gtest.h>
#include <torch/types.h>

#include <cstdint>
#include <vector>

namespace phonemenet::test {

/// An int64 tensor of the values.
inline torch::Tensor longs(std::vector<int64_t> v) {
  return torch::tensor(v, torch::kLong);
}

/// The largest |a − b|; a failed EXPECT and 1e30 when the shapes differ.
inline double max_abs(const torch::Tensor& a, const torch::Tensor& b) {
  EXPECT_EQ(a.sizes(), b.sizes());
  if (a.sizes() != b.sizes()) return 1e30;
  return (a - b).abs().max().item<double>();
}

}  // namespace phonemenet::test
