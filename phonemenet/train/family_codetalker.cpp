// The CodeTalker family (speech → codes of the shared stage-1 VQ-VAE, modules/codetalker.h):
// `train --stage codetalker`, its runs. The frozen stage-1 VQ-VAE named by model.vqvae_run (the one
// PhonemeNet uses; default <run.dir>/vqvae) is kept inside its checkpoints: the folder is self-contained.
#include <torch/torch.h>

#include "phonemenet/config/baseline_config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/train/speech_family.h"

namespace phonemenet {

namespace family_codetalker_detail {

/// Motion MSE + reg_weight · feature regularisation. Terms: motion, reg.
LossTerms loss(CodeTalker& model, const torch::Tensor& wave, const CorpusBatch& b) {
  const CodeTalkerOutput out = model->forward(wave, b.motion, b.subject, b.frame_lengths);
  const CodeTalkerLosses l = codetalker_loss(out, b.motion, b.frame_lengths, model->options);
  LossTerms t;
  t.total = l.total;
  t.terms = {{"motion", l.motion.detach()}, {"reg", l.reg.detach()}};
  return t;
}

TrainResult train(const ExperimentConfig& cfg, const TrainRunOptions& o, bool log_file) {
  const std::string vq_src = locate_stage1(cfg, "CodeTalker");  // before anything is written
  SpeechStageStart s = start_speech_stage(cfg, o, log_file);
  const Stage1 s1 = load_stage1(cfg, vq_src, s.motion_dim / 3);
  if (!s1.from_file) check_stage1_fits(vq_src, s1.info, s.info);
  const VqVae& vq = s1.model;
  TrainerOptions to = stage_trainer_options(cfg, o, cfg.train.stage("codetalker"), s.dir, s.device);
  to.run_info = s.info;
  to.run_info[s1.from_file ? "vqvae_weights" : "vqvae_run"] = vq_src;
  to.run_info["vqvae_config"] = s1.config_yaml;
  CodeTalker model(codetalker_options(cfg.model, vq->options, s.subjects));
  const std::string w2v = init_wav2vec2_frontend(*model->frontend, cfg.model.frontend_weights, o.stage);
  if (!w2v.empty()) to.run_info["wav2vec2_weights"] = w2v;
  model->load_vqvae(vq);
  model->to(s.device);
  SpeechTrainStage<CodeTalker> stage(o.stage, model, s.audio, &loss);
  Trainer trainer(stage, *s.train, s.val, to);
  return trainer.run();
}

std::shared_ptr<SpeechModel> load(const RunHeader& h, const torch::Device& device) {
  return loaded_speech_model(CodeTalker(codetalker_options(h.config.model, h.stage1_options(),
                                                           static_cast<int64_t>(h.subjects.size()))),
                             h, device);
}

}  // namespace family_codetalker_detail

ModelFamily codetalker_family() {
  return speech_family("codetalker", &family_codetalker_detail::train, &family_codetalker_detail::load);
}

}  // namespace phonemenet
