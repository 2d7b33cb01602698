#pragma once
/// PhonemeNet (paper §3): TextEncoder → DurationAdapter → [Modulation] → Aligner → frozen
/// quantizer + VQ decoder → vertex deltas. Losses of Eq. 7–10 and of CodeTalker's stage 1.
///
/// Teacher-forced training step (stage 2):
///   out = net->forward(phone_ids, phone_lengths, durations, frame_lengths, target, subject);
///   PhonemeNetLosses l = phonemenet_loss(out, target, frame_lengths, net->options);
///   l.total.backward();
/// Stage 1: VqVaeOutput o = vqvae->forward(target, frame_lengths); vqvae_loss(o, target, frame_lengths).
/// Inference: net->eval(); NoGradGuard; net->generate(...) (autoregressive, aligner KV cache).
///
/// API stability note: these signatures are the contract for train/ and infer/; any change is
/// announced here.
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <ostream>
#include <string>
#include <utility>
#include <vector>

#include "phonemenet/modules/aligner.h"
#include "phonemenet/modules/duration_adapter.h"
#include "phonemenet/modules/modulation.h"
#include "phonemenet/modules/text_encoder.h"
#include "phonemenet/modules/vqvae.h"

namespace phonemenet {

enum class SubjectMode { kSingle, kMulti };
/// "single" / "multi".
std::string subject_mode_name(SubjectMode mode);
SubjectMode parse_subject_mode(const std::string& name);

/// How the squared errors of Eq. 7 are reduced.
enum class LossReduction {
  kFrameSum,     ///< paper Eq. 7: Σ over a frame's coordinates (codes), mean over valid frames
  kElementMean,  ///< CodeTalker: mean over every valid element (nn.MSELoss)
};
std::string loss_reduction_name(LossReduction r);
LossReduction parse_loss_reduction(const std::string& name);

struct PhonemeNetOptions {
  TextEncoderOptions text_encoder;
  DurationAdapterOptions adapter;
  /// Used in kMulti only (channels = text_encoder.d_model, set by the constructor).
  ModulationOptions modulation;
  /// motion_dim, memory_dim and output_dim are filled by the constructor from vqvae/text_encoder.
  AlignerOptions aligner;
  /// The stage-1 model's sizes (must match the VqVae given to load_vqvae).
  VqVaeOptions vqvae;
  /// single (no modulation) | multi.
  TORCH_ARG(SubjectMode, mode) = SubjectMode::kSingle;
  /// false: the aligner regresses deltas directly (over-smoothing baseline); no VQ-VAE needed.
  TORCH_ARG(bool, use_vq_prior) = true;
  /// γ of Eq. 10 (0.001).
  TORCH_ARG(double, kl_weight) = 0.001;
  /// Weight of the feature term ‖sg(z_q) − ẑ‖² of Eq. 7 (1).
  TORCH_ARG(double, feature_weight) = 1.0;
  /// Reduction of Eq. 7's squared norms (paper: frame sum).
  TORCH_ARG(LossReduction, reduction) = LossReduction::kFrameSum;
};

struct PhonemeNetOutput {
  torch::Tensor deltas_pred;  ///< [B, T, V·3] predicted deltas (0 at padded frames)
  torch::Tensor feat_pred;    ///< [B, T·F, d] aligner features before quantisation (undefined w/o VQ)
  torch::Tensor feat_gt_q;    ///< [B, T·F, d] quantised GT features sg(z_q), no grad (undefined w/o VQ)
  torch::Tensor indices;      ///< [B, T·F] predicted code indices (undefined w/o VQ)
  torch::Tensor frame_mask;   ///< [B, T] bool, true at real frames
  torch::Tensor kl_global;    ///< scalar (0 in single mode)
  torch::Tensor kl_local;     ///< scalar (0 in single mode)
};

/// Each term of Eq. 7–10 by name; `total` is what to back-propagate.
struct PhonemeNetLosses {
  torch::Tensor total;      ///< motion + feature_weight·feature + kl_weight·kl
  torch::Tensor motion;     ///< ‖V' − V̂'‖² term
  torch::Tensor feature;    ///< ‖sg(z_q) − ẑ‖² term (0 without the VQ prior)
  torch::Tensor kl_global;  ///< KL of z_g
  torch::Tensor kl_local;   ///< KL of z_c
  torch::Tensor kl;         ///< kl_global + kl_local (Eq. 9)
  /// ("total", total), ("motion", motion), ... in this order.
  std::vector<std::pair<std::string, torch::Tensor>> named() const;
};

/// Eq. 7–10. target [B, T, V·3]; frame_lengths [B] (undefined = all T). loss_mask [B, T] bool
/// (undefined = every frame inside frame_lengths) further restricts the frames the losses average
/// over (CorpusBatch::loss_mask: unmeasured tracking-gap frames are skipped).
PhonemeNetLosses phonemenet_loss(const PhonemeNetOutput& out, const torch::Tensor& target,
                                 const torch::Tensor& frame_lengths, const PhonemeNetOptions& options,
                                 const torch::Tensor& loss_mask = {});

/// Stage-1 loss terms (CodeTalker: L1 + quant_weight · VQ).
struct VqVaeLosses {
  torch::Tensor total;       ///< recon + quant_weight·vq
  torch::Tensor recon;       ///< mean |recon − target| over valid elements
  torch::Tensor vq;          ///< β·commit + codebook
  torch::Tensor commit;      ///< commitment term (before β)
  torch::Tensor codebook;    ///< codebook term
  torch::Tensor perplexity;  ///< no grad, for logging
  std::vector<std::pair<std::string, torch::Tensor>> named() const;
};
/// loss_mask as for phonemenet_loss (the reconstruction term skips its false frames; the VQ terms
/// cover every token, since a token spans several frames).
VqVaeLosses vqvae_loss(const VqVaeOutput& out, const torch::Tensor& target,
                       const torch::Tensor& frame_lengths, double quant_weight = 1.0,
                       const torch::Tensor& loss_mask = {});

/// How generate() runs the autoregressive loop (docs/performance.md has the numbers).
enum class GenerateMode {
  /// The straightforward loop (CodeTalker's): per frame, aligner step on the previous frame's
  /// deltas, then the whole prefix re-decoded through the full VQ decoder (V·3 output included).
  /// Kept as the reference that `exact` is tested against.
  kReference,
  /// The same frames up to float rounding, with every recomputation removed that does not change
  /// them: the aligner's input embedding Linear(V·3 → d) is fused with the decoder's output head into
  /// one d × hidden map (so no V·3 work runs inside the loop), per frame only the decoder trunk
  /// re-decodes the prefix (its last block for the newest frame alone), the diagonal cross-attention
  /// is precomputed for all frames, K samples run as one batch. The full V·3 projection runs once.
  kExact,
  /// Interactive use, approximate: block fixed-point decoding. Frames are taken `fast_chunk` at a
  /// time; a chunk is decoded in `fast_sweeps` Jacobi sweeps, each running the aligner on all of the
  /// chunk's frames at once (KV cache for the frames before it) on the motion fed back by the previous
  /// sweep, where that motion is the decoder trunk over the prefix up to the chunk's end (one decode per
  /// sweep instead of one per frame). A chunk's first frame gets exactly the exact mode's input; a
  /// sweep that reproduces the previous sweep's codes ends the chunk (a fixed point). fast_chunk 1 is
  /// the exact loop; fast_chunk 0 = all frames in one chunk. Its fixed point is not the exact
  /// frames: the trunk over the prefix up to the chunk's end lets a frame's fed-back motion see the
  /// chunk's later codes (the decoder is not causal), which the exact loop never does; so more sweeps
  /// do not remove the deviation (10-14 % on the trained demo run). Deviation from exact: measured by
  /// `phonemenet bench inference --run DIR` (docs/performance.md).
  kFast,
};
/// "reference" / "exact" / "fast".
std::string generate_mode_name(GenerateMode mode);
GenerateMode parse_generate_mode(const std::string& name);

/// Called by the exact loop with each frame as it is made: (frame t, deltas [K·B, V·3], sample-major).
using FrameCallback = std::function<void(int64_t, const torch::Tensor&)>;

/// Inference settings.
struct GenerateOptions {
  TORCH_ARG(LatentMode, latent) = LatentMode::kPosterior;
  TORCH_ARG(double, temperature) = 1.0;
  /// K samples per item (only differ in multi mode with a stochastic latent).
  TORCH_ARG(int64_t, samples) = 1;
  /// reference | exact (default) | fast.
  TORCH_ARG(GenerateMode, mode) = GenerateMode::kExact;
  /// Sweeps per chunk of the fast mode (>= 1).
  TORCH_ARG(int64_t, fast_sweeps) = 2;
  /// Frames per chunk of the fast mode (>= 0; 0 = the whole sequence).
  TORCH_ARG(int64_t, fast_chunk) = 50;
  /// Exact mode with a causal VQ decoder (VqVaeOptions::causal) only: each frame, final, as soon as
  /// the loop has made it (the frames equal the returned deltas up to float rounding). Streaming.
  TORCH_ARG(FrameCallback, on_frame) = nullptr;
};

struct GenerateOutput {
  torch::Tensor deltas;      ///< [K, B, T, V·3] (0 at padded frames)
  torch::Tensor indices;     ///< [K, B, T·F] code indices (undefined w/o VQ)
  torch::Tensor frame_mask;  ///< [B, T] bool
};

class PhonemeNetImpl : public torch::nn::Cloneable<PhonemeNetImpl> {
 public:
  /// `subjects`: rows of the modulation's subject table (multi mode).
  explicit PhonemeNetImpl(PhonemeNetOptions options = PhonemeNetOptions());
  void reset() override;

