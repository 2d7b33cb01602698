#pragma once
/// Reading glTF 2.0 binaries (.glb): the two chunks, and the checked facts of one morph-target
/// animation (what `phonemenet view` checks before it serves a file). No LibTorch here: the fuzzer
/// (tests/fuzz/fuzz_glb.cpp) builds this file on its own.
///
/// Every size read from the file (chunk lengths, byteOffset + byteLength, count × element size) goes
/// through core/checked.h, and every JSON field is read with a type check: a hostile file gets one
/// DataError naming the file and the JSON path, e.g.
///   a.glb: accessors[3].count: expected a non-negative integer, got "x"
#include <cstdint>
#include <string>

namespace phonemenet {

/// The two chunks of a .glb file.
struct GlbChunks {
  std::string json;  ///< the JSON chunk (trailing space padding removed)
  std::string bin;   ///< the BIN chunk ("" when absent)
};
/// Splits a .glb into its chunks, checking the header (magic "glTF", version 2, total length) and
/// the chunk types. FormatError naming `name` and the byte offset otherwise.
GlbChunks parse_glb(const std::string& bytes, const std::string& name);

/// The most elements (count × components) one accessor may hold. glTF lets an accessor without a
/// bufferView stand for zeros, so its count is the only bound on what a reader allocates for it.
constexpr int64_t kGlbMaxAccessorElements = int64_t{1} << 31;
/// The most key times the animations of one file may hold together (each is read and checked):
/// 10 million, 92 hours at 30 fps.
constexpr int64_t kGlbMaxKeyframes = 10000000;

/// Facts of a .glb animation: frames and rate (from the key times read from the BIN chunk) and the
/// morph target count.
struct GlbAnimationInfo {
  int64_t frames = 0, targets = 0;
  double fps = 0;  ///< 0 when the animation has a single frame
};

/// Checks the bytes of a .glb (named `name` in messages) written by `export`, or any glTF 2.0 binary
/// with one morph-target mesh and one weights animation, and returns its facts. DataError naming
/// `name` (and the JSON path) for: a bad header or chunk (not a complete .glb), JSON that is not valid
/// or has a field of the wrong type, an index to nothing, a bufferView past the BIN chunk or in
/// another buffer (external or data: URIs are not read), an accessor (or its sparse part) past its
/// bufferView or with more than kGlbMaxAccessorElements elements, a bufferView whose data are
/// compressed in EXT_meshopt_compression (its fallback holds no bytes), a required mesh compression
/// (EXT_meshopt_compression, KHR_draco_mesh_compression) or another required extension the viewer
/// does not read (KHR_mesh_quantization and the like are read), no morph targets, no weights
/// animation, key times that are not SCALAR float in a bufferView, not finite, negative or not
/// increasing (the message names the first bad index), more than kGlbMaxKeyframes of them, a `min` or
/// `max` that is not the data's (to float rounding), a weights channel on a node without morph targets,
/// or a weights output whose count is not key times × morph targets (× 3 for CUBICSPLINE).
GlbAnimationInfo inspect_glb_bytes(const std::string& bytes, const std::string& name);

}  // namespace phonemenet
