// libFuzzer target: Live Link Face CSV reader. The first byte picks the options (strict, mask_gaps,
// max_gap_frames 0..3, swap); whatever parses must satisfy the documented contract: weights in
// [0, 1] and finite, one time, validity flag per sample, segments inside the take and over valid
// samples only, repair counts consistent with the gaps.
#include <torch/torch.h>

#include <cstddef>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/llf_csv.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  phonemenet::LlfReadOptions o;
  o.strict = (data[0] & 1) != 0;
  o.mask_gaps = (data[0] & 2) != 0;
  o.max_gap_frames = (data[0] >> 2) & 3;
  o.swap_jaw_mouth_lr = (data[0] & 16) != 0;
  const std::string bytes(reinterpret_cast<const char*>(data) + 1, size - 1);
  phonemenet::LlfTake take;
  try {
    take = phonemenet::parse_llf_csv(bytes, "fuzz.csv", o);
  } catch (const phonemenet::Error&) {
    return 0;
  }
  const int64_t T = take.weights.dim() == 2 ? take.weights.size(0) : -1;
  if (T < 1 || take.weights.size(1) != 52 || take.present.size() != 52 ||
      take.times.size() != static_cast<size_t>(T) || take.valid.size() != static_cast<size_t>(T) ||
      !(take.fps > 0))
    __builtin_trap();
  if (take.weights.min().item<float>() < 0 || take.weights.max().item<float>() > 1) __builtin_trap();
  if (take.rotations.defined() && !torch::isfinite(take.rotations).all().item<bool>()) __builtin_trap();
  int64_t gap_frames = 0;
  for (const auto& g : take.repairs.gaps) {
    if (g.frames < 1 || g.frame < 0 || g.frame + g.frames > T) __builtin_trap();
    gap_frames += g.frames;
  }
  if (gap_frames != take.repairs.filled_frames + take.repairs.invalid_frames) __builtin_trap();
  if (o.strict && !take.repairs.gaps.empty()) __builtin_trap();
  int64_t prev_end = 0;
  for (const auto& [b, e] : take.segments) {
    if (b < prev_end || e <= b || e > T) __builtin_trap();
    if (!o.mask_gaps)
      for (int64_t t = b; t < e; ++t)
        if (!take.valid[static_cast<size_t>(t)]) __builtin_trap();
    prev_end = e;
  }
  return 0;
}
