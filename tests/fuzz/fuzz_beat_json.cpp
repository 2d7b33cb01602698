// libFuzzer target: BEAT JSON reader.
#include <cstddef>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/beat_json.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  try {
    const phonemenet::BeatTake take = phonemenet::parse_beat_json(bytes, "fuzz.json");
    if (take.weights.size(1) != 52 || take.present.size() != 52 ||
        take.times.size() != static_cast<size_t>(take.weights.size(0)))
      __builtin_trap();
  } catch (const phonemenet::Error&) {
  }
  return 0;
}
