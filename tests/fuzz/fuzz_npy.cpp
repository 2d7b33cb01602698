// libFuzzer target: parse_npy must either return a tensor or throw phonemenet::Error.
#include <cstddef>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/npy.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  try {
    const torch::Tensor t = phonemenet::parse_npy(bytes, "fuzz.npy");
    if (!t.is_contiguous()) __builtin_trap();
  } catch (const phonemenet::Error&) {
  }
  return 0;
}
