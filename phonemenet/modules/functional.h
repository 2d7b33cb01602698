#pragma once
/// Parameter-free tensor functions shared by the module families: positional tables, masks,
/// per-sequence padding and normalisation. Everything takes and returns tensors; nothing here
/// reads files or keeps state.
#include <torch/types.h>

#include <cstdint>
#include <vector>

namespace phonemenet {

/// Dropout. On the CPU with a counter-based random stream: one 64-bit seed is drawn from torch's
/// default CPU generator per call, and element i (row-major over x's shape) is kept iff the top 24
/// bits of SplitMix64(seed + (i + 1)·φ) are below (1 − p)·2^24, then scaled by 1/(1 − p) — torch's
/// dropout in distribution and in what it multiplies by, but vectorisable and parallel (LibTorch
/// 1.13's CPU bernoulli_ draws one number per element, serially, under a lock: 4 % of a paper-size
/// training step). Runs stay a pure function of torch::manual_seed, and a resume that restores that
/// generator stays bit-identical. p ≤ 0 or !training: x itself. Other devices: torch's dropout.
torch::Tensor dropout(const torch::Tensor& x, double p, bool training);

/// torch::nn::functional::linear(x, weight, bias) (x [.., K], weight [N, K], bias [N] or undefined),
/// through GEMV (addmv) when x holds a single row. OpenBLAS 0.3.21 runs a one-row GEMM by first
/// packing the whole weight, which makes it 4-5x slower than GEMV (a [1, 1024] x [1024, 3072]
/// product: 590 us against 117 us on 2 threads here): the per-frame steps of sequential decoding
/// call this.
torch::Tensor dense(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias);

/// The diagonal [B, H, T] of the noise dropout(ones({B, H, T, T}), p, true) multiplies by (same seed
/// draw, same elements), without computing the other T² − T. For attention whose weights are
/// one-hot on the diagonal (TransformerDecoderLayer::forward_aligned). CPU only.
torch::Tensor dropout_noise_diagonal(int64_t batch, int64_t heads, int64_t frames, double p);

/// Sinusoidal positional table [length, channels] float32 (sin on even, cos on odd channels,
/// frequency exp(-ln(10000)·2i/channels), no √d scaling), on `device`.
torch::Tensor sinusoidal_positions(int64_t length, int64_t channels, torch::Device device = torch::kCPU);

/// FaceFormer's periodic positional encoding table [length, channels] float32: row t is
/// sinusoidal_positions(period, channels) row (t mod period). Any length (built on demand).
torch::Tensor periodic_positions(int64_t length, int64_t channels, int64_t period,
                                 torch::Device device = torch::kCPU);

/// "Same"-padded time axis for a convolution of kernel `2·pad + 1`: x [B, T, C] → [B, T + 2·pad, C]
/// where row b reflects around its own valid range [0, lengths[b]) (torch "reflect", continued
/// periodically when pad ≥ lengths[b]). Positions ≥ lengths[b] are filled from valid positions too.
/// `lengths` [B] int64 in 1..T (any device).
torch::Tensor reflect_pad_time(const torch::Tensor& x, const torch::Tensor& lengths, int64_t pad);

/// reflect_pad_time channels first: xt [B, C, T] → [B, C, T + 2·pad].
torch::Tensor reflect_pad_channels_first(const torch::Tensor& xt, const torch::Tensor& lengths, int64_t pad);

/// lengths [B] (any device, integral) → host vector, each checked to lie in 1..max_length
/// (c10::Error naming the index and value otherwise).
std::vector<int64_t> host_lengths(const torch::Tensor& lengths, int64_t batch, int64_t max_length);

/// Replicate padding per sequence, channels first: x [B, C, T] → [B, C, T + 2·pad]; padded
/// position j of row b copies frame clamp(j − pad, 0, lengths[b] − 1) (torch "replicate" when
/// lengths[b] = T). An undefined `lengths` means every row is full length.
torch::Tensor replicate_pad_channels_first(const torch::Tensor& x, const torch::Tensor& lengths, int64_t pad);

/// ALiBi head slopes (geometric 2^(−8(h+1)/n) for a power of two n; ALiBi's interleave rule
/// otherwise). 4 heads → {1/4, 1/16, 1/64, 1/256}.
std::vector<double> alibi_slopes(int64_t heads);

/// FaceFormer's biased causal self-attention mask [heads, length, length] float32, additive:
/// B[h, i, j] = −slope_h · floor((i − j) / period) for j ≤ i, −inf for j > i. Built for any length.
torch::Tensor biased_causal_mask(int64_t heads, int64_t length, int64_t period,
                                 torch::Device device = torch::kCPU);

/// FaceFormer's alignment (memory) mask [frames, memory] bool, TRUE = blocked. With
/// memory = k·frames, frame i may attend memory positions k·i .. k·i + k − 1 (k = 1: the diagonal).
/// `band` b >= 0 widens that to the memory of frames i − b .. i + b (look-ahead and look-behind of b
/// frames; b = 0 is FaceFormer's mask). For frames = 3, memory = 3, band = 1 (x = blocked):
///
///          memory j
///          0 1 2
///   i = 0  . . x
///   i = 1  . . .
///   i = 2  x . .
///
/// Throws unless memory is a positive multiple of frames and band >= 0.
torch::Tensor alignment_mask(int64_t frames, int64_t memory, torch::Device device = torch::kCPU,
                             int64_t band = 0);

/// Row t of both masks for one autoregressive step over `frames` memory frames (one per frame):
/// self_bias [heads, 1, t + 1] = −slopes_h · floor((t − j) / period) over keys j = 0..t (slopes [heads]
/// float32, alibi_slopes on the device), blocked [1, frames] bool = every memory frame farther than
/// `band` frames from t (band 0: every memory frame but t), row t of alignment_mask.
struct StepMasks {
  torch::Tensor self_bias, blocked;
};
StepMasks step_masks(const torch::Tensor& slopes, int64_t t, int64_t frames, int64_t period,
                     int64_t band = 0);

/// lengths [B] integral → [B, max_length] bool, true where t < lengths[b] (on lengths' device).
torch::Tensor lengths_to_mask(const torch::Tensor& lengths, int64_t max_length);

/// GELU, tanh form 0.5·x·(1 + tanh(√(2/π)(x + 0.044715x³))).
torch::Tensor gelu_tanh(const torch::Tensor& x);

/// InstanceNorm1d without affine or running stats over x [B, C, T]: each (b, c) row is normalised
/// by its mean and biased variance over the valid frames (mask [B, T] bool, true = valid;
/// undefined = all valid), eps inside the sqrt. Invalid frames are returned as 0.
torch::Tensor masked_instance_norm(const torch::Tensor& x, const torch::Tensor& mask, double eps = 1e-5);

/// Mean over the valid frames: x [B, T, C], mask [B, T] bool (undefined = all) → [B, C].
torch::Tensor masked_mean_time(const torch::Tensor& x, const torch::Tensor& mask);

/// Debug builds (NDEBUG undefined) only: throws c10::Error naming `what` and the first non-finite
/// position when x holds NaN or Inf. A no-op in release builds.
void debug_check_finite(const torch::Tensor& x, const char* what);

/// The input checks every speech-driven model makes (`who` names it in the message, TORCH_CHECK):
/// `frames` within 1..max_frames, and subject ids [B] within 0..subjects − 1.
void check_motion_frames(const char* who, int64_t frames, int64_t max_frames);
void check_subject_ids(const char* who, const torch::Tensor& subject, int64_t subjects);

}  // namespace phonemenet
