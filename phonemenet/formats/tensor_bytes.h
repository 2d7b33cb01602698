#pragma once
// Byte-level helpers shared by the NPY and safetensors codecs (npy.cpp, safetensors.cpp); internal.
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "phonemenet/formats tensor codecs assume a little endian host"
#endif

namespace phonemenet {
namespace tensor_io_detail {

/// Little-endian unsigned integer of `n` bytes at `at` (bounds checked by the caller).
uint64_t load_le(const std::string& b, size_t at, int n);
/// Appends `v` as `n` little-endian bytes.
void store_le(std::string& out, uint64_t v, int n);
/// numel of `shape`, or -1 when it exceeds `limit` (so hostile shapes cannot overflow).
int64_t bounded_numel(const std::vector<int64_t>& shape, uint64_t limit);
/// Whether LibTorch can make an empty tensor (a 0 in `shape`) with `itemsize`-byte elements: the
/// dimensions, 0 counted as 1, times the item size fit in int64 (its strides and storage size).
/// (0, 2^62, 4) has no bytes but no strides either. True for shapes without a 0: their size is
/// bounded by the data bytes (bounded_numel).
bool empty_shape_fits(const std::vector<int64_t>& shape, int64_t itemsize);
/// A fresh tensor of `shape`/`dtype` copied from `data` (byte-swapped when `swap`); bool bytes
/// must be 0 or 1 (FormatError naming `name` and the byte offset otherwise).
torch::Tensor tensor_from_bytes(const char* data, const std::vector<int64_t>& shape, torch::ScalarType dtype,
                                bool swap, const std::string& name, int64_t offset);

struct DtypeCode {
  torch::ScalarType dtype;
  int itemsize;
};

}  // namespace tensor_io_detail
}  // namespace phonemenet
