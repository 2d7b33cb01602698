#pragma once
/// Hugging Face `.safetensors` files: 8-byte little endian header length, a JSON header
/// object {name: {"dtype", "shape", "data_offsets": [begin, end]}, "__metadata__": {...}},
/// then the raw little endian tensor bytes (offsets relative to the end of the header).
///
/// Dtypes: F32, F64, F16, BF16, I64, I32, I16, I8, U8, BOOL.
#include <torch/types.h>

#include <map>
#include <string>
#include <utility>
#include <vector>

namespace phonemenet {

/// A decoded safetensors file.
struct SafetensorsFile {
  /// Tensors in the order of the JSON header (C-contiguous CPU tensors).
  std::vector<std::pair<std::string, torch::Tensor>> tensors;
  /// The "__metadata__" string -> string map (empty when absent).
  std::map<std::string, std::string> metadata;
  /// The tensor called `name`, or nullptr.
  const torch::Tensor* find(const std::string& name) const;
};

/// Decodes safetensors bytes. `name` is used in error messages.
/// Validates: header length within the buffer, header is a JSON object, no duplicate
/// names, known dtypes, non-negative integer shapes, data_offsets inside the data
/// section with end - begin == numel * itemsize, and no two tensors' spans overlap.
/// Every violation throws FormatError("name@offset: ...") naming the tensor and value.
SafetensorsFile parse_safetensors(const std::string& bytes, const std::string& name);

/// Reads and decodes a .safetensors file.
SafetensorsFile read_safetensors(const std::string& path);

/// Encodes tensors in the given order (nothing is sorted), packed back to back, with
/// the JSON header padded with spaces to a multiple of 8 bytes. Metadata is written as
/// "__metadata__" when non-empty. Throws std::invalid_argument on duplicate or empty names
/// or an unsupported dtype.
std::string encode_safetensors(const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                               const std::map<std::string, std::string>& metadata = {});

/// Writes encode_safetensors(...) to `path`.
void write_safetensors(const std::string& path,
                       const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                       const std::map<std::string, std::string>& metadata = {});

}  // namespace phonemenet
