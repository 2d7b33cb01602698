#include "phonemenet/config/train_config.h"

#include <cmath>

#include "phonemenet/core/errors.h"

namespace phonemenet {

StageTrainConfig default_vqvae_train_config() {
  StageTrainConfig c;
  c.epochs = 200;
  c.optimizer = "adamw";
  c.lr = 1e-4;
  c.weight_decay = 0.01;
  c.schedule = "step";
  c.step_size = 20;
  c.step_gamma = 0.5;
  c.val_every = 10;
  return c;
}

StageTrainConfig default_phonemenet_train_config() {
  StageTrainConfig c;
  c.epochs = 200;
  c.optimizer = "adam";
  c.lr = 1e-6;
  c.weight_decay = 0.0;
  c.schedule = "cosine";
  c.warmup_steps = 1000;
  c.clip = 1.0;
  c.val_every = 10;
  c.select = "generated_lve";  // generation is what stage 2 is for
  return c;
}

StageTrainConfig stage_train_config_from(ConfigReader& r, const StageTrainConfig& d,
                                         const std::string& stage) {
  StageTrainConfig c = d;
  auto positive = [&r](const std::string& key, int64_t v, int64_t lo) {
    if (v < lo) r.fail(key, "expected an integer >= " + std::to_string(lo) + ", got " + std::to_string(v));
  };
  c.epochs = r.get<int>("epochs", c.epochs);
  positive("epochs", c.epochs, 1);
  c.optimizer = r.choice("optimizer", c.optimizer, {"adam", "adamw"});
  c.lr = r.get<double>("lr", c.lr);
  if (!(c.lr > 0 && c.lr < 10))
    r.fail("lr", "expected a learning rate in (0, 10), got " + std::to_string(c.lr));
  c.weight_decay = r.get<double>("weight_decay", c.weight_decay);
  if (!(c.weight_decay >= 0 && c.weight_decay < 1)) r.fail("weight_decay", "expected a value in [0, 1)");
  c.betas = r.get<std::vector<double>>("betas", c.betas);
  if (c.betas.size() != 2 || !(c.betas[0] >= 0 && c.betas[0] < 1) || !(c.betas[1] >= 0 && c.betas[1] < 1))
    r.fail("betas", "expected [beta1, beta2] in [0, 1)");
  c.eps = r.get<double>("eps", c.eps);
  if (!(c.eps > 0)) r.fail("eps", "expected a positive epsilon");
  c.schedule = r.choice("schedule", c.schedule, {"constant", "step", "cosine"});
  c.warmup_steps = r.get<int64_t>("warmup_steps", c.warmup_steps);
  positive("warmup_steps", c.warmup_steps, 0);
  c.step_size = r.get<int>("step_size", c.step_size);
  positive("step_size", c.step_size, 1);
  c.step_gamma = r.get<double>("step_gamma", c.step_gamma);
  if (!(c.step_gamma > 0 && c.step_gamma <= 1)) r.fail("step_gamma", "expected a factor in (0, 1]");
  c.min_lr = r.get<double>("min_lr", c.min_lr);
  if (!(c.min_lr >= 0 && c.min_lr <= c.lr)) r.fail("min_lr", "expected a value in [0, lr]");
  c.clip = r.get<double>("clip", c.clip);
  if (!(c.clip >= 0 && std::isfinite(c.clip))) r.fail("clip", "expected 0 (off) or a positive norm");
  c.batch_size = r.get<int>("batch_size", c.batch_size);
  positive("batch_size", c.batch_size, 1);
  c.shuffle = r.get<bool>("shuffle", c.shuffle);
  c.val_every = r.get<int>("val_every", c.val_every);
  positive("val_every", c.val_every, 1);
  c.checkpoint_every = r.get<int>("checkpoint_every", c.checkpoint_every);
  positive("checkpoint_every", c.checkpoint_every, 0);
  c.checkpoint_steps = r.get<int>("checkpoint_steps", c.checkpoint_steps);
  positive("checkpoint_steps", c.checkpoint_steps, 0);
  c.log_every = r.get<int>("log_every", c.log_every);
  positive("log_every", c.log_every, 1);
  c.max_steps = r.get<int64_t>("max_steps", c.max_steps);
  positive("max_steps", c.max_steps, 0);
  c.select_given = r.has("select");
  c.select = r.choice("select", c.select, {"loss", "generated_lve"});
  if (c.select == "generated_lve" && stage != "phonemenet")
    r.fail("select", "'generated_lve' needs a stage that generates motion (phonemenet); stage '" + stage +
                         "' has no generation pass (use loss)");
  if (stage == "vqvae" || stage == "phonemenet") {
    c.lip_weight = r.get<double>("lip_weight", c.lip_weight);
    if (!(c.lip_weight >= 1 && std::isfinite(c.lip_weight)))
      r.fail("lip_weight",
             "expected a finite number >= 1 (1 = every vertex alike), got " + std::to_string(c.lip_weight));
  }
  if (stage == "vqvae") {
    c.recon_loss = r.choice("recon_loss", c.recon_loss, {"l1", "mse"});
    c.quant_loss_weight = r.get<double>("quant_loss_weight", c.quant_loss_weight);
    if (!(c.quant_loss_weight >= 0)) r.fail("quant_loss_weight", "expected >= 0");
  }
  if (stage == "phonemenet") {
    c.feedback = r.choice("feedback", c.feedback, {"truth", "prefix"});
    c.scheduled_sampling = r.get<double>("scheduled_sampling", c.scheduled_sampling);
    if (!(c.scheduled_sampling >= 0 && c.scheduled_sampling <= 1))
      r.fail("scheduled_sampling", "expected a probability in [0, 1]");
  }
  r.finish();
  return c;
}

const StageTrainConfig& TrainConfig::stage(const std::string& name) const {
  if (name == "vqvae") return vqvae;
  if (name == "phonemenet") return phonemenet;
  if (name == "faceformer") return faceformer;
  if (name == "codetalker") return codetalker;
  throw ConfigError("train." + name + ": no such stage section (vqvae, phonemenet, faceformer, codetalker)");
}

StageTrainConfig default_baseline_train_config() {
  StageTrainConfig c;
  c.epochs = 100;
  c.optimizer = "adam";
  c.lr = 1e-4;
  c.schedule = "constant";
  c.val_every = 10;
  return c;
}

TrainConfig train_config_from(ConfigReader& r) {
  TrainConfig c;
  c.workers = r.get<int>("workers", c.workers);
  if (c.workers < 0 || c.workers > 64) r.fail("workers", "expected 0..64");
  {
    ConfigReader s = r.section("vqvae");
    c.vqvae = stage_train_config_from(s, default_vqvae_train_config(), "vqvae");
  }
  {
    ConfigReader s = r.section("phonemenet");
    c.phonemenet = stage_train_config_from(s, default_phonemenet_train_config(), "phonemenet");
  }
  {
    ConfigReader s = r.section("faceformer");
    c.faceformer = stage_train_config_from(s, default_baseline_train_config(), "faceformer");
  }
  {
    ConfigReader s = r.section("codetalker");
    c.codetalker = stage_train_config_from(s, default_baseline_train_config(), "codetalker");
  }
  r.finish();
  return c;
}

const std::vector<std::string>& safe_resume_keys() {
  static const std::vector<std::string> keys = {"train.encoder.epochs",  // pretrain encoder
                                                "train.encoder.max_steps",
                                                "train.encoder.log_every",
                                                "train.encoder.val_every",
                                                "train.encoder.checkpoint_every",
                                                "train.encoder.checkpoint_steps",
                                                "train.vqvae.epochs",
                                                "train.vqvae.max_steps",
                                                "train.vqvae.log_every",
                                                "train.vqvae.val_every",
                                                "train.vqvae.checkpoint_every",
                                                "train.vqvae.checkpoint_steps",
                                                "train.phonemenet.epochs",
                                                "train.phonemenet.max_steps",
                                                "train.phonemenet.log_every",
                                                "train.phonemenet.val_every",
                                                "train.phonemenet.checkpoint_every",
                                                "train.phonemenet.checkpoint_steps",
                                                "train.faceformer.epochs",
                                                "train.faceformer.max_steps",
                                                "train.faceformer.log_every",
                                                "train.faceformer.val_every",
                                                "train.faceformer.checkpoint_every",
                                                "train.faceformer.checkpoint_steps",
                                                "train.codetalker.epochs",
                                                "train.codetalker.max_steps",
                                                "train.codetalker.log_every",
                                                "train.codetalker.val_every",
                                                "train.codetalker.checkpoint_every",
                                                "train.codetalker.checkpoint_steps",
                                                "train.workers",
                                                "run.threads",
                                                "run.device",
                                                "run.dist_backend",
                                                "run.dist_timeout_s",
                                                "data.cache_dir",
                                                "run.dir"};
  return keys;
}

}  // namespace phonemenet
