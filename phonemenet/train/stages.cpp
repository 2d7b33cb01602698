#include "phonemenet/train/stages.h"

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "phonemenet/modules/weights.h"

namespace phonemenet {

std::vector<torch::Tensor> requiring_grad(const torch::nn::Module& m) {
  std::vector<torch::Tensor> out;
  for (const auto& p : m.parameters(true))
    if (p.requires_grad()) out.push_back(p);
  return out;
}

torch::Tensor max_squared_lip_error(const torch::Tensor& gt, const torch::Tensor& pred,
                                    const std::vector<int64_t>& lips) {
  TORCH_CHECK(gt.dim() == 2 && pred.sizes() == gt.sizes() && gt.size(1) % 3 == 0,
              "max_squared_lip_error: gt and pred must be [T, V*3] of the same shape, got ", gt.sizes(),
              " and ", pred.sizes());
  TORCH_CHECK(!lips.empty(), "max_squared_lip_error: empty lip vertex set");
  const int64_t T = gt.size(0), V = gt.size(1) / 3;
  for (int64_t v : lips)
    TORCH_CHECK(v >= 0 && v < V, "max_squared_lip_error: lip vertex ", v, " is out of range for ", V,
                " vertices");
  if (T == 0) return torch::zeros({0}, gt.options().dtype(torch::kDouble));
  const torch::Tensor index = torch::tensor(lips, torch::kInt64).to(gt.device());
  const torch::Tensor d =
      (gt.to(torch::kDouble) - pred.to(torch::kDouble)).view({T, V, 3}).index_select(1, index);
  return std::get<0>(d.pow(2).sum(2).max(1));
}

torch::Tensor lip_term(const torch::Tensor& pred, const CorpusBatch& b, const std::vector<int64_t>& lips,
                       torch::Tensor& coords_cache, LipDistance distance, bool per_coordinate,
                       const char* setting) {
  TORCH_CHECK(!lips.empty(), setting, ": no lip vertices (set_lip_vertices)");
  if (!coords_cache.defined() || coords_cache.device() != pred.device()) {
    std::vector<int64_t> coords;
    coords.reserve(lips.size() * 3);
    for (int64_t v : lips)
      for (int64_t k = 0; k < 3; ++k) coords.push_back(3 * v + k);
    coords_cache = torch::tensor(coords, torch::kInt64).to(pred.device());
  }
  // The largest coordinate from the host list: no device round trip each step.
  TORCH_CHECK(pred.dim() == 3 && 3 * *std::max_element(lips.begin(), lips.end()) + 2 < pred.size(2), setting,
              ": lip vertices beyond the ", pred.size(2) / 3, " vertices of the motion");
  const torch::Tensor frames = (b.loss_mask.defined() ? b.loss_mask : b.frame_mask).to(pred.device());
  const torch::Tensor m = frames.to(pred.dtype()).unsqueeze(2);
  const torch::Tensor diff =
      pred.index_select(2, coords_cache) - b.motion.to(pred.device()).index_select(2, coords_cache);
  const torch::Tensor d = distance == LipDistance::kSquared ? diff.pow(2) : diff.abs();
  // The whole term's own denominator, so the lip coordinates count lip_weight times in it.
  torch::Tensor denom = m.sum().clamp_min(1.0);
  if (per_coordinate) denom = denom * static_cast<double>(pred.size(2));
  return (d * m).sum() / denom;
}

VqVaeStage::VqVaeStage(VqVae model, const StageTrainConfig& train) : model_(std::move(model)), train_(train) {
  begin_epoch();
}

std::vector<torch::Tensor> VqVaeStage::trainable_parameters() {
  return requiring_grad(*model_);
}

LossTerms VqVaeStage::loss(const CorpusBatch& b) {
  const VqVaeOutput out = model_->forward(b.motion, b.frame_lengths);
  const VqVaeLosses l = vqvae_loss(out, b.motion, b.frame_lengths, train_.quant_loss_weight, b.loss_mask);
  LossTerms t;
  torch::Tensor recon = l.recon;
  if (train_.recon_loss == "mse") {
    const auto& frames = b.loss_mask.defined() ? b.loss_mask : b.frame_mask;
    const auto mask = frames.unsqueeze(-1).to(b.motion.scalar_type());
    recon = ((out.recon - b.motion).pow(2) * mask).sum() / (mask.sum() * b.motion.size(2)).clamp_min(1.0);
  }
  t.total = recon + train_.quant_loss_weight * l.vq;
  t.terms = {{"recon", recon.detach()},
             {"vq", l.vq.detach()},
             {"commit", l.commit.detach()},
             {"codebook", l.codebook.detach()},
             {"perplexity", l.perplexity.detach()}};
  if (train_.lip_weight > 1) {
    // The reconstruction's own distance and element-mean denominator.
    const torch::Tensor lips =
        lip_term(out.recon, b, lips_, lip_coords_,
                 train_.recon_loss == "mse" ? LipDistance::kSquared : LipDistance::kAbsolute, true,
                 "train.vqvae.lip_weight");
    t.total = t.total + (train_.lip_weight - 1) * lips;
    t.terms.emplace_back("lips", lips.detach());
  }
  if (model_->is_training()) usage_.add(out.quant.usage.detach().to(torch::kCPU));
  return t;
}

void VqVaeStage::set_lip_vertices(std::vector<int64_t> lips) {
  lips_ = std::move(lips);
  lip_coords_ = torch::Tensor();
}

void VqVaeStage::begin_epoch() {
  usage_ = CodeUsage();
  usage_.counts = torch::zeros({model_->options.n_embed()}, torch::kFloat64);
}

nlohmann::json VqVaeStage::epoch_statistics() {
  const int64_t n = model_->options.n_embed();
  const int64_t used = usage_.used_codes();
  return {{"perplexity", usage_.perplexity()},
          {"used_codes", used},
          {"dead_codes", n - used},
          {"used_fraction", usage_.used_fraction()}};
}

nlohmann::json VqVaeStage::save_epoch_state() {
  const auto c = usage_.counts.to(torch::kCPU).contiguous();
  std::vector<double> v(c.data_ptr<double>(), c.data_ptr<double>() + c.numel());
  return {{"code_counts", v}};
}

void VqVaeStage::load_epoch_state(const nlohmann::json& state) {
  begin_epoch();
  if (!state.contains("code_counts")) return;
  const auto v = state["code_counts"].get<std::vector<double>>();
  if (static_cast<int64_t>(v.size()) == usage_.counts.numel())
    usage_.counts = torch::tensor(v, torch::kFloat64);
}

std::vector<double> VqVaeStage::epoch_accumulators() {
  const auto c = usage_.counts.to(torch::kCPU).contiguous();
  return std::vector<double>(c.data_ptr<double>(), c.data_ptr<double>() + c.numel());
}

void VqVaeStage::set_epoch_accumulators(const std::vector<double>& values) {
  TORCH_CHECK(static_cast<int64_t>(values.size()) == usage_.counts.numel(), "VqVaeStage: ", values.size(),
              " code counts for a codebook of ", usage_.counts.numel());
  usage_.counts = torch::tensor(values, torch::kFloat64);
}

PhonemeNetStage::PhonemeNetStage(PhonemeNet model, const StageTrainConfig& train, bool freeze_text_encoder)
    : model_(std::move(model)), train_(train), freeze_text_encoder_(freeze_text_encoder) {
  if (freeze_text_encoder_) set_requires_grad(*model_->text_encoder, false);
}

void PhonemeNetStage::set_lip_vertices(std::vector<int64_t> lips, double scale) {
  TORCH_CHECK(scale > 0 && std::isfinite(scale), "set_lip_vertices: scale must be positive, got ", scale);
  lips_ = std::move(lips);
  lip_scale_ = scale;
}

GeneratedLipError PhonemeNetStage::generated_lip_error(const CorpusBatch& b, uint64_t seed) {
  TORCH_CHECK(!lips_.empty(), "PhonemeNetStage::generated_lip_error: no lip vertices (set_lip_vertices)");
  torch::NoGradGuard no_grad;
  torch::manual_seed(seed);
  const torch::Tensor phone_lengths = b.phone_mask.sum(1).to(torch::kLong);
  GenerateOptions go;  // the model's default latent and temperature
  go.mode(GenerateMode::kExact).samples(1);
  const GenerateOutput g = model_->generate(b.phone_ids, phone_lengths, b.durations, b.subject, go);
  const torch::Tensor pred = g.deltas.select(0, 0).to(torch::kCPU);  // [B, T, V·3]
  const torch::Tensor gt = b.motion.to(torch::kCPU);
  const torch::Tensor measured =
      (b.loss_mask.defined() ? b.loss_mask : b.frame_mask).to(torch::kCPU, torch::kBool);
  const torch::Tensor lengths = b.frame_lengths.to(torch::kCPU);
  GeneratedLipError out;
  for (int64_t i = 0; i < gt.size(0); ++i) {
    const int64_t T = lengths[i].item<int64_t>();
    const torch::Tensor e = max_squared_lip_error(gt[i].narrow(0, 0, T), pred[i].narrow(0, 0, T), lips_);
    const torch::Tensor keep = measured[i].narrow(0, 0, T);
    out.sum += e.masked_select(keep).sum().item<double>() * lip_scale_;
    out.frames += keep.sum().item<int64_t>();
  }
  return out;
}

torch::Tensor PhonemeNetStage::lip_motion_term(const torch::Tensor& pred, const CorpusBatch& b) {
  return lip_term(pred, b, lips_, lip_coords_, LipDistance::kSquared,
                  model_->options.reduction() == LossReduction::kElementMean, "train.phonemenet.lip_weight");
}

std::vector<torch::Tensor> PhonemeNetStage::trainable_parameters() {
  return requiring_grad(*model_);
}

void PhonemeNetStage::set_training(bool training) {
  model_->train(training);  // the frozen VQ-VAE stays in eval mode (VqVaeImpl::train)
  if (freeze_text_encoder_) model_->text_encoder->eval();
}

torch::Tensor stage2_feed(PhonemeNet& model, const CorpusBatch& b, const std::string& feedback,
                          double scheduled_sampling, at::Generator* pick_gen) {
  const bool prefix = feedback == "prefix" && model->vqvae;
  if (!prefix && !(scheduled_sampling > 0)) return {};
  torch::NoGradGuard no_grad;
  const torch::Tensor phone_lengths = b.phone_mask.sum(1).to(torch::kLong);
  PhonemeNetOutput own;  // the model's teacher-forced prediction
  torch::Tensor pick;    // [B, T] frames fed from `own`
  if (scheduled_sampling > 0) {
    own = model->forward(b.phone_ids, phone_lengths, b.durations, b.frame_lengths, b.motion, b.subject);
    const std::vector<int64_t> size = {b.motion.size(0), b.motion.size(1)};
    const torch::Tensor u =
        pick_gen != nullptr
            ? torch::rand(size, *pick_gen, b.motion.options().device(torch::kCPU)).to(b.motion.device())
            : torch::rand(size, b.motion.options());
    pick = u < scheduled_sampling;
  }
  if (!prefix) return torch::where(pick.unsqueeze(2), own.deltas_pred, b.motion);
  VqVae& vq = model->vqvae;
  torch::Tensor codes = model->target_codes(b.motion, b.frame_lengths);
  if (pick.defined()) {
    const int64_t f = model->options.vqvae.face_quan_num();
    const torch::Tensor own_codes = vq->quantize(own.feat_pred, b.frame_lengths).z_q;
    codes = torch::where(pick.repeat_interleave(f, 1).unsqueeze(2), own_codes, codes);
  }
  return model->prefix_feedback(codes, b.frame_lengths);
}

torch::Tensor stage2_repeatable_feed(PhonemeNet& model, const CorpusBatch& b, const std::string& feedback,
                                     double scheduled_sampling) {
  at::Generator g = at::detail::createCPUGenerator(0x5eed);
  return stage2_feed(model, b, feedback, scheduled_sampling, &g);
}

LossTerms PhonemeNetStage::loss(const CorpusBatch& b) {
  const torch::Tensor phone_lengths = b.phone_mask.sum(1).to(torch::kLong);
  torch::Tensor feed;  // undefined: the ground truth (teacher forcing)
  // Validation sees the input training uses (not the raw ground truth), drawn from a fixed seed.
  feed = model_->is_training()
             ? stage2_feed(model_, b, train_.feedback, train_.scheduled_sampling)
             : stage2_repeatable_feed(model_, b, train_.feedback, train_.scheduled_sampling);
  const PhonemeNetOutput out =
      model_->forward(b.phone_ids, phone_lengths, b.durations, b.frame_lengths, b.motion, b.subject, feed);
  const PhonemeNetLosses l = phonemenet_loss(out, b.motion, b.frame_lengths, model_->options, b.loss_mask);
  LossTerms t;
  t.total = l.total;  // motion + feature_weight·feature + kl_weight·kl (the model options)
  t.terms = {{"motion", l.motion.detach()},
             {"feature", l.feature.detach()},
             {"kl_global", l.kl_global.detach()},
             {"kl_local", l.kl_local.detach()},
             {"kl", l.kl.detach()}};
  if (train_.lip_weight > 1) {
    const torch::Tensor lips = lip_motion_term(out.deltas_pred, b);
    t.total = t.total + (train_.lip_weight - 1) * lips;
    t.terms.emplace_back("lips", lips.detach());
  }
  return t;
}

}  // namespace phonemenet