  /// Copies a trained stage-1 model in (sizes must match options.vqvae: one error naming the
  /// differing field otherwise) and freezes it.
  void load_vqvae(const VqVae& stage1);

  /// Phone features per frame: text encoder + duration adapter (+ modulation in multi mode).
  /// phone_ids [B, S] int64, phone_lengths [B], durations [B, S] frames (0 past each sequence),
  /// frame_lengths [B] (= row sums; checked), subject [B] int64 (multi mode; may be undefined in single).
  /// `motion` [B, T, V·3]: the ground-truth deltas for a motion posterior (model.modulation.posterior:
  /// motion; forward passes them); undefined (generate never has them): with the motion posterior, z
  /// comes from the N(0, I) prior whatever `mode` asks (kPosterior/kPrior: temperature·ε, kMean: 0;
  /// modulation.h), so generation of such a model is a prior sample. Ignored by the text posterior.
  ModulationOutput condition(const torch::Tensor& phone_ids, const torch::Tensor& phone_lengths,
                             const torch::Tensor& durations, const torch::Tensor& frame_lengths,
                             const torch::Tensor& subject, LatentMode mode, double temperature,
                             const torch::Tensor& motion = torch::Tensor());

  /// Teacher-forced forward. target [B, T, V·3] GT deltas (0 past each sequence). `feed` [B, T, V·3]
  /// is the motion the aligner sees, shifted right by one frame (undefined: target; scheduled
  /// sampling passes a mix of target and the model's own prediction).
  /// With model.modulation.posterior: motion the latent encoders also see `target` (q(z | V′, H,
  /// f_ID)) in training mode always, and in eval mode when `latent_sees_motion` (default false: the
  /// N(0, I) prior, as at generation; KL 0). The text posterior ignores `latent_sees_motion`.
  PhonemeNetOutput forward(const torch::Tensor& phone_ids, const torch::Tensor& phone_lengths,
                           const torch::Tensor& durations, const torch::Tensor& frame_lengths,
                           const torch::Tensor& target, const torch::Tensor& subject,
                           const torch::Tensor& feed = torch::Tensor(), bool latent_sees_motion = false);

