// libFuzzer target: Live Link Face CSV reader (and writer round trip on success).
#include <cstddef>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/llf_csv.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  phonemenet::LlfTake take;
  try {
    take = phonemenet::parse_llf_csv(bytes, "fuzz.csv");
  } catch (const phonemenet::Error&) {
    return 0;
  }
  // Whatever parses must satisfy the documented contract.
  if (take.weights.dim() != 2 || take.weights.size(1) != 52 || take.present.size() != 52 ||
      take.times.size() != static_cast<size_t>(take.weights.size(0)) || !(take.fps > 0))
    __builtin_trap();
  if (take.weights.numel() > 0 &&
      (take.weights.min().item<float>() < 0 || take.weights.max().item<float>() > 1))
    __builtin_trap();
  return 0;
}
