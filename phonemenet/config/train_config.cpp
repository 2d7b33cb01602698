#include "phonemenet/config/train_config.h"

#include <cmath>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/registry.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

namespace train_config_detail {

std::vector<StageSection> builtin_sections() {
  std::vector<StageSection> t;
  {
    StageSection s{"vqvae", "stage 1: the VQ-VAE", {}, kStageLipWeight | kStageVqLoss, true};
    StageTrainConfig& c = s.defaults;  // CodeTalker's VOCASET recipe
    c.epochs = 200;
    c.optimizer = "adamw";
    c.lr = 1e-4;
    c.weight_decay = 0.01;
    c.schedule = "step";
    c.step_size = 20;
    c.step_gamma = 0.5;
    c.val_every = 10;
    t.push_back(s);
  }
  {
    StageSection s{
        "phonemenet", "stage 2: PhonemeNet", {}, kStageGenerates | kStageLipWeight | kStageFeedback, true};
    StageTrainConfig& c = s.defaults;  // paper §3.7, multi-subject
    c.epochs = 200;
    c.optimizer = "adam";
    c.lr = 1e-6;
    c.weight_decay = 0.0;
    c.schedule = "cosine";
    c.warmup_steps = 1000;
    c.clip = 1.0;
    c.val_every = 10;
    c.select = "generated_lve";  // generation is what stage 2 is for
    t.push_back(s);
  }
  StageTrainConfig baseline;  // both audio-driven baselines' reference: Adam 1e-4, no schedule, batch 1
  baseline.epochs = 100;
  baseline.optimizer = "adam";
  baseline.lr = 1e-4;
  baseline.schedule = "constant";
  baseline.val_every = 10;
  t.push_back({"faceformer", "FaceFormer (audio-driven baseline)", baseline, 0, true});
  t.push_back({"codetalker", "CodeTalker stage 2 (audio-driven baseline)", baseline, 0, true});
  {
    StageSection s{"encoder", "the text encoder's pretraining (pretrain encoder)", {}, 0, false};
    StageTrainConfig& c = s.defaults;
    c.epochs = 20;
    c.optimizer = "adam";
    c.lr = 1e-3;
    c.schedule = "cosine";
    c.warmup_steps = 200;
    c.min_lr = 1e-4;
    c.clip = 1.0;
    c.batch_size = 16;
    c.log_every = 20;
    t.push_back(s);
  }
  return t;
}

Registry<StageSection>& sections() {
  static Registry<StageSection> t(
      builtin_sections, [](const StageSection& s) { return s.name; }, "stage section");
  return t;
}

/// "vqvae, phonemenet, faceformer, codetalker": the sections an experiment's train: may have.
std::string train_section_names() {
  std::vector<std::string> names;
  for (const auto& s : sections().all())
    if (s.in_train) names.push_back(s.name);
  return join(names, ", ");
}

}  // namespace train_config_detail

const std::vector<StageSection>& stage_sections() {
  return train_config_detail::sections().all();
}

const StageSection* find_stage_section(const std::string& name) {
  return train_config_detail::sections().find(name);
}

void add_stage_section(const StageSection& section) {
  if (section.name.empty() ||
      section.name.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_") != std::string::npos)
    throw ConfigError("add_stage_section: " + quote(section.name) +
                      " is not a section name (lower-case letters, digits, _)");
  train_config_detail::sections().add(section);
}

void remove_stage_section(const std::string& name) {
  train_config_detail::sections().remove(name);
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
  const StageSection* section = find_stage_section(stage);
  const unsigned keys = section ? section->keys : 0;
  c.select_given = r.has("select");
  c.select = r.choice("select", c.select, {"loss", "generated_lve"});
  if (c.select == "generated_lve" && !(keys & kStageGenerates)) {
    std::vector<std::string> generating;
    for (const auto& s : stage_sections())
      if (s.keys & kStageGenerates) generating.push_back(s.name);
    r.fail("select", "'generated_lve' needs a stage that generates motion (" + join(generating, ", ") +
                         "); stage '" + stage + "' has no generation pass (use loss)");
  }
  if (keys & kStageLipWeight) {
    c.lip_weight = r.get<double>("lip_weight", c.lip_weight);
    if (!(c.lip_weight >= 1 && std::isfinite(c.lip_weight)))
      r.fail("lip_weight",
             "expected a finite number >= 1 (1 = every vertex alike), got " + std::to_string(c.lip_weight));
  }
  if (keys & kStageVqLoss) {
    c.recon_loss = r.choice("recon_loss", c.recon_loss, {"l1", "mse"});
    c.quant_loss_weight = r.get<double>("quant_loss_weight", c.quant_loss_weight);
    if (!(c.quant_loss_weight >= 0)) r.fail("quant_loss_weight", "expected >= 0");
  }
  if (keys & kStageFeedback) {
    c.feedback = r.choice("feedback", c.feedback, {"truth", "prefix"});
    c.scheduled_sampling = r.get<double>("scheduled_sampling", c.scheduled_sampling);
    if (!(c.scheduled_sampling >= 0 && c.scheduled_sampling <= 1))
      r.fail("scheduled_sampling", "expected a probability in [0, 1]");
  }
  r.finish();
  return c;
}

TrainConfig::TrainConfig() {
  for (const auto& s : stage_sections())
    if (s.in_train) stages[s.name] = s.defaults;
}

const StageTrainConfig& TrainConfig::stage(const std::string& name) const {
  const auto it = stages.find(name);
  if (it == stages.end())
    throw ConfigError("train." + name + ": no such stage section (" +
                      train_config_detail::train_section_names() + ")");
  return it->second;
}

StageTrainConfig& TrainConfig::stage(const std::string& name) {
  return const_cast<StageTrainConfig&>(static_cast<const TrainConfig&>(*this).stage(name));
}

TrainConfig train_config_from(ConfigReader& r) {
  TrainConfig c;
  c.workers = r.get<int>("workers", c.workers);
  if (c.workers < 0 || c.workers > 64) r.fail("workers", "expected 0..64");
  for (const auto& s : stage_sections()) {
    if (!s.in_train) continue;
    ConfigReader section = r.section(s.name);
    c.stages[s.name] = stage_train_config_from(section, s.defaults, s.name);
  }
  r.finish();
  return c;
}

std::vector<std::string> safe_resume_keys() {
  std::vector<std::string> keys;
  for (const auto& s : stage_sections())
    for (const char* k :
         {"epochs", "max_steps", "log_every", "val_every", "checkpoint_every", "checkpoint_steps"})
      keys.push_back("train." + s.name + "." + k);
  for (const char* k : {"train.workers", "run.threads", "run.device", "run.dist_backend",
                        "run.dist_timeout_s", "data.cache_dir", "run.dir"})
    keys.push_back(k);
  return keys;
}

}  // namespace phonemenet
