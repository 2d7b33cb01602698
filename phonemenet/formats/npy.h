#pragma once
/// NumPy `.npy` files (format versions 1.0, 2.0 and 3.0).
///
/// Reading accepts little and big endian data of dtypes float32, float64, int8, int16,
/// int32, int64, uint8 and bool, in C or Fortran order; the result is always a
/// C-contiguous tensor in native (little endian) byte order with the same shape.
/// Writing produces C order, little endian, version 1.0 (2.0 when the header needs
/// more than 65535 bytes), which numpy.load() reads.
#include <torch/types.h>

#include <string>

namespace phonemenet {

/// Decodes the bytes of an .npy file. `name` is used in error messages.
/// Returns a C-contiguous CPU tensor of the stored shape (0-d for shape ()) and the
/// matching torch dtype (float32, float64, int8, int16, int32, int64, uint8, bool).
/// Throws FormatError("name@offset: ...") quoting the offending header value on bad
/// magic, unknown version, malformed header dict, unsupported dtype or short data.
torch::Tensor parse_npy(const std::string& bytes, const std::string& name);

/// Reads and decodes an .npy file (FormatError naming the path when unreadable).
torch::Tensor read_npy(const std::string& path);

/// Encodes any CPU-convertible tensor of a supported dtype (see parse_npy) as .npy
/// bytes: C order, little endian, header padded with spaces to a multiple of 64 bytes.
std::string encode_npy(const torch::Tensor& t);

/// Writes encode_npy(t) to `path` (DataError when the file cannot be written).
void write_npy(const std::string& path, const torch::Tensor& t);

}  // namespace phonemenet
