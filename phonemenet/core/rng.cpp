#include "phonemenet/core/rng.h"

#include <cmath>

namespace phonemenet {

uint64_t SplitMix64::next() {
  const uint64_t out = splitmix64(state_);
  state_ += 0x9E3779B97F4A7C15ULL;
  return out;
}

double SplitMix64::uniform() {
  return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0);
}

uint64_t SplitMix64::below(uint64_t bound) {
  const uint64_t limit = UINT64_MAX - UINT64_MAX % bound;
  uint64_t x;
  do x = next();
  while (x >= limit);
  return x % bound;
}

double SplitMix64::normal() {
  constexpr double kPi = 3.14159265358979323846;
  double u1 = uniform();
  const double u2 = uniform();
  if (u1 < 1e-300) u1 = 1e-300;
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * kPi * u2);
}

uint64_t derive_seed(uint64_t seed, std::initializer_list<uint64_t> path) {
  SplitMix64 rng(seed ^ 0x5EEDF00DCAFEULL);
  uint64_t s = rng.next();
  for (uint64_t p : path) {
    SplitMix64 step(s ^ (p * 0xD6E8FEB86659FD93ULL + 0x632BE59BD9B4E019ULL));
    s = step.next();
  }
  return s;
}

}  // namespace phonemenet
