#pragma once
/// Range checks shared by the config converters (model_config.cpp, baseline_config.cpp): each reads
/// one key with a default and fails with "file:line: path.key: expected ..., got ..."
/// (ConfigReader::fail). Internal to config/.
#include <cstdint>
#include <string>

#include "phonemenet/core/config.h"

namespace phonemenet::config_checks {

/// Model sizes (widths, layers, heads, codes) beyond this are typos: 2e9 would end in an allocator
/// error naming no key.
constexpr int64_t kMaxModelSize = 1 << 16;

/// An integer in [min, kMaxModelSize] (`vertices` has no upper bound).
inline int64_t positive(ConfigReader& r, const char* key, int64_t def, int64_t min = 1) {
  const int64_t v = r.get<int64_t>(key, def);
  if (v < min) r.fail(key, "expected an integer >= " + std::to_string(min) + ", got " + std::to_string(v));
  if (v > kMaxModelSize && std::string(key) != "vertices")
    r.fail(key, "expected at most " + std::to_string(kMaxModelSize) + ", got " + std::to_string(v));
  return v;
}

/// A number in [0, 1).
inline double probability(ConfigReader& r, const char* key, double def) {
  const double v = r.get<double>(key, def);
  if (!(v >= 0 && v < 1)) r.fail(key, "expected a probability in [0, 1), got " + std::to_string(v));
  return v;
}

/// A number >= 0 (NaN fails).
inline double non_negative(ConfigReader& r, const char* key, double def) {
  const double v = r.get<double>(key, def);
  if (!(v >= 0)) r.fail(key, "expected a number >= 0, got " + std::to_string(v));
  return v;
}

/// Fails `key` when `heads` does not divide `width` (named `width_key`).
inline void divides(ConfigReader& r, const char* key, int64_t heads, int64_t width, const char* width_key) {
  if (width % heads != 0)
    r.fail(key, std::to_string(heads) + " heads do not divide " + width_key + " " + std::to_string(width));
}

}  // namespace phonemenet::config_checks
