#pragma once
/// Portable deterministic random numbers (SplitMix64). The standard library's distributions
/// differ between implementations; these give the same values on every platform, so corpora,
/// split orders and sampler orders are pure functions of their seeds.
#include <cstdint>
#include <initializer_list>

namespace phonemenet {

/// One SplitMix64 output mixing `x + golden gamma` (a stateless hash of a 64-bit value). Inline:
/// the CPU dropout draws one per element.
inline uint64_t splitmix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

/// A seed derived from a parent seed and a path of integers (subject, sentence, epoch, ...):
/// independent streams for independent purposes.
uint64_t derive_seed(uint64_t seed, std::initializer_list<uint64_t> path);

/// SplitMix64 generator with uniform, integer and normal draws.
class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed = 0) : state_(seed) {}
  /// Next raw 64-bit value.
  uint64_t next();
  /// Uniform in [0, 1) with 53 random bits.
  double uniform();
  /// Uniform in [lo, hi).
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  /// Unbiased integer in [0, bound) (rejection sampling); bound must be > 0.
  uint64_t below(uint64_t bound);
  /// Standard normal (Box-Muller, one value per call).
  double normal();
  /// The raw state (for checkpoints); set_state restores it exactly.
  uint64_t state() const { return state_; }
  void set_state(uint64_t s) { state_ = s; }

 private:
  uint64_t state_;
};

}  // namespace phonemenet
