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
/// fraction. The true sample rate is inferred from the timecode (a 30 Hz take on a 60 fps timecode
/// advances FF by 2 per row, so fps = 30): the mean of the regular row deltas (those within half a
/// median delta of the median), snapped to a known rate (timecode_fps·k or /k, the NTSC rates,
/// 24/25/30/50/60/120...) only when within 0.05% of it. A take whose timecode advances steadily at
/// 59.90 Hz keeps 59.90 (and is resampled to the corpus rate downstream) rather than being read as
/// 60 Hz with "duplicate" rows dropped.
///
/// Repair policy (default; `strict` turns every repair back into the error it replaces). Real takes
/// always contain some of these, so the reader repairs them, counts every repair in LlfRepairs and
/// never changes a value or a frame without counting it:
///   - Blendshape weights outside [0, 1] by at most `weight_tolerance` (ARKit emits 1.003..1.08 on
///     the eye-look shapes) are clamped and counted per channel; further out is an error naming the
///     row and the column. Rotation columns are signed and must lie within +-pi (radians).
///   - Tracking-loss rows (a timecode, BlendShapeCount 0, no values: 2 cells as Live Link Face
///     writes them, or a full row whose value cells are all empty or 0) are removed and counted; the
///     frames they stood for become a gap.
///   - Rows are placed on the true time axis: frame k = round((timecode - first) / (timecode_fps / fps)).
///     Dropped frames (a delta of 2, 3 ... samples) and tracking-loss runs are gaps on that axis.
///     Gaps of at most `max_gap_frames` samples (at the take's rate) are filled by interpolation:
///     cubic (Catmull-Rom) where every filled weight stays in [0, 1], linear otherwise; a gap at the
///     start or end of the take (leading/trailing tracking loss) holds the nearest tracked row.
///     Longer gaps are kept as invalid frames (filled linearly so every value is finite; `valid` is
///     false there) and split the take into `segments`; with `mask_gaps` they are reported as masked
///     instead (the caller keeps one segment and skips the invalid frames).
///   - A row whose timecode repeats the previous row's (or lands on the same sample) is dropped and
///     counted; a timecode that goes backwards is an error (a wrap at midnight, 23:59:59 -> 00:00:00,
///     is not backwards).
#include <nlohmann/json_fwd.hpp>
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace phonemenet {

struct LlfReadOptions {
  /// Frame rate of the FF field of the timecode (Live Link Face default: 60).
  double timecode_fps = 60;
  /// Swap JawLeft<->JawRight and MouthLeft<->MouthRight after reading (for takes recorded with
  /// the mirrored mapping some tools report).
  bool swap_jaw_mouth_lr = false;
  /// Refuse instead of repairing: weights beyond 1e-3 of [0, 1], tracking-loss rows, repeated
  /// timecodes and deltas that differ from the median by more than half a sample are errors.
  bool strict = false;
  /// Weights may leave [0, 1] by this much and are clamped (counted); more is an error.
  double weight_tolerance = 0.1;
  /// Gaps of at most this many samples are interpolated; longer ones split the take (or are masked).
  int max_gap_frames = 5;
  /// Report long gaps as masked frames (one segment) instead of splitting the take at them.
  bool mask_gaps = false;
};

/// One gap on the repaired time axis: samples with no tracked row.
struct LlfGap {
  int64_t frame = 0;               ///< first missing sample (index into the take's rows)
  int64_t frames = 0;              ///< number of missing samples
  int64_t line = 0;                ///< file line of the first tracked row after the gap (0: trailing)
  int64_t tracking_loss_rows = 0;  ///< rows of the gap present in the file with BlendShapeCount 0
  /// "cubic" | "linear" | "held" (filled, at most max_gap_frames), "split" or "masked" (longer).
  std::string action;
};

/// Every repair the reader made (all zero/empty for a clean take).
struct LlfRepairs {
  std::vector<int64_t> clamped = std::vector<int64_t>(52, 0);  ///< per canonical shape: values clamped
  int64_t tracking_loss_rows = 0;                              ///< rows removed for tracking loss
  int64_t duplicate_rows = 0;                                  ///< rows removed for a repeated timecode
  int64_t dropped_frames = 0;  ///< missing samples without any row (timecode jumps)
  int64_t filled_frames = 0;   ///< samples filled by interpolation (gaps <= max_gap_frames)
  int64_t invalid_frames = 0;  ///< samples of longer gaps (split or masked)
  std::vector<LlfGap> gaps;    ///< in time order

  int64_t clamped_total() const;
  int64_t rows_removed() const { return tracking_loss_rows + duplicate_rows; }
  /// True when nothing was repaired.
  bool empty() const;
};

/// JSON of a repair report: {clamped: {shape: count}, clamped_total, tracking_loss_rows,
/// duplicate_rows, rows_removed, dropped_frames, filled_frames, invalid_frames,
/// gaps: [{frame, frames, seconds, line, tracking_loss_rows, action}]}; `fps` converts frames to seconds.
nlohmann::json llf_repairs_json(const LlfRepairs& repairs, double fps);

/// One LLF take, on the repaired (uniform) time axis.
struct LlfTake {
  torch::Tensor weights;      ///< [T, 52] float32 in [0, 1], canonical order (arkit_names()), 0 where absent
  std::vector<bool> present;  ///< 52 flags in canonical order: true where the column was in the file
  torch::Tensor
      rotations;  ///< [T, 9] float32 in llf_rotation_names() order, or undefined when the file has none
  std::vector<double> times;  ///< T timestamps in seconds: each row's timecode; filled samples on the axis
  double fps = 0;  ///< sample rate from the timecode (see the file comment; timecode_fps when T == 1)
  double timecode_fps = 60;  ///< the FF rate used to read the timecodes
  std::vector<bool> valid;   ///< T flags: false on the samples of gaps longer than max_gap_frames
  /// [begin, end) sample ranges of valid data between long gaps (one range for the whole take when
  /// there is none, or when mask_gaps is set).
  std::vector<std::pair<int64_t, int64_t>> segments;
  LlfRepairs repairs;
};

/// Parses an LLF CSV held in `bytes`; `name` is used in error messages, and repairs as documented
/// above (none with options.strict).
/// Throws FormatError (file:line, column name and offending cell) on: empty input or header only,
/// unknown/duplicate columns, a missing Timecode column, a row with the wrong number of cells (other
/// than a tracking-loss row), a truncated last line, non-numeric/NaN/Inf cells, weights outside [0, 1]
/// by more than the tolerance, rotations beyond +-pi, a BlendShapeCount that disagrees with the
/// shape+rotation columns present, malformed timecodes, timecodes that go backwards, a take with no
/// tracked row; with strict also on tracking-loss rows, repeated timecodes and deltas that differ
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
