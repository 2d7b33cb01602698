// libFuzzer target: parse_mesh (format chosen by the first byte: obj, off, ply) must either
// return a mesh whose face indices are in range or throw phonemenet::Error.
#include <cstddef>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/mesh.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  static const char* const kExt[] = {"obj", "off", "ply"};
  const std::string ext = kExt[data[0] % 3];
  const std::string bytes(reinterpret_cast<const char*>(data) + 1, size - 1);
  try {
    const phonemenet::Mesh m = phonemenet::parse_mesh(bytes, ext, "fuzz." + ext, (data[0] & 4) != 0);
    if (m.vertices.size(0) < 1 || m.vertices.size(1) != 3) __builtin_trap();
    if (m.faces.numel() > 0 &&
        (m.faces.min().item<int64_t>() < -1 || m.faces.max().item<int64_t>() >= m.vertices.size(0))) {
      __builtin_trap();
    }
  } catch (const phonemenet::Error&) {
  }
  return 0;
}
