#include "phonemenet/core/timing.h"

#include <cmath>

#include "phonemenet/core/errors.h"

namespace phonemenet {

std::vector<int64_t> round_cumulative(const std::vector<double>& values, double scale,
                                      const std::string& what) {
  std::vector<int64_t> counts;
  counts.reserve(values.size());
  double cumulative = 0;
  int64_t previous = 0;
  for (size_t i = 0; i < values.size(); ++i) {
    const double d = values[i];
    if (!std::isfinite(d) || d < 0) {
      throw DataError(what + ": duration " + std::to_string(i) + " is " + std::to_string(d) +
                      " (need a finite value >= 0)");
    }
    cumulative += d;
    const int64_t boundary = std::llround(cumulative * scale);
    counts.push_back(boundary - previous);
    previous = boundary;
  }
  return counts;
}

}  // namespace phonemenet
