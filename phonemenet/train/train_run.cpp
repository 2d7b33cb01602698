#include "phonemenet/train/train_run.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <filesystem>
#include <memory>

#include "datasets/cache.h"
#include "datasets/corpus.h"
#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/weights.h"
#include "phonemenet/train/baseline_run.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/distributed.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/train/stages.h"

namespace phonemenet {

namespace train_run_detail {

nlohmann::json code_layout(const VqVaeOptions& o) {
  return {{"face_quan_num", o.face_quan_num()},
          {"code_dim", o.resolved_code_dim()},
          {"n_embed", o.n_embed()},
          {"hidden", o.hidden()}};
}

/// The stage-1 run must have been trained on the same vertices, rig and code layout.
void check_stage1_matches(const std::string& vq_dir, const nlohmann::json& vq_info,
                          const nlohmann::json& info, const VqVaeOptions& stage1,
                          const VqVaeOptions& wanted) {
  std::vector<std::string> problems;
  auto cmp = [&](const std::string& what, const nlohmann::json& a, const nlohmann::json& b) {
    if (a != b)
      problems.push_back(what + " " + a.dump() + " (stage-1 run) vs " + b.dump() + " (this config)");
  };
  cmp("vertices", vq_info.value("vertices", nlohmann::json()), info["vertices"]);
  cmp("rig", vq_info.value("rig", nlohmann::json()), info["rig"]);
  cmp("rig_vertices", vq_info.value("rig_vertices", nlohmann::json()), info["rig_vertices"]);
  cmp("code layout", code_layout(stage1), code_layout(wanted));
  if (!problems.empty()) {
    std::string msg = vq_dir + ": the stage-1 run does not fit this stage-2 config: ";
    for (size_t i = 0; i < problems.size(); ++i) msg += (i ? "; " : "") + problems[i];
    throw DataError(msg + " (model.vqvae_run)");
  }
}

}  // namespace train_run_detail

std::string stage_run_dir(const ExperimentConfig& cfg, const std::string& stage) {
  return (std::filesystem::path(cfg.run.dir) / stage).string();
}

std::string vqvae_run_dir(const ExperimentConfig& cfg) {
  return cfg.train.vqvae_run.empty() ? stage_run_dir(cfg, "vqvae") : cfg.train.vqvae_run;
}

TrainResult train_experiment(const ExperimentConfig& cfg, const TrainRunOptions& o, bool log_file) {
  namespace fs = std::filesystem;
  if (is_baseline_stage(o.stage)) return train_baseline_experiment(cfg, o, log_file);  // audio baselines
  const bool stage1 = o.stage == "vqvae";
  if (!stage1 && o.stage != "phonemenet")
    throw ConfigError("--stage: expected vqvae, phonemenet, faceformer or codetalker, got " + quote(o.stage));
  const StageTrainConfig& tc = stage1 ? cfg.train.vqvae : cfg.train.phonemenet;
  const std::string dir = stage_run_dir(cfg, o.stage);

  // Data parallel when the environment says so (torchrun, srun wrappers, `train --nproc`).
  std::shared_ptr<Collectives> dp;
  std::string device_name = cfg.run.device;
  if (const std::optional<DistEnv> env = dist_env_from_environment(); env && env->world > 1) {
    if (device_name == "cuda") device_name = "cuda:" + std::to_string(env->local_rank);
    DistOptions d;
    d.backend = cfg.run.dist_backend;
    d.timeout_s = cfg.run.dist_timeout_s;
    d.device = device_name;
    dp = connect_process_group(*env, d);
  }
  const bool main_rank = !dp || dp->rank() == 0;
  if (!main_rank && spdlog::get_level() < spdlog::level::warn) spdlog::set_level(spdlog::level::warn);
  const torch::Device device(device_name);

  // Stage 2 needs its stage-1 run: check that it exists before anything is written.
  std::string vq_dir;
  if (!stage1) {
    if (!cfg.model.use_vq_prior) {
      spdlog::info("phonemenet: use_vq_prior is false: no stage-1 run needed");
    } else {
      vq_dir = vqvae_run_dir(cfg);
      if (!fs::is_directory(vq_dir))
        throw DataError(vq_dir +
                        ": stage-1 run directory not found (train it with --stage vqvae, or set "
                        "model.vqvae_run)");
      vq_dir = resolve_stage_dir(vq_dir, "vqvae");
    }
  }

  auto rig = std::make_shared<const BlendshapeRig>(BlendshapeRig::load(cfg.data.rig));
  VertexLayout layout;
  if (cfg.data.format == "meshes") {
    layout.num_vertices = rig->num_vertices();
    layout.mask = rig->mask();
  }
  // One writer per run directory, taken before the cache or the log is touched.
  std::unique_ptr<RunDirLock> lock;
  if (main_rank) lock = lock_run_dir(dir, "train --stage " + o.stage);
  const std::string cache = corpus_cache_path(cfg.data, cfg.run.dir);
  if (!main_rank) dp->barrier();  // rank 0 prepares (or checks) the cache first, the others then read it
  PrepareResult prepared = prepare_corpus(cfg.data, cache, layout);
  if (!prepared.rebuilt_because.empty())
    spdlog::warn("the corpus cache failed its content check and was rebuilt: {}", prepared.rebuilt_because);
  if (dp && main_rank) dp->barrier();
  auto corpus = std::make_shared<const PreparedCorpus>(std::move(prepared.corpus));
  auto tokenizer = std::make_shared<const Tokenizer>(cfg.model.text_encoder.symbols);
  CorpusDataset train(corpus, Split::kTrain, rig, tokenizer);
  CorpusDataset val(corpus, Split::kVal, rig, tokenizer);
  if (train.size().value() == 0)
    throw DataError(cfg.data.root + ": zero training samples (" + std::to_string(corpus->samples.size()) +
                    " chunks in the corpus, none in the train split; check data.split_file / split_ratios / "
                    "subjects)");
  const int64_t motion_dim = train.motion_dim();
  const int64_t vertices = motion_dim / 3;

  nlohmann::json info = {
      {"git", o.git_revision},      {"vertices", vertices},
      {"motion_dim", motion_dim},   {"rig", cfg.data.rig},
      {"rig_name", rig->name()},    {"rig_vertices", rig->num_vertices()},
      {"fps", cfg.data.fps},        {"symbols", symbol_table_name(cfg.model.text_encoder.symbols)},
      {"data_root", cfg.data.root}, {"format", cfg.data.format}};
  nlohmann::json subjects = nlohmann::json::array();
  for (size_t i = 0; i < corpus->subjects.size(); ++i)
    subjects.push_back({{"id", i}, {"name", corpus->subjects[i]}});
  info["subjects"] = subjects;

  if (main_rank) fs::create_directories(dir);
  if (log_file && main_rank) add_log_file(dir + "/train.log");
  spdlog::info("train {}: {} -> {} ({} chunks, {} vertices, {} subjects)", o.stage, cfg.data.root, dir,
               corpus->samples.size(), vertices, corpus->subjects.size());

  TrainerOptions to;
  to.train = tc;
  to.dir = dir;
  to.config_yaml = cfg.resolved_yaml;
  to.device = device;
  to.seed = static_cast<uint64_t>(cfg.run.seed);
  to.resume = o.resume;
  to.progress = o.progress && main_rank;
  to.handle_signals = o.handle_signals;
  to.dir_locked = main_rank;
  to.collectives = dp;
  auto run = [&dp](Trainer& trainer) {
    if (dp) trainer.gradient_hook = [dp](const std::vector<torch::Tensor>& p) { dp->average_gradients(p); };
    return trainer.run();
  };

  if (stage1) {
    const VqVaeOptions vo = vqvae_options(cfg.model, vertices);
    info["code_layout"] = train_run_detail::code_layout(vo);
    to.run_info = info;
    VqVae model(vo);
    model->to(device);
    VqVaeStage stage(model, tc);
    Trainer trainer(stage, train, val, to);
    return run(trainer);
  }

  PhonemeNetOptions po =
      phonemenet_options(cfg.model, vertices, static_cast<int64_t>(corpus->subjects.size()));
  VqVae vq{nullptr};
  if (po.use_vq_prior()) {
    ExperimentConfig vq_cfg;
    nlohmann::json vq_info;
    vq = load_vqvae_run(vq_dir, &vq_cfg, &vq_info);
    train_run_detail::check_stage1_matches(vq_dir, vq_info, info, vq->options, po.vqvae);
    po.vqvae = vq->options;
    info["vqvae_run"] = vq_dir;
    info["vqvae_config"] = vq_cfg.resolved_yaml;
    info["code_layout"] = train_run_detail::code_layout(vq->options);
  }
  to.run_info = info;
  PhonemeNet net(po);
  const auto& te = cfg.model.text_encoder;
  if (!te.weights.empty()) {
    const SafetensorsFile f = read_safetensors(te.weights);
    load_named_tensors(*net->text_encoder, f.tensors, te.weights);
  }
  if (vq) net->load_vqvae(vq);
  net->to(device);
  PhonemeNetStage stage(net, tc, te.frozen);
  Trainer trainer(stage, train, val, to);
  return run(trainer);
}

}  // namespace phonemenet
