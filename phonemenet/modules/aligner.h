#pragma once
/// Phoneme–motion aligner (paper §3.4; FaceFormer/CodeTalker stage-2 decoder, reference §2–3):
///
///   prev_motion [B, T, M] (right-shifted deltas: frame t holds deltas[t − 1], frame 0 zeros)
///     ─► vertice_map Linear(M → d) ─► + PPE(period), dropout ─► tgt
///   memory [B, T, C_m] (duration-adapted, modulated phoneme features, one per frame)
///     ─► memory_map Linear(C_m → d)
///   tgt ─► `layers` × TransformerDecoderLayer (post-LN, ReLU; self-attention with the biased
///     causal mask, cross-attention with the diagonal alignment mask, or with `band` b > 0 the banded
///     one: frame t attends memory frames t − b .. t + b) ─► feat_map Linear(d → out,
///     bias-free, zero-initialised) ─► [B, T, out]
///
/// `out` is face_quan_num × code_dim (motion codes, reshaped by the caller to [B, T·F, d]) or V·3
/// for the direct-regression baseline. Masks are built on demand for any T ≤ max_frames.
/// `step` runs one frame with a KV cache (self-attention keys/values so far, the projected memory
/// and its keys/values) and equals the teacher-forced forward for the same inputs.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <ostream>
#include <vector>

#include "phonemenet/modules/transformer.h"

namespace phonemenet {

struct AlignerOptions {
  AlignerOptions(int64_t motion_dim = 0, int64_t memory_dim = 384, int64_t output_dim = 384)
      : motion_dim_(motion_dim), memory_dim_(memory_dim), output_dim_(output_dim) {}
  /// Width M of one frame of the autoregressive input (V·3 deltas).
  TORCH_ARG(int64_t, motion_dim);
  /// Width C_m of the memory (phoneme features: 384).
  TORCH_ARG(int64_t, memory_dim);
  /// Width of the output head per frame (F·code_dim, or V·3 without the VQ prior).
  TORCH_ARG(int64_t, output_dim);
  /// Model width d (1024).
  TORCH_ARG(int64_t, d_model) = 1024;
  /// Decoder layers (6).
  TORCH_ARG(int64_t, layers) = 6;
  /// Attention heads (4); the biased mask has one slope per head.
  TORCH_ARG(int64_t, heads) = 4;
  /// Feed-forward width (2048).
  TORCH_ARG(int64_t, ffn) = 2048;
  /// Dropout in PPE and the decoder layers (0.1).
  TORCH_ARG(double, dropout) = 0.1;
  /// PPE and biased-mask period in frames (30 = one second at 30 fps).
  TORCH_ARG(int64_t, period) = 30;
  /// Longest sequence in frames (longer input: one error naming both numbers).
  TORCH_ARG(int64_t, max_frames) = 3600;
  /// Alignment band b in frames (alignment_mask): 0 = the paper's diagonal (a frame sees its own
  /// phone feature only); b > 0 lets frame t also see the phone features of frames t − b .. t + b
  /// (look-ahead for anticipatory closures; model.aligner.band).
  TORCH_ARG(int64_t, band) = 0;
};

/// Incremental state of one sequence batch (see AlignerImpl::start / step).
struct AlignerCache {
  std::vector<DecoderLayerCache> layers;
  torch::Tensor memory_padding;  ///< [B, S] bool, true at padded memory frames (undefined: none)
  int64_t position = 0;          ///< frames done so far
  int64_t frames = 0;            ///< S (memory length = number of frames to produce)
  /// start_diagonal only: PPE rows [S, d] and the biased causal mask [H, S, S] for all S frames.
  torch::Tensor positions, self_bias;
};

class AlignerImpl : public torch::nn::Cloneable<AlignerImpl> {
 public:
  explicit AlignerImpl(AlignerOptions options = AlignerOptions());
  void reset() override;

  /// Teacher forcing. prev_motion [B, T, M] (see shift_right), memory [B, T, C_m], frame_lengths [B]
  /// int64 (undefined = all T) → [B, T, output_dim] (rows past frame_lengths[b] are unspecified).
  torch::Tensor forward(const torch::Tensor& prev_motion, const torch::Tensor& memory,
                        const torch::Tensor& frame_lengths);
  /// motion [B, T, M] → [B, T, M] with frame 0 zero and frame t = motion[t − 1].
  static torch::Tensor shift_right(const torch::Tensor& motion);

  /// Starts autoregressive decoding over memory [B, S, C_m] (projects and caches it).
  AlignerCache start(const torch::Tensor& memory, const torch::Tensor& frame_lengths);
  /// One frame: prev [B, M] (the previous frame's deltas; zeros for frame 0) → [B, output_dim] for
  /// frame cache.position, which then advances. Throws past cache.frames.
  torch::Tensor step(const torch::Tensor& prev, AlignerCache& cache);

  /// Eval-mode fast path of start (see TransformerDecoderLayerImpl::start_diagonal): the
  /// cross-attention outputs of every frame, the positional rows and the self-attention mask are
  /// computed once here, and the self keys/values are preallocated. Use with step_embedded /
  /// forward_embedded, which take the input *after* vertice_map (so a caller may fuse that map with
  /// whatever produced the motion).
  AlignerCache start_diagonal(const torch::Tensor& memory, const torch::Tensor& frame_lengths);
  /// One frame from its embedded input emb [B, d] = vertice_map(prev) → [B, output_dim]; equals
  /// step(prev) up to float rounding. Advances cache.position.
  torch::Tensor step_embedded(const torch::Tensor& emb, AlignerCache& cache);
  /// n frames at once from cache.position: emb [B, n, d] → [B, n, output_dim] (causal among
  /// themselves, attending to the cached frames before them); advances cache.position by n.
  torch::Tensor step_embedded_chunk(const torch::Tensor& emb, AlignerCache& cache);
  /// Forgets frames position.. of a start_diagonal cache so they can be stepped again.
  static void rewind(AlignerCache& cache, int64_t position);
  /// Teacher-forced over a start_diagonal cache: emb [B, S, d] (row t = vertice_map(prev of frame t))
  /// → [B, S, output_dim]; equals forward(prev, memory) up to float rounding. The cache is not changed.
  torch::Tensor forward_embedded(const torch::Tensor& emb, const AlignerCache& cache);

  void pretty_print(std::ostream& stream) const override;

  AlignerOptions options;
  torch::nn::Linear vertice_map{nullptr}, memory_map{nullptr}, feat_map{nullptr};
  torch::nn::ModuleList layers{nullptr};  // TransformerDecoderLayer
};
TORCH_MODULE(Aligner);

}  // namespace phonemenet
