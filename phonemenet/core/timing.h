#pragma once
/// Durations to whole frames without drift: boundaries are rounded, not durations.
#include <cstdint>
#include <string>
#include <vector>

namespace phonemenet {

/// values [n] (non-negative, finite) × scale → integer counts [n] by rounding the cumulative
/// boundaries: c_k = round(scale · Σ_{j≤k} values[j]), counts[k] = c_k − c_{k−1}. The counts sum
/// to round(scale · Σ values), so a sentence's frame total never drifts by more than ½ frame.
/// Throws DataError "<what>: duration k is v (need a finite value >= 0)" for a bad value.
std::vector<int64_t> round_cumulative(const std::vector<double>& values, double scale,
                                      const std::string& what = "durations");

}  // namespace phonemenet
