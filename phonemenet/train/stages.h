#pragma once
/// The two training stages as TrainStage plug-ins (train/trainer.h):
///   VqVaeStage       stage 1: VQ-VAE on vertex deltas, L1 (or MSE) reconstruction + VQ loss,
///                    codebook perplexity and usage (dead codes) per epoch.
///   PhonemeNetStage  stage 2: teacher-forced PhonemeNet with the frozen stage-1 quantizer and
///                    decoder, loss terms of Eq. 7–10; a generation pass for the validation LVE
///                    (train.phonemenet.select: generated_lve).
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "phonemenet/config/train_config.h"
#include "phonemenet/modules/phonemenet.h"
#include "phonemenet/modules/vqvae.h"
#include "phonemenet/train/trainer.h"

namespace phonemenet {

/// The parameters of `m` that require a gradient (every stage's trainable_parameters).
std::vector<torch::Tensor> requiring_grad(const torch::nn::Module& m);

/// The per-frame lip error of the LVE (evaluation/metrics.h, LipError::kMaxSquared), on tensors:
/// gt and pred [T, V*3] deltas of one sequence (x y z per vertex, the same T and V), `lips` vertex
/// indices in [0, V) → e [T] float64 (arithmetic in float64), e_t = max over the lip vertices of
/// ‖gt_tv − pred_tv‖₂². The LVE is the mean of e_t over the frames, pooled over sequences. It lives
/// here because the trainer's generated validation LVE needs it and phonemenet_pipeline sits below
/// phonemenet_evaluation; evaluation's sequence_metrics gives the same numbers (a unit test checks)
/// and may share it. TORCH_CHECK on shapes, an empty lip set or an index out of range.
torch::Tensor max_squared_lip_error(const torch::Tensor& gt, const torch::Tensor& pred,
                                    const std::vector<int64_t>& lips);

/// How lip_term measures a coordinate's miss: |d| (stage 1's L1 reconstruction) or d² (stage 2's
/// motion term, stage 1's MSE).
enum class LipDistance { kAbsolute, kSquared };

/// The lip weight's extra term (train.<stage>.lip_weight w adds (w − 1) times it to the loss, so the
/// lip coordinates count w times): the distance of pred [B, T, V·3] from batch.motion on the x y z
/// coordinates of `lips` (vertex indices in [0, V)), summed over the measured frames (loss_mask, else
/// frame_mask) and divided by the term it weights' own denominator: the frame count, times V·3 when
/// `per_coordinate` (an element mean). `coords_cache` holds the coordinate indices on pred's device
/// between calls (undefined at first). TORCH_CHECK naming `setting` on an empty set or a vertex
/// beyond V.
torch::Tensor lip_term(const torch::Tensor& pred, const CorpusBatch& batch, const std::vector<int64_t>& lips,
                       torch::Tensor& coords_cache, LipDistance distance, bool per_coordinate,
                       const char* setting);

class VqVaeStage : public TrainStage {
 public:
  VqVaeStage(VqVae model, const StageTrainConfig& train);
  std::string name() const override { return "vqvae"; }
  torch::nn::Module& module() override { return *model_; }
  std::vector<torch::Tensor> trainable_parameters() override;
  void set_training(bool training) override { model_->train(training); }
  /// The lip vertices of train.vqvae.lip_weight (indices into the V vertices of the motion rows).
  void set_lip_vertices(std::vector<int64_t> lips);
  /// batch.motion [B, T, V·3] deltas → recon (L1 | MSE over real frames) + quant_loss_weight · VQ,
  /// plus (lip_weight − 1) · lip_term when train.vqvae.lip_weight > 1.
  /// Terms: recon, vq, commit, codebook, perplexity (and lips).
  LossTerms loss(const CorpusBatch& batch) override;
  void begin_epoch() override;
  /// {perplexity, used_codes, dead_codes, used_fraction} of the epoch's training batches.
  nlohmann::json epoch_statistics() override;
  nlohmann::json save_epoch_state() override;
  void load_epoch_state(const nlohmann::json& state) override;
  /// The per-code usage counts (n_embed numbers).
  std::vector<double> epoch_accumulators() override;
  void set_epoch_accumulators(const std::vector<double>& values) override;
  const VqVae& model() const { return model_; }

