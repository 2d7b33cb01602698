#pragma once
/// Live Link Face (LLF) CSV takes: reader and writer.
///
/// Layout of a real LLF export (63 columns): `Timecode, BlendShapeCount`, the 52 ARKit shapes in
/// PascalCase in arkit_llf_csv_order() (Apple order except JawRight/JawLeft and MouthRight/MouthLeft
/// swapped), then the 9 rotations of llf_rotation_names(). `BlendShapeCount` is 61 there.
/// The reader matches columns by name (any spelling arkit_index() accepts), so alphabetical 51-column
/// variants, files without tongueOut and files without rotation columns read too.
///
/// `Timecode` is `HH:MM:SS:FF.fff`: FF is a frame counter at `timecode_fps` and `.fff` a sub-frame
/// fraction. The true sample rate is inferred from the median timecode delta (a 30 Hz take on a
/// 60 fps timecode advances FF by 2 per row, so fps = 30).
#include <torch/types.h>

#include <string>
#include <vector>

namespace phonemenet {

struct LlfReadOptions {
  /// Frame rate of the FF field of the timecode (Live Link Face default: 60).
  double timecode_fps = 60;
  /// Swap JawLeft<->JawRight and MouthLeft<->MouthRight after reading (for takes recorded with
  /// the mirrored mapping some tools report).
  bool swap_jaw_mouth_lr = false;
};

/// One LLF take.
struct LlfTake {
  torch::Tensor weights;      ///< [T, 52] float32 in [0, 1], canonical order (arkit_names()), 0 where absent
  std::vector<bool> present;  ///< 52 flags in canonical order: true where the column was in the file
  torch::Tensor
      rotations;  ///< [T, 9] float32 in llf_rotation_names() order, or undefined when the file has none
  std::vector<double> times;  ///< T timestamps in seconds, from each row's timecode
  double fps = 0;             ///< sample rate from the median timecode delta (timecode_fps when T == 1)
  double timecode_fps = 60;   ///< the FF rate used to read the timecodes
};

/// Parses an LLF CSV held in `bytes`; `name` is used in error messages.
/// Throws FormatError (file:line, column name and offending cell) on: empty input or header only,
/// unknown/duplicate columns, a missing Timecode column, a row with the wrong number of cells,
/// a truncated last line, non-numeric/NaN/Inf cells, weights outside [0, 1] by more than 1e-3
/// (smaller excursions are clamped), a BlendShapeCount that disagrees with the shape+rotation
/// columns present, malformed timecodes, timecodes that do not increase, and deltas that differ
/// from the median delta by more than half a sample (dropped or duplicated frames).
LlfTake parse_llf_csv(const std::string& bytes, const std::string& name, const LlfReadOptions& = {});
/// Reads the file at `path` and calls parse_llf_csv().
LlfTake read_llf_csv(const std::string& path, const LlfReadOptions& = {});

/// Encodes a take in the standard 63-column layout: Timecode, BlendShapeCount (= 61), the 52 shapes in
/// arkit_llf_csv_order() PascalCase, then the 9 rotations (zeros when `rotations` is undefined).
/// weights [T, 52] float32 canonical order, finite; rotations [T, 9] float32 or undefined; row t is
/// stamped start_seconds + t / fps on a `timecode_fps` timecode. Values are written in the shortest
/// form that reads back as the same float32, so parse(encode(w)) reproduces w exactly.
std::string encode_llf_csv(const torch::Tensor& weights, double fps, const torch::Tensor& rotations = {},
                           double timecode_fps = 60, double start_seconds = 0);
/// Writes encode_llf_csv() to `path`.
void write_llf_csv(const std::string& path, const torch::Tensor& weights, double fps,
                   const torch::Tensor& rotations = {}, double timecode_fps = 60, double start_seconds = 0);

/// Formats seconds as an LLF timecode `HH:MM:SS:FF.fff` at `timecode_fps`.
std::string format_llf_timecode(double seconds, double timecode_fps = 60);

}  // namespace phonemenet
