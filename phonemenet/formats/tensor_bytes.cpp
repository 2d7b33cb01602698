// Byte-level helpers shared by the NPY and safetensors codecs.
#include "phonemenet/formats/tensor_bytes.h"

#include <algorithm>
#include <cstring>

#include "phonemenet/core/checked.h"
#include "phonemenet/core/errors.h"

namespace phonemenet {
namespace tensor_io_detail {

uint64_t load_le(const std::string& b, size_t at, int n) {
  uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[at + static_cast<size_t>(i)]);
  return v;
}

void store_le(std::string& out, uint64_t v, int n) {
  for (int i = 0; i < n; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}

int64_t bounded_numel(const std::vector<int64_t>& shape, uint64_t limit) {
  uint64_t n = 1;
  for (int64_t d : shape) {
    if (d == 0) return 0;
  }
  for (int64_t d : shape) {
    const auto ud = static_cast<uint64_t>(d);
    if (n > limit / ud) return -1;
    n *= ud;
  }
  return static_cast<int64_t>(n);
}

bool empty_shape_fits(const std::vector<int64_t>& shape, int64_t itemsize) {
  if (std::find(shape.begin(), shape.end(), 0) == shape.end()) return true;
  int64_t n = itemsize;
  for (int64_t d : shape)
    if (!checked_mul(n, std::max<int64_t>(d, 1), &n)) return false;
  return true;
}

// Copies `count` elements of `itemsize` bytes into a fresh tensor, swapping bytes if asked;
// bool bytes must be 0 or 1 (torch bool tensors must not hold other values).
torch::Tensor tensor_from_bytes(const char* data, const std::vector<int64_t>& shape, torch::ScalarType dtype,
                                bool swap, const std::string& name, int64_t offset) {
  torch::Tensor t = torch::empty(shape, torch::TensorOptions().dtype(dtype));
  const auto itemsize = static_cast<size_t>(t.element_size());
  const auto count = static_cast<size_t>(t.numel());
  auto* dst = static_cast<char*>(t.data_ptr());
  if (count == 0) return t;
  std::memcpy(dst, data, count * itemsize);
  if (swap && itemsize > 1) {
    for (size_t i = 0; i < count; ++i) std::reverse(dst + i * itemsize, dst + (i + 1) * itemsize);
  }
  if (dtype == torch::kBool) {
    for (size_t i = 0; i < count; ++i) {
      const auto v = static_cast<unsigned char>(dst[i]);
      if (v > 1) {
        throw FormatError::at_offset(name, offset + static_cast<int64_t>(i),
                                     "bool element " + std::to_string(i) + " has byte value " +
                                         std::to_string(v) + ", expected 0 or 1");
      }
    }
  }
  return t;
}

}  // namespace tensor_io_detail
}  // namespace phonemenet
