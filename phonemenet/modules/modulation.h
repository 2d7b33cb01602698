#pragma once
/// Stochastic latent modulation for the multi-subject model (paper §3.5, Eq. 3–6).
///
///   f_ID = subject_embedding[subject]                                  [B, C]
///   global: g = mean_t(H) + f_ID ─► global_encoder MLP ─► μ_g, log σ²_g [B, Z]
///           z_g = μ + σ·ε ─► global_decoder MLP ─► (s_g, b_g) [B, C] each
///   local:  H_c = mean of H over chunk c (chunk frames, last chunk shorter) + f_ID      [B, N, C]
///           ─► local_encoder (TransformerEncoder) ─► local_stats Linear ─► μ_c, log σ²_c [B, N, Z]
///           z_c ─► local_in Linear(Z → C) ─► local_decoder (TransformerEncoder) ─► local_out
///           ─► (s_c, b_c) per chunk, broadcast to its frames
///   H_mod = ((H ⊙ (1 + s_g) + b_g) ⊙ (1 + s_c) + b_c)                   [B, T, C]
///
/// Scales are parameterised as 1 + s and the last layers producing (s, b) start at zero, so an
/// untrained modulation is the identity. A switched-off branch contributes nothing (s = b = 0,
/// KL = 0). KL(N(μ, σ²) ‖ N(0, 1)) = −½ Σ_z (1 + log σ² − μ² − σ²): summed over latent dims, averaged
/// over batch items (global); local, by `local_kl`: averaged over the valid chunks of all items
/// (mean, the default) or summed over each item's valid chunks and averaged over items (sum, as
/// Eq. 9 writes it: every chunk's KL counts like the global one).
///
/// What the encoders see (`posterior`):
///   text (default): H and f_ID only, as above; q(z | H, f_ID).
///   motion (paper Eq. 5, q(z | V′, H, f_ID)): the ground-truth deltas V′ [B, T, V·3] too, through
///     one motion_proj Linear(V·3 → C): the global input adds motion_proj(masked mean over time of V′),
///     each local chunk's input adds motion_proj(the chunk's mean of V′). Training needs the motion
///     (one error without it). Without motion (generation) there is no posterior: z comes from the
///     N(0, I) prior whatever `mode` asks (posterior and prior: z = temperature·ε; mean: z = 0, the
///     prior's mean) and both KLs are 0.
/// Sampling: in training, z = μ + σ·ε (reparameterised). In eval, `mode` decides: posterior
/// (z = μ + temperature·σ·ε), prior (z = temperature·ε) or mean (z = μ).
#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <cstdint>
#include <ostream>
#include <string>

#include "phonemenet/modules/transformer.h"

namespace phonemenet {

enum class LatentMode { kPosterior, kPrior, kMean };
/// "posterior" / "prior" / "mean".
std::string latent_mode_name(LatentMode mode);
/// Inverse of latent_mode_name; throws c10::Error listing the names for anything else.
LatentMode parse_latent_mode(const std::string& name);

/// What the latent encoders see besides H and f_ID (model.modulation.posterior).
enum class LatentPosterior {
  kText,    ///< H and f_ID only (default; checkpoints from before the option)
  kMotion,  ///< also the ground-truth motion V′ (paper Eq. 5); the N(0, I) prior at generation
};
/// "text" / "motion".
std::string latent_posterior_name(LatentPosterior p);
/// Inverse of latent_posterior_name; throws c10::Error listing the names for anything else.
LatentPosterior parse_latent_posterior(const std::string& name);

/// How the local KL is reduced over chunks (model.modulation.local_kl).
enum class LocalKl {
  kMean,  ///< averaged over the valid chunks of all items (default)
  kSum,   ///< summed over each item's valid chunks, averaged over items (paper Eq. 9)
};
/// "mean" / "sum".
std::string local_kl_name(LocalKl k);
/// Inverse of local_kl_name; throws c10::Error listing the names for anything else.
LocalKl parse_local_kl(const std::string& name);

struct ModulationOptions {
  ModulationOptions(int64_t channels = 384, int64_t subjects = 1)
      : channels_(channels), subjects_(subjects) {}
  /// Width C of the phoneme features (384).
  TORCH_ARG(int64_t, channels);
  /// Rows of the subject table f_ID (training subjects).
  TORCH_ARG(int64_t, subjects);
  /// Global branch on (paper: on).
  TORCH_ARG(bool, global) = true;
  /// Local (chunk) branch on (paper: on).
  TORCH_ARG(bool, local) = true;
  /// Latent width Z of z_g and each z_c (16).
  TORCH_ARG(int64_t, latent_dim) = 16;
  /// Hidden width of the global MLPs (256).
  TORCH_ARG(int64_t, mlp_hidden) = 256;
  /// Frames per local chunk (10).
  TORCH_ARG(int64_t, chunk) = 10;
  /// Layers of each local transformer encoder (2).
  TORCH_ARG(int64_t, local_layers) = 2;
  /// Heads of the local transformer encoders (4); must divide channels.
  TORCH_ARG(int64_t, local_heads) = 4;
  /// Feed-forward width of the local transformer encoders (1024).
  TORCH_ARG(int64_t, local_ffn) = 1024;
  /// Dropout inside the local transformer encoders (0.1).
  TORCH_ARG(double, dropout) = 0.1;
  /// What the encoders see: text (H, f_ID) | motion (also V′; needs motion_dim).
  TORCH_ARG(LatentPosterior, posterior) = LatentPosterior::kText;
  /// Reduction of the local KL over chunks: mean | sum.
  TORCH_ARG(LocalKl, local_kl) = LocalKl::kMean;
  /// Width V·3 of the motion the motion posterior sees (PhonemeNet sets it from its VQ-VAE's
  /// vertices; unused with the text posterior).
  TORCH_ARG(int64_t, motion_dim) = 0;
};

struct ModulationOutput {
  torch::Tensor hidden;     ///< [B, T, C] H_mod (0 at padded frames)
  torch::Tensor kl_global;  ///< scalar (0 when the branch is off)
  torch::Tensor kl_local;   ///< scalar (0 when the branch is off)
  torch::Tensor z_global;   ///< [B, Z] (undefined when off)
  torch::Tensor z_local;    ///< [B, N, Z] N = ceil(T / chunk) (undefined when off)
};

class ModulationImpl : public torch::nn::Cloneable<ModulationImpl> {
 public:
  explicit ModulationImpl(ModulationOptions options = ModulationOptions());
  void reset() override;

  /// hidden [B, T, C], frame_lengths [B] int64 (undefined = all T), subject [B] int64 in
  /// 0..subjects−1 (out of range: one error naming the value). mode/temperature apply in eval only.
  /// motion [B, T, motion_dim] the ground-truth deltas (0 past each length), seen by the motion
  /// posterior only (ignored with the text posterior); undefined = none (generation: the prior).
  ModulationOutput forward(const torch::Tensor& hidden, const torch::Tensor& frame_lengths,
                           const torch::Tensor& subject, LatentMode mode, double temperature,
                           const torch::Tensor& motion = torch::Tensor());

  void pretty_print(std::ostream& stream) const override;

  ModulationOptions options;
  torch::nn::Embedding subject_embedding{nullptr};
  torch::nn::Sequential global_encoder{nullptr}, global_decoder{nullptr};
  TransformerEncoder local_encoder{nullptr}, local_decoder{nullptr};
  torch::nn::Linear local_stats{nullptr}, local_in{nullptr}, local_out{nullptr};
  torch::nn::Linear motion_proj{nullptr};  // motion posterior only
};
TORCH_MODULE(Modulation);

}  // namespace phonemenet
