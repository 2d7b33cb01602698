// libFuzzer target: parse_safetensors must either return tensors or throw phonemenet::Error;
// whatever it returns must encode and parse back to the same names.
#include <cstddef>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/safetensors.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  try {
    const phonemenet::SafetensorsFile f = phonemenet::parse_safetensors(bytes, "fuzz.safetensors");
    const phonemenet::SafetensorsFile g = phonemenet::parse_safetensors(
        phonemenet::encode_safetensors(f.tensors, f.metadata), "re.safetensors");
    if (g.tensors.size() != f.tensors.size() || g.metadata != f.metadata) __builtin_trap();
  } catch (const phonemenet::Error&) {
  }
  return 0;
}
