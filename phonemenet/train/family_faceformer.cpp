// The FaceFormer family (speech → motion, modules/faceformer.h): `train --stage faceformer`, its runs.
#include <torch/torch.h>

#include "phonemenet/config/baseline_config.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/speech_family.h"

namespace phonemenet {

namespace family_faceformer_detail {

/// MSE of the deltas (teacher forcing, or the autoregressive rollout). Term: motion.
LossTerms loss(FaceFormer& model, const torch::Tensor& wave, const CorpusBatch& b) {
  const torch::Tensor pred = model->forward(wave, b.motion, b.subject, b.frame_lengths);
  LossTerms t;
  t.total = masked_mse(pred, b.motion, b.frame_lengths);
  t.terms = {{"motion", t.total.detach()}};
  return t;
}

TrainResult train(const ExperimentConfig& cfg, const TrainRunOptions& o, bool log_file) {
  SpeechStageStart s = start_speech_stage(cfg, o, log_file);
  TrainerOptions to = stage_trainer_options(cfg, o, cfg.train.stage("faceformer"), s.dir, s.device);
  to.run_info = s.info;
  FaceFormer model(faceformer_options(cfg.model, s.motion_dim, s.subjects));
  const std::string w2v = init_wav2vec2_frontend(*model->frontend, cfg.model.frontend_weights, o.stage);
  if (!w2v.empty()) to.run_info["wav2vec2_weights"] = w2v;
  model->to(s.device);
  SpeechTrainStage<FaceFormer> stage(o.stage, model, s.audio, &loss);
  Trainer trainer(stage, *s.train, s.val, to);
  return trainer.run();
}

std::shared_ptr<SpeechModel> load(const RunHeader& h, const torch::Device& device) {
  return loaded_speech_model(
      FaceFormer(faceformer_options(h.config.model, 3 * h.vertices, static_cast<int64_t>(h.subjects.size()))),
      h, device);
}

}  // namespace family_faceformer_detail

ModelFamily faceformer_family() {
  return speech_family("faceformer", &family_faceformer_detail::train, &family_faceformer_detail::load);
}

}  // namespace phonemenet
