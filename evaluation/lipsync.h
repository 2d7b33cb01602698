#pragma once
/// Lip-sync metrics: what a viewer sees of the mouth, beside the vertex distances of metrics.h.
/// Tensors in, numbers out; the evaluator feeds them one utterance at a time.
///
/// Curves (per frame, on absolute positions p = template + deltas, in the rig's length unit):
///   gap g_t    up · (mean of the upper inner-lip vertices − mean of the lower inner-lip vertices)
///              along the rig's vertical axis. Lips touching ≈ the neutral gap (0 on a rig whose
///              inner contours meet); pressed or passing lips can go below it (negative: the lower
///              lip above the upper one).
///   width w_t  ‖mean of the left mouth-corner vertices − mean of the right ones‖₂.
/// Per sequence, with the GT and predicted curves truncated to the shorter, NaN in the GT curve
/// marking an unmeasured frame (left out):
///   bilabials  every P / B / M span of the alignment, widened by `pad` frames each side and clipped
///              to the sequence: the minimum gap over its frames (GT and prediction).
///   Pearson r  of the two gap curves over the frames where both are defined (NaN when either
///              curve is constant there, e.g. the neutral face).
///   lag        the l in [−L, L] (L = min(max_lag, T / 3)) that maximises the Pearson correlation of
///              g_gt[t] with ĝ[t + l] over their overlap; positive = the prediction is LATE;
///              ties go to the smaller |l|. In ms: l · 1000 / fps.
///   rounding   over the frames of UW / OW / W spans: Σ ŵ and Σ w, and the narrowings from the
///              neutral width w₀: Σ (w₀ − ŵ), Σ (w₀ − w).
/// Over the test set (reduce_lipsync):
///   τ          closure threshold, set per rig from the ground truth: τ = c + f · (m − c), c the
///              median of the GT's minimum gaps over the bilabial spans (its closed lips), m the median
///              GT gap over all open-vowel frames (AA AE AH AO AW AY), f = closure_fraction (0.25).
///   Closure    share of bilabials whose minimum predicted gap is ≤ τ (GT scores ~100 %).
///   GapErr     mean over bilabials of |min ĝ − min g| (rig units).
///   r          mean over sequences of Pearson r (sequences where it is defined; `correlated` counts).
///   Lag        median, 25th and 75th percentile over sequences, and the mean |lag|, in ms.
///   Width      Σ ŵ / Σ w over all rounding frames (1 = GT; above 1 = wider, i.e. under-rounded).
///   Narrowing  Σ (w₀ − ŵ) / Σ (w₀ − w): the share of the GT's rounding the method reproduces
///              (0 for the neutral face, NaN when the GT does not narrow).
///   Pass-through  share of all frames whose predicted gap is below π = (the lowest GT gap of the
///              test set) − (τ − c): lips pressed through each other further than the ground truth
///              ever goes, by more than the closure tolerance (0 for GT by construction).
#include <torch/types.h>

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "evaluation/statistics.h"  // percentile

