// The FaceFormer family (speech → motion, modules/faceformer.h): `train --stage faceformer`, its runs.
#include <torch/torch.h>

#include "phonemenet/config/baseline_config.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/speech_family.h"

namespace phonemenet {

namespace family_faceformer_detail {

/// MSE of the deltas (teacher forcing, or the autoregressive rollout). Term: motion.
class FaceFormerStage : public TrainStage {
 public:
  /// `audio`: the speech of the corpus' samples (batches carry corpus indices).
  FaceFormerStage(FaceFormer model, ChunkAudioTable audio) : model_(std::move(model)), audio_(std::move(audio)) {}
  std::string name() const override { return "faceformer"; }
  torch::nn::Module& module() override { return *model_; }
  std::vector<torch::Tensor> trainable_parameters() override { return requiring_grad(*model_); }
  void set_training(bool training) override { model_->train(training); }
  LossTerms loss(const CorpusBatch& b) override {
    const torch::Tensor wave = batch_audio(audio_, b, b.motion.device(), name());
    const torch::Tensor pred = model_->forward(wave, b.motion, b.subject, b.frame_lengths);
    LossTerms t;
    t.total = masked_mse(pred, b.motion, b.frame_lengths);
    t.terms = {{"motion", t.total.detach()}};
    return t;
  }

 private:
  FaceFormer model_;
  ChunkAudioTable audio_;
};

class Model : public SpeechModel {
 public:
  explicit Model(FaceFormer m) : m_(std::move(m)) {}
  torch::Tensor generate(const torch::Tensor& wave, int64_t frames, const torch::Tensor& subject) override {
    return m_->generate(wave, frames, subject);
  }

 private:
  FaceFormer m_;
};

TrainResult train(const ExperimentConfig& cfg, const TrainRunOptions& o, bool log_file) {
  SpeechStageStart s = start_speech_stage(cfg, o, log_file);
  TrainerOptions to = stage_trainer_options(cfg, o, cfg.train.faceformer, s.dir, s.device);
  to.run_info = s.info;
  FaceFormer model(faceformer_options(cfg.model, s.motion_dim, s.subjects));
  const std::string w2v = init_wav2vec2_frontend(*model->frontend, cfg.model.frontend_weights, o.stage);
  if (!w2v.empty()) to.run_info["wav2vec2_weights"] = w2v;
  model->to(s.device);
  FaceFormerStage stage(model, s.audio);
  Trainer trainer(stage, *s.train, s.val, to);
  return trainer.run();
}

std::shared_ptr<SpeechModel> load(const RunHeader& h, const torch::Device& device) {
  FaceFormer m(faceformer_options(h.config.model, 3 * h.vertices, static_cast<int64_t>(h.subjects.size())));
  load_checkpoint(h.checkpoint, *m, nullptr);
  m->to(device);
  m->eval();
  return std::make_shared<Model>(m);
}

}  // namespace family_faceformer_detail

ModelFamily faceformer_family() {
  ModelFamily f;
  f.name = "faceformer";
  f.input = FamilyInput::kSpeech;
  f.stages = {"faceformer"};
  f.train = &family_faceformer_detail::train;
  f.load_speech = &family_faceformer_detail::load;
  return f;
}

}  // namespace phonemenet
