// libFuzzer target: parse_wav must either return [C, N] float32 audio or throw phonemenet::Error.
#include <cstddef>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/wav.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  try {
    const phonemenet::Audio a = phonemenet::parse_wav(bytes, "fuzz.wav");
    if (a.samples.dim() != 2 || a.sample_rate <= 0) __builtin_trap();
  } catch (const phonemenet::Error&) {
  }
  return 0;
}