  /// What autoregressive inference feeds back for the codes z_q [B, T·F, d] (frame_lengths [B]):
  /// frame t = the VQ decoder's output at t when it decodes the prefix 0..t alone (the decoder is
  /// not causal, so this differs from the full decode) → [B, T, V·3], 0 past each length. An item's
  /// T prefixes run in batches of 32, each padded to its longest prefix (O(T²) decoder work, about
  /// 0.6 T² frame rows). Needs the VQ prior.
  torch::Tensor prefix_feedback(const torch::Tensor& z_q, const torch::Tensor& frame_lengths);

  /// The quantised codes sg(z_q) [B, T·F, d] of the ground truth target [B, T, V·3] (frozen stage 1,
  /// no grad): the feature term's target, and what the prefix feed decodes. The last call's result
  /// is reused while the same target and frame_lengths tensors come back unchanged (training
  /// computes them three times a step otherwise: the feed, its pre-pass and the forward).
  torch::Tensor target_codes(const torch::Tensor& target, const torch::Tensor& frame_lengths);

  /// Autoregressive inference (run under eval() and NoGradGuard). Frame t's input is the decoded
  /// delta of frame t − 1 (the VQ decoder re-decodes the prefix, as CodeTalker does); the final
  /// output decodes all codes in one pass. frame_lengths = row sums of durations.
  GenerateOutput generate(const torch::Tensor& phone_ids, const torch::Tensor& phone_lengths,
                          const torch::Tensor& durations, const torch::Tensor& subject,
                          const GenerateOptions& generate_options);

  void pretty_print(std::ostream& stream) const override;

  /// The aligner's input embedding of a decoder-trunk row h [.., hidden]: vertice_map applied to the
  /// decoder's output head, fused into weight [d, hidden] and bias [d] (exact up to rounding).
  /// Recomputed only when either map's parameters changed (data pointer or version).
  std::pair<torch::Tensor, torch::Tensor> fused_input_embedding();

  PhonemeNetOptions options;
  TextEncoder text_encoder{nullptr};  // its duration predictor is frozen (used at inference only)
  DurationAdapter adapter{nullptr};
  Modulation modulation{nullptr};  // null in single mode
  Aligner aligner{nullptr};
  VqVae vqvae{nullptr};  // frozen stage 1; null without the VQ prior

 private:
  /// One conditioned batch [B] through the chosen loop → deltas [B, T, V·3] and indices [B, T·F].
  std::pair<torch::Tensor, torch::Tensor> generate_reference(const ModulationOutput& cond,
                                                             const torch::Tensor& frame_lengths);
  std::pair<torch::Tensor, torch::Tensor> generate_exact(const ModulationOutput& cond,
                                                         const torch::Tensor& frame_lengths,
                                                         const FrameCallback& on_frame = nullptr);
  std::pair<torch::Tensor, torch::Tensor> generate_fast(const ModulationOutput& cond,
                                                        const torch::Tensor& frame_lengths, int64_t sweeps,
                                                        int64_t chunk);
  struct TargetCodes {
    torch::Tensor target, frame_lengths, weight, z_q;
    std::vector<int64_t> key;  // versions of target, frame_lengths and the stage-1 input weight
  } target_codes_;
  struct FusedEmbedding {
    torch::Tensor weight, bias;
    std::vector<std::pair<const void*, int64_t>> key;  // (data pointer, version) of the sources
  } fused_;
};
TORCH_MODULE(PhonemeNet);

}  // namespace phonemenet