 private:
  VqVae model_;
  StageTrainConfig train_;
  CodeUsage usage_;
  std::vector<int64_t> lips_;
  torch::Tensor lip_coords_;
};

/// The aligner's input as stage-2 training builds it from a batch (train.phonemenet.feedback and
/// scheduled_sampling), computed without gradient. Undefined means teacher forcing (forward feeds the
/// ground-truth deltas). With feedback "prefix" (and a VQ prior): the VQ decoder's prefix decode of the
/// ground truth's codes, where a share `scheduled_sampling` of the frames take the codes the model's own
/// teacher-forced pass quantizes to instead; without "prefix", scheduled_sampling > 0 mixes the model's
/// teacher-forced deltas into the ground truth frame by frame. The frames are drawn from `pick`
/// (nullptr: the global generator, as training draws them). Result [B, T, V*3] like batch.motion.
torch::Tensor stage2_feed(PhonemeNet& model, const CorpusBatch& batch, const std::string& feedback,
                          double scheduled_sampling, at::Generator* pick = nullptr);
/// stage2_feed with the frames drawn from a fixed seed: the same feed every call (validation and
/// evaluate's RUN/train_fed row measure training's input repeatably).
torch::Tensor stage2_repeatable_feed(PhonemeNet& model, const CorpusBatch& batch, const std::string& feedback,
                                     double scheduled_sampling);

class PhonemeNetStage : public TrainStage {
 public:
  /// `model` already holds the frozen stage-1 VQ-VAE (load_vqvae) when it uses the VQ prior;
  /// `freeze_text_encoder` keeps the text encoder frozen and in eval mode (pretrained weights).
  PhonemeNetStage(PhonemeNet model, const StageTrainConfig& train, bool freeze_text_encoder);
  /// The lip vertices of generated_lip_error: indices into the V vertices of the motion rows (the
  /// rig's `lips` region as the dataset lays its vertices out), and `scale` applied to each frame's
  /// error (mm_per_unit², so the value is in mm² like evaluation's tables; 1 when the rig has no unit).
  void set_lip_vertices(std::vector<int64_t> lips, double scale = 1.0);
  std::string name() const override { return "phonemenet"; }
  /// True once set_lip_vertices gave a non-empty set.
  bool can_generate() const override { return !lips_.empty(); }
  /// A real generation pass over the batch (PhonemeNetImpl::generate, exact mode, 1 sample, the
  /// model's default latent; the global generator seeded with `seed` first, so the latent draw is
  /// repeatable), with the batch's phones, durations and subjects; the lip error of every measured
  /// frame (loss_mask, else frame_mask) against batch.motion, summed, and the frame count. Call in
  /// eval mode (the Trainer's validation); runs under NoGradGuard.
  GeneratedLipError generated_lip_error(const CorpusBatch& batch, uint64_t seed) override;
  torch::nn::Module& module() override { return *model_; }
  std::vector<torch::Tensor> trainable_parameters() override;
  void set_training(bool training) override;
  /// Forward on training's feed (stage2_feed), in training and at validation alike (validation draws
  /// the scheduled-sampling frames from a fixed seed, so its loss is repeatable and measures the input
  /// training uses); total = motion + feature_weight·feature + kl_weight·kl (Eq. 7–10, weights
  /// from the model options: model.feature_weight, model.kl_weight).
  /// Terms: motion, feature, kl_global, kl_local, kl.
  LossTerms loss(const CorpusBatch& batch) override;
  const PhonemeNet& model() const { return model_; }

 private:
  PhonemeNet model_;
  StageTrainConfig train_;
  bool freeze_text_encoder_;
  /// The lip coordinates' squared error of pred [B, T, V·3] against batch.motion over the measured
  /// frames, with the motion term's denominator (train.phonemenet.lip_weight).
  torch::Tensor lip_motion_term(const torch::Tensor& pred, const CorpusBatch& batch);
  std::vector<int64_t> lips_;
  double lip_scale_ = 1.0;
  torch::Tensor lip_coords_;  // [3·|lips|] int64: x y z of each lip vertex
};

}  // namespace phonemenet
