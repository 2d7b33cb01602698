// The PhonemeNet family: stage 1 (the VQ-VAE, shared with CodeTalker) and stage 2 (text → motion).
// Its runs load through train/run_loader.h (load_run), since text drives them.
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <filesystem>
#include <memory>
#include <sstream>

#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/weights.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/distributed.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/train/stages.h"

namespace phonemenet {

namespace family_phonemenet_detail {

nlohmann::json code_layout(const VqVaeOptions& o) {
  return {{"face_quan_num", o.face_quan_num()},
          {"code_dim", o.resolved_code_dim()},
          {"n_embed", o.n_embed()},
          {"hidden", o.hidden()}};
}

/// The vertices of the generated validation LVE (train.phonemenet.select: generated_lve) and of
/// train.<stage>.lip_weight: the rig's `lips` region as indices into the dataset's rows of
/// `vertices` vertices (the masked list, or the full mesh), the layout evaluate uses. DataError
/// naming the setting that needs them, the rig and the way out when it has none.
std::vector<int64_t> lip_vertices(const BlendshapeRig& rig, int64_t vertices, const StageTrainConfig& tc,
                                  const std::string& stage) {
  const bool generated = tc.select == "generated_lve" && tc.lip_weight == 1;
  const std::string key = "train." + stage + ".";
  std::ostringstream w;
  w << tc.lip_weight;
  const std::string why =
      (generated ? key + "select: generated_lve measures" : key + "lip_weight " + w.str() + " weights") +
      " the lips of rig " + quote(rig.name()) + " (data.rig)";
  const std::string way_out =
      "; give the rig a `lips` region or set " + (generated ? key + "select: loss" : key + "lip_weight: 1");
  if (!rig.has_region("lips")) throw DataError(why + ", which has no `lips` region" + way_out);
  torch::Tensor lips;
  if (vertices == rig.num_masked_vertices())
    lips = rig.masked_region("lips");
  else if (vertices == rig.num_vertices())
    lips = rig.region("lips");
  else
    throw DataError(why + ": the corpus has " + std::to_string(vertices) + " vertices per frame, the rig " +
                    std::to_string(rig.num_vertices()) + " (" + std::to_string(rig.num_masked_vertices()) +
                    " masked); set data.rig to the corpus' rig");
  lips = lips.to(torch::kInt64).contiguous();
  std::vector<int64_t> out(lips.data_ptr<int64_t>(), lips.data_ptr<int64_t>() + lips.numel());
  if (out.empty()) throw DataError(why + ", whose `lips` region has no animated (masked) vertex" + way_out);
  return out;
}

/// Data parallel when the environment says so (torchrun, srun wrappers, `train --nproc`).
std::shared_ptr<Collectives> connect_from_environment(const ExperimentConfig& cfg, std::string& device_name) {
  const std::optional<DistEnv> env = dist_env_from_environment();
  if (!env || env->world <= 1) return nullptr;
  if (device_name == "cuda") device_name = "cuda:" + std::to_string(env->local_rank);
  DistOptions d;
  d.backend = cfg.run.dist_backend;
  d.timeout_s = cfg.run.dist_timeout_s;
  d.device = device_name;
  return connect_process_group(*env, d);
}

TrainResult train(const ExperimentConfig& cfg, const TrainRunOptions& o, bool log_file) {
  namespace fs = std::filesystem;
  const bool stage1 = o.stage == "vqvae";
  StageTrainConfig tc = stage1 ? cfg.train.stage("vqvae") : cfg.train.stage("phonemenet");
  const std::string dir = stage_run_dir(cfg, o.stage);

  std::string device_name = cfg.run.device;
  const std::shared_ptr<Collectives> dp = connect_from_environment(cfg, device_name);
  const bool main_rank = !dp || dp->rank() == 0;
  if (!main_rank && spdlog::get_level() < spdlog::level::warn) spdlog::set_level(spdlog::level::warn);
  const torch::Device device(device_name);

  // Stage 2 needs its stage 1 (a run or a converted file): checked before anything is written.
  std::string vq_src;
  if (stage1) {
    if (!cfg.model.vqvae.weights.empty())
      throw ConfigError("model.vqvae.weights is set (" + quote(cfg.model.vqvae.weights) +
                        "): that converted file is the stage 1, there is none to train (train --stage "
                        "phonemenet, or remove the key to train a stage 1)");
  } else if (cfg.model.use_vq_prior) {
    vq_src = locate_stage1(cfg, "PhonemeNet");
  } else {
    spdlog::info("phonemenet: use_vq_prior is false: no stage-1 run needed");
    if (!cfg.model.vqvae.weights.empty())
      spdlog::warn("phonemenet: model.vqvae.weights ({}) is not used: use_vq_prior is false",
                   cfg.model.vqvae.weights);
  }

  StageStart start = start_stage(cfg, o.stage, main_rank, dp.get());
  auto corpus = std::make_shared<const PreparedCorpus>(std::move(start.corpus));
  auto tokenizer = std::make_shared<const Tokenizer>(cfg.model.text_encoder.symbols);
  CorpusDataset train(corpus, Split::kTrain, start.rig, tokenizer);
  CorpusDataset val(corpus, Split::kVal, start.rig, tokenizer);
  if (train.size().value() == 0)
    throw DataError(cfg.data.root + ": zero training samples (" + std::to_string(corpus->samples.size()) +
                    " chunks in the corpus, none in the train split; check data.split_file / split_ratios / "
                    "subjects)");
  const int64_t motion_dim = train.motion_dim();
  const int64_t vertices = motion_dim / 3;
  nlohmann::json info = stage_run_info(cfg, o, *start.rig, corpus->subjects, motion_dim);
  info["symbols"] = symbol_table_name(cfg.model.text_encoder.symbols);
  // The lip weight's and stage 2's generated validation LVE's lips, checked before anything is written.
  std::vector<int64_t> lips;
  double lip_scale = 1.0;
  if (stage1 && tc.lip_weight > 1) lips = lip_vertices(*start.rig, vertices, tc, o.stage);
  if (!stage1 && (tc.select == "generated_lve" || tc.lip_weight > 1)) {
    try {
      lips = lip_vertices(*start.rig, vertices, tc, o.stage);
    } catch (const DataError& e) {
      // The default select alone falls back: without lips for these vertices there is no LVE to
      // pick best.pt by. A select the config gave, or a lip weight, needs them.
      if (tc.select_given || tc.lip_weight > 1) throw;
      spdlog::info(
          "train phonemenet: best.pt is chosen by the validation loss (select: loss), not the "
          "default generated LVE: {}",
          e.what());
      tc.select = "loss";
      info["select_fallback"] = e.what();
    }
  }
  if (!stage1 && !lips.empty()) {
    const double mm = start.rig->mm_per_unit();
    if (mm > 0) lip_scale = mm * mm;  // mm², as evaluate reports the LVE
    info["val_generated_lve_unit"] =
        mm > 0 ? "mm²" : (start.rig->units().empty() ? "rig units²" : start.rig->units() + "²");
  }

  if (main_rank) fs::create_directories(dir);
  if (log_file && main_rank) add_log_file(dir + "/train.log");
  spdlog::info("train {}: {} -> {} ({} chunks, {} vertices, {} subjects)", o.stage, cfg.data.root, dir,
               corpus->samples.size(), vertices, corpus->subjects.size());

  TrainerOptions to = stage_trainer_options(cfg, o, tc, dir, device);
  to.progress = o.progress && main_rank;
  to.dir_locked = main_rank;
  to.collectives = dp;
  auto run = [&dp](Trainer& trainer) {
    if (dp) trainer.gradient_hook = [dp](const std::vector<torch::Tensor>& p) { dp->average_gradients(p); };
    return trainer.run();
  };

  if (stage1) {
    const VqVaeOptions vo = vqvae_options(cfg.model, vertices);
    info["code_layout"] = code_layout(vo);
    to.run_info = info;
    VqVae model(vo);
    model->to(device);
    VqVaeStage stage(model, tc);
    if (!lips.empty()) stage.set_lip_vertices(lips);
    Trainer trainer(stage, train, val, to);
    return run(trainer);
  }

  PhonemeNetOptions po =
      phonemenet_options(cfg.model, vertices, static_cast<int64_t>(corpus->subjects.size()));
  VqVae vq{nullptr};
  if (po.use_vq_prior()) {
    const Stage1 s1 = load_stage1(cfg, vq_src, vertices);
    if (!s1.from_file)
      check_stage1_fits(vq_src, s1.info, info, code_layout(s1.model->options), code_layout(po.vqvae));
    vq = s1.model;
    po.vqvae = vq->options;
    info[s1.from_file ? "vqvae_weights" : "vqvae_run"] = vq_src;
    info["vqvae_config"] = s1.config_yaml;
    info["code_layout"] = code_layout(vq->options);
  }
  to.run_info = info;
  PhonemeNet net(po);
  const auto& te = cfg.model.text_encoder;
  const nlohmann::json te_info = load_text_encoder_weights(*net->text_encoder, te);
  if (!te_info.is_null()) info["text_encoder_weights"] = te_info;
  info["text_encoder_frozen"] = te.frozen;
  to.run_info = info;
  if (vq) net->load_vqvae(vq);
  net->to(device);
  PhonemeNetStage stage(net, tc, te.frozen);
  if (!lips.empty()) stage.set_lip_vertices(lips, lip_scale);
  Trainer trainer(stage, train, val, to);
  return run(trainer);
}

}  // namespace family_phonemenet_detail

namespace family_phonemenet_detail {

/// The PhonemeNet of a run (its header read into `run`): built from the config it was trained with
/// and the stage-1 sizes run.json keeps, the checkpoint loaded, eval mode, on `device`.
void load_text(LoadedRun& run, const torch::Device& device) {
  run.symbols = parse_symbol_table(run.info.value("symbols", std::string("speechbrain")));
  PhonemeNetOptions po =
      phonemenet_options(run.config.model, run.vertices, static_cast<int64_t>(run.subjects.size()));
  if (po.use_vq_prior()) po.vqvae = run.stage1_options();  // the stage-1 run's sizes, kept in run.json
  run.model = PhonemeNet(po);
  load_checkpoint(run.checkpoint, *run.model, nullptr);
  run.model->to(device);
  run.model->eval();
}

}  // namespace family_phonemenet_detail

ModelFamily phonemenet_family() {
  ModelFamily f;
  f.name = "phonemenet";
  f.input = FamilyInput::kText;
  f.stages = {"vqvae", "phonemenet"};
  f.train = &family_phonemenet_detail::train;
  f.load_text = &family_phonemenet_detail::load_text;
  return f;
}

}  // namespace phonemenet
