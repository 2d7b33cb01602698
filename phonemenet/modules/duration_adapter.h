#pragma once
/// Duration adapter (paper §3.3): phoneme embeddings [S, C] + durations [S] in video frames
/// (Σ d_s = T) → per-frame features [T, C].
///
/// Window s covers frames [c_s, c_s + d_s) with c_s = Σ_{j<s} d_j. A phone with d_s = 0 has no
/// window and is NOT a keyframe: every mode behaves exactly as if that phone were deleted from the
/// sequence (its embedding gets no weight and no gradient). "Next"/"previous" below therefore mean
/// the next/previous phone with d > 0. Every output frame is a convex combination of at most two
/// embeddings, so gradients flow to the embeddings (not to the durations).
///
/// - kInterpolate (paper): keyframe h_s at the START of its window. Frame c_s + o (0 ≤ o < d_s) is
///   (1 − α)·h_s + α·h_next with α = o / d_s. The last non-empty window holds its own h (α = 0).
/// - kInterpolateCenter: keyframe h_s at the window centre p_s = c_s + (d_s − 1)/2 (frame index;
///   frame t sits at time t + ½). Frames between two consecutive keyframes p_a ≤ t < p_b are
///   (1 − α)·h_a + α·h_b, α = (t − p_a)/(p_b − p_a); frames before the first centre hold the first
///   embedding, frames at or after the last centre hold the last one.
/// - kRepeat (FastSpeech 2 length regulator): frame t of window s is h_s.
///
/// Example, d = [2, 0, 3], h = [a, b, c], kInterpolate: frames a, ½a+½c, c, c, c (b is skipped; the
/// last window holds c). kInterpolateCenter: centres 0.5 and 3 → a, 0.8a + 0.2c, 0.4a + 0.6c, c, c.
/// kRepeat: a, a, c, c, c.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

namespace phonemenet {

enum class AdapterMode { kInterpolate, kInterpolateCenter, kRepeat };

/// "interpolate" / "interpolate_center" / "repeat".
std::string adapter_mode_name(AdapterMode mode);
/// Inverse of adapter_mode_name; throws c10::Error listing the three names for anything else.
AdapterMode parse_adapter_mode(const std::string& name);

struct DurationAdapterOptions {
  /// How frames between keyframes are filled (kInterpolate, the paper's choice).
  TORCH_ARG(AdapterMode, mode) = AdapterMode::kInterpolate;
};

/// Batched output.
struct AdaptedFrames {
  torch::Tensor frames;   ///< [B, T_max, C], zeros after each item's T_b
  torch::Tensor mask;     ///< [B, T_max] bool, true at real frames (t < T_b)
  torch::Tensor frame_lengths;  ///< [B] int64 T_b = Σ_s durations[b, s]
};

/// The sparse form of the adapter: frame t = (1 − alpha[t])·h[first[t]] + alpha[t]·h[second[t]].
struct AdapterPlan {
  std::vector<int64_t> first, second;  ///< phone indices, T entries each
  std::vector<double> alpha;           ///< in [0, 1), T entries
};

/// Plans one sequence. Throws c10::Error (TORCH_CHECK) naming the index and value for a negative
/// duration.
AdapterPlan plan_adapter(const std::vector<int64_t>& durations, AdapterMode mode);

/// Parameter-free module applying the plan. No parameters: it only moves the embeddings in time.
class DurationAdapterImpl : public torch::nn::Cloneable<DurationAdapterImpl> {
 public:
  explicit DurationAdapterImpl(DurationAdapterOptions options = DurationAdapterOptions());
  void reset() override {}

  /// Batched (the main call, as for TextEncoder): phones [B, S, C], phone_lengths [B] phone counts
  /// in 0..S, durations [B, S] integral with zeros at s ≥ phone_lengths[b]; total_frames [B]
  /// (undefined tensor skips the check) → AdaptedFrames.
  AdaptedFrames forward(const torch::Tensor& phones, const torch::Tensor& phone_lengths,
                        const torch::Tensor& durations, const torch::Tensor& total_frames);
  /// One sequence: phones [S, C] float, durations [S] integral (any device) → [Σ d, C] on phones' device.
  torch::Tensor forward_single(const torch::Tensor& phones, const torch::Tensor& durations);
  /// Same, and checks Σ d == total_frames (error quoting both).
  torch::Tensor forward_single_checked(const torch::Tensor& phones, const torch::Tensor& durations,
                                       int64_t total_frames);

  void pretty_print(std::ostream& stream) const override;
  DurationAdapterOptions options;
};
TORCH_MODULE(DurationAdapter);

}  // namespace phonemenet