namespace phonemenet {

/// The mouth's vertex sets (indices into the V vertices of the delta rows) and the rig's vertical axis.
struct LipSyncRegions {
  std::vector<int64_t> upper;         ///< inner contour of the upper lip, around the mouth's centre
  std::vector<int64_t> lower;         ///< inner contour of the lower lip
  std::vector<int64_t> corner_left;   ///< mouth corner on one side
  std::vector<int64_t> corner_right;  ///< and on the other
  int axis = 1;                       ///< vertical axis (0 x, 1 y, 2 z)
  double up = 1;                      ///< +1 when the axis points to the top of the head, −1 otherwise
  std::string source;                 ///< how the sets were found (for the report)
  bool complete() const {
    return !upper.empty() && !lower.empty() && !corner_left.empty() && !corner_right.empty();
  }
};

/// Gap per frame (file comment), deltas [T, V*3], tpl [V, 3]. c10::Error for bad shapes or indices.
std::vector<double> lip_gap_curve(const torch::Tensor& deltas, const torch::Tensor& tpl,
                                  const LipSyncRegions& regions);
/// Mouth width per frame (file comment), same inputs.
std::vector<double> mouth_width_curve(const torch::Tensor& deltas, const torch::Tensor& tpl,
                                      const LipSyncRegions& regions);

/// Phone classes (stress stripped first: "UW1" is UW).
bool is_bilabial(const std::string& phone);    ///< P B M
bool is_rounded(const std::string& phone);     ///< UW OW W
bool is_open_vowel(const std::string& phone);  ///< AA AE AH AO AW AY

/// One phone's frames [begin, end).
struct FrameSpan {
  std::string phone;
  int64_t begin = 0, end = 0;
};
/// The spans of the phones for which keep(phone) holds; phones are consecutive, durations in frames.
std::vector<FrameSpan> phone_spans(const std::vector<std::string>& phones,
                                   const std::vector<int64_t>& durations, bool (*keep)(const std::string&));

struct LipSyncOptions {
  int64_t pad = 1;                 ///< frames added on each side of a bilabial span
  int64_t max_lag = 10;            ///< lag search range, ± frames
  double fps = 30;                 ///< for the lag in ms
  double closure_fraction = 0.25;  ///< f of τ (file comment)
};

/// What one sequence contributes.
struct SequenceLipSync {
  std::string id;
  std::vector<std::string> bilabial_phones;  ///< per bilabial span with a measured frame
  std::vector<int64_t> bilabial_frames;      ///< its first frame (unpadded)
  std::vector<double> min_gap, min_gap_gt;   ///< minimum predicted / GT gap over the padded span
  std::vector<double> open_gap_gt;           ///< GT gap on each measured open-vowel frame (for τ)
  double neutral_gap = 0;                    ///< gap of the template
  double correlation = std::numeric_limits<double>::quiet_NaN();
  double lag_ms = std::numeric_limits<double>::quiet_NaN();
  int64_t rounding_frames = 0;
  double width_sum = 0, width_gt_sum = 0, narrowing_sum = 0, narrowing_gt_sum = 0;
  double gap_floor_gt = std::numeric_limits<double>::infinity();  ///< lowest measured GT gap
  std::vector<double> gap;  ///< the predicted gap on the measured frames (for pass-through)
};

/// Pearson correlation over the indices where both are finite (NaN when fewer than 3 such
/// frames or either side is constant there). Truncates to the shorter.
double pearson(const std::vector<double>& a, const std::vector<double>& b);
/// The lag l (frames) of the file comment: b[t + l] best matches a[t]. NaN when no lag has a
/// defined correlation.
double best_lag(const std::vector<double>& a, const std::vector<double>& b, int64_t max_lag);

/// One sequence (file comment). gap_gt/width_gt may hold NaN on unmeasured frames; all curves are
/// truncated to the shortest. Spans are in GT frames.
SequenceLipSync sequence_lipsync(const std::string& id, const std::vector<double>& gap_gt,
                                 const std::vector<double>& gap, const std::vector<double>& width_gt,
                                 const std::vector<double>& width, double neutral_gap, double neutral_width,
                                 const std::vector<FrameSpan>& bilabials,
                                 const std::vector<FrameSpan>& rounded,
                                 const std::vector<FrameSpan>& open_vowels, const LipSyncOptions& options);

/// τ from the GT's bilabial minima and open-vowel gaps of every sequence (file comment); NaN when
/// either is missing.
double closure_threshold(const std::vector<SequenceLipSync>& gt_sequences, double fraction);

/// π of the pass-through rate (file comment) from the GT's sequences and τ; NaN when τ is.
double pass_through_floor(const std::vector<SequenceLipSync>& gt_sequences, double tau);

/// Test-set values of one method (file comment); NaN where nothing was measured.
struct LipSyncMetrics {
  int64_t sequences = 0, bilabials = 0, correlated = 0, lagged = 0, rounding_frames = 0, frames = 0;
  double tau = std::numeric_limits<double>::quiet_NaN();
  double closure_rate = std::numeric_limits<double>::quiet_NaN();
  double gap_mae = std::numeric_limits<double>::quiet_NaN();
  double correlation = std::numeric_limits<double>::quiet_NaN();
  double lag_median_ms = std::numeric_limits<double>::quiet_NaN();
  double lag_p25_ms = std::numeric_limits<double>::quiet_NaN();
  double lag_p75_ms = std::numeric_limits<double>::quiet_NaN();
  double lag_mean_abs_ms = std::numeric_limits<double>::quiet_NaN();
  double width_ratio = std::numeric_limits<double>::quiet_NaN();
  double narrowing = std::numeric_limits<double>::quiet_NaN();
  double pass_floor = std::numeric_limits<double>::quiet_NaN();
  double pass_through = std::numeric_limits<double>::quiet_NaN();
};
/// `pass_floor` π (pass_through_floor); NaN leaves the pass-through rate NaN.
LipSyncMetrics reduce_lipsync(const std::vector<SequenceLipSync>& sequences, double tau,
                              double pass_floor = std::numeric_limits<double>::quiet_NaN());

}  // namespace phonemenet
