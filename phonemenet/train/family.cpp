// The model-family registry and what every family's stages share (the start, the run facts, loading).
#include "phonemenet/train/family.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <filesystem>

#include "datasets/cache.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/registry.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/weights.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/distributed.h"
#include "phonemenet/train/run_loader.h"

namespace phonemenet {

// The families, in the order `--stage` lists their stages. A new family: its file
// (family_NAME.cpp) defines NAME_family(); declare it and add it to the list, and give each of its
// stages a section in config/train_config.cpp's table (its train.<stage> defaults and keys).
ModelFamily phonemenet_family();
ModelFamily faceformer_family();
ModelFamily codetalker_family();

namespace family_detail {

/// Every stage of `f` has a train.<stage> section and no other family trains it; ConfigError otherwise.
void check_family(const ModelFamily& f, const std::vector<ModelFamily>& others) {
  if (f.stages.empty() || f.stages.back() != f.name)
    throw ConfigError("model family " + quote(f.name) +
                      ": its last stage must be its name (it names its runs)");
  for (const std::string& stage : f.stages) {
    if (!find_stage_section(stage))
      throw ConfigError("model family " + quote(f.name) + ": stage " + quote(stage) + " has no train." +
                        stage + " section (config/train_config.cpp, add_stage_section)");
    for (const ModelFamily& g : others)
      for (const std::string& t : g.stages)
        if (t == stage)
          throw ConfigError("model family " + quote(f.name) + ": stage " + quote(stage) + " is " +
                            quote(g.name) + "'s already");
  }
}

std::vector<ModelFamily> builtin_families() {
  std::vector<ModelFamily> b;
  for (ModelFamily f : {phonemenet_family(), faceformer_family(), codetalker_family()}) {
    check_family(f, b);
    b.push_back(std::move(f));
  }
  return b;
}

Registry<ModelFamily>& families() {
  static Registry<ModelFamily> all(
      builtin_families, [](const ModelFamily& f) { return f.name; }, "model family");
  return all;
}

}  // namespace family_detail

const std::vector<ModelFamily>& model_families() {
  return family_detail::families().all();
}

void add_model_family(const ModelFamily& family) {
  family_detail::check_family(family, model_families());
  family_detail::families().add(family);
}

void remove_model_family(const std::string& name) {
  family_detail::families().remove(name);
}

std::string stage_run_dir(const ExperimentConfig& cfg, const std::string& stage) {
  return (std::filesystem::path(cfg.run.dir) / stage).string();
}

std::string vqvae_run_dir(const ExperimentConfig& cfg) {
  return cfg.train.vqvae_run.empty() ? stage_run_dir(cfg, "vqvae") : cfg.train.vqvae_run;
}

TrainResult train_experiment(const ExperimentConfig& cfg, const TrainRunOptions& options, bool log_file) {
  const ModelFamily& f = family_of_stage(options.stage);
  TORCH_CHECK(f.train, "model family ", f.name, " has no train function (train/family.cpp)");
  return f.train(cfg, options, log_file);
}

std::vector<std::string> training_stages() {
  std::vector<std::string> out;
  for (const ModelFamily& f : model_families()) out.insert(out.end(), f.stages.begin(), f.stages.end());
  return out;
}

const ModelFamily& family_of_stage(const std::string& stage) {
  for (const ModelFamily& f : model_families())
    for (const std::string& s : f.stages)
      if (s == stage) return f;
  throw ConfigError("--stage: expected " + join(training_stages(), ", ") + ", got " + quote(stage));
}

namespace family_detail {

/// The first family `keep` accepts whose run is `dir` itself, else the first whose final stage folder
/// is in `dir`; nullptr when there is none.
const ModelFamily* find_run_family(const std::string& dir, bool (*keep)(const ModelFamily&)) {
  const std::string own = run_stage(dir);
  for (const ModelFamily& f : model_families())
    if (keep(f) && own == f.name) return &f;
  for (const ModelFamily& f : model_families())
    if (keep(f) && run_stage((std::filesystem::path(dir) / f.name).string()) == f.name) return &f;
  return nullptr;
}

bool any_family(const ModelFamily&) {
  return true;
}

bool text_family_with_loader(const ModelFamily& f) {
  return f.input == FamilyInput::kText && f.load_text;
}

bool speech_family_with_loader(const ModelFamily& f) {
  return f.input == FamilyInput::kSpeech && f.load_speech;
}

}  // namespace family_detail

const ModelFamily* family_of_run(const std::string& dir) {
  return family_detail::find_run_family(dir, &family_detail::any_family);
}

const ModelFamily* text_family_of_run(const std::string& dir) {
  if (const ModelFamily* f = family_detail::find_run_family(dir, &family_detail::text_family_with_loader))
    return f;
  for (const ModelFamily& f : model_families())
    if (family_detail::text_family_with_loader(f)) return &f;
  return nullptr;
}

torch::Tensor LoadedSpeechRun::predict(const torch::Tensor& wave, int64_t frames, int64_t subject) const {
  TORCH_CHECK(wave.dim() == 1 && wave.size(0) >= 1, "predict: wave must be [S], got ", wave.sizes());
  torch::NoGradGuard ng;
  const torch::Tensor w = wave.to(device, torch::kFloat).unsqueeze(0);
  const torch::Tensor s = torch::tensor({subject}, torch::kInt64).to(device);
  return model->generate(w, frames, s)[0].to(torch::kCPU, torch::kFloat).contiguous();
}

LoadedSpeechRun load_speech_run(const std::string& dir, const std::string& device, const std::string& which) {
  // A run dir may also hold a PhonemeNet run (family_of_run would name that one).
  const ModelFamily* f = family_detail::find_run_family(dir, &family_detail::speech_family_with_loader);
  if (!f) {
    std::vector<std::string> names;
    for (const ModelFamily& g : model_families())
      if (g.input == FamilyInput::kSpeech) names.push_back(g.name);
    const ModelFamily* other = family_of_run(dir);
    throw DataError(dir + ": no speech-driven run here (run.json with stage " + join(names, " or ") +
                    ", in the folder or in DIR/<stage>)" +
                    (other ? "; it is a " + other->name + " run" : ""));
  }
  LoadedSpeechRun run;
  static_cast<RunHeader&>(run) = read_run_header(resolve_stage_dir(dir, f->name), which);
  run.device = torch::Device(device);
  run.model = f->load_speech(run, run.device);
  return run;
}

StageStart::StageStart() = default;
StageStart::StageStart(StageStart&&) noexcept = default;
StageStart& StageStart::operator=(StageStart&&) noexcept = default;
StageStart::~StageStart() = default;

StageStart start_stage(const ExperimentConfig& cfg, const std::string& stage, bool main_rank,
                       Collectives* dp) {
  StageStart s;
  s.rig = std::make_shared<const BlendshapeRig>(BlendshapeRig::load(cfg.data.rig));
  VertexLayout layout;
  if (cfg.data.format == "meshes") {
    layout.num_vertices = s.rig->num_vertices();
    layout.mask = s.rig->mask();
  }
  // One writer per run directory, taken before the cache or the log is touched.
  if (main_rank) s.lock = lock_run_dir(stage_run_dir(cfg, stage), "train --stage " + stage);
  const std::string cache = corpus_cache_path(cfg.data, cfg.run.dir);
  if (dp && !main_rank)
    dp->barrier();  // rank 0 prepares (or checks) the cache first, the others then read it
  PrepareResult prepared = prepare_corpus(cfg.data, cache, layout);
  if (!prepared.rebuilt_because.empty())
    spdlog::warn("the corpus cache failed its content check and was rebuilt: {}", prepared.rebuilt_because);
  if (dp && main_rank) dp->barrier();
  s.corpus = std::move(prepared.corpus);
  return s;
}

std::string require_stage1_run(const ExperimentConfig& cfg, const std::string& who) {
  const std::string dir = vqvae_run_dir(cfg);
  if (!std::filesystem::is_directory(dir))
    throw DataError(dir + ": stage-1 run directory not found (" + who +
                    " uses the stage-1 VQ-VAE: train it with --stage vqvae, or set model.vqvae_run)");
  return resolve_stage_dir(dir, "vqvae");
}

std::string locate_stage1(const ExperimentConfig& cfg, const std::string& who) {
  const std::string& file = cfg.model.vqvae.weights;
  if (file.empty()) return require_stage1_run(cfg, who);
  if (!cfg.train.vqvae_run.empty())
    throw ConfigError("model.vqvae.weights (" + quote(file) + ") and model.vqvae_run (" +
                      quote(cfg.train.vqvae_run) + ") are both set: " + who + " takes one stage 1");
  if (!std::filesystem::is_regular_file(file))
    throw ConfigError("model.vqvae.weights: file not found: " + quote(file) +
                      " (convert a CodeTalker stage-1 checkpoint with scripts/convert_codetalker.py)");
  return file;
}

Stage1 load_stage1(const ExperimentConfig& cfg, const std::string& located, int64_t vertices) {
  Stage1 s;
  s.source = located;
  if (cfg.model.vqvae.weights.empty()) {
    ExperimentConfig vq_cfg;
    s.model = load_vqvae_run(located, &vq_cfg, &s.info);
    s.config_yaml = vq_cfg.resolved_yaml;
    // Stage 2 takes stage 1's decoder as it was trained; asking for a causal one it lacks is an error,
    // not a setting to drop.
    if (cfg.model.vqvae.options.causal() && !s.model->options.causal())
      throw ConfigError("model.vqvae.causal: true, but the stage-1 run " + located +
                        " was trained with the paper's (non-causal) decoder; train stage 1 with "
                        "model.vqvae.causal: true");
    return s;
  }
  s.from_file = true;
  if (cfg.model.vqvae.options.causal())
    throw ConfigError("model.vqvae.causal: true, but model.vqvae.weights " + located +
                      " is a stage 1 trained elsewhere (CodeTalker's decoder is not causal); train stage 1 "
                      "here with model.vqvae.causal: true");
  const SafetensorsFile f = read_safetensors(located);
  const VqVaeOptions o = vqvae_options(cfg.model, vertices);
  const auto source = f.metadata.find("source");
  if (source != f.metadata.end() && source->second == "codetalker.stage1" && !o.codetalker_compat())
    throw ConfigError("model.vqvae.codetalker_compat: " + located +
                      " is a converted CodeTalker stage-1 checkpoint: set codetalker_compat: true and the "
                      "sizes scripts/convert_codetalker.py printed");
  if (const torch::Tensor* in = f.find("encoder.vertice_mapping.0.weight");
      in != nullptr && in->dim() == 2 && in->size(1) != 3 * vertices)
    throw DataError(located + ": the stage 1 models " + std::to_string(in->size(1) / 3) +
                    " vertices (encoder.vertice_mapping.0.weight [" + std::to_string(in->size(0)) + ", " +
                    std::to_string(in->size(1)) + "]), the corpus has " + std::to_string(vertices) +
                    " (another rig, mesh or mask: data.rig, data.format)");
  s.model = VqVae(o);
  load_named_tensors(*s.model, f.tensors, located);
  s.model->eval();
  s.config_yaml = cfg.resolved_yaml;
  return s;
}

nlohmann::json load_text_encoder_weights(TextEncoderImpl& encoder, const TextEncoderSection& te) {
  if (!te.weights.empty()) {
    if (!std::filesystem::is_regular_file(te.weights))
      throw ConfigError("model.text_encoder.weights: file not found: " + quote(te.weights) +
                        " (make one with `phonemenet pretrain encoder`, or convert SpeechBrain's with "
                        "scripts/convert_speechbrain_fastspeech2.py)");
  }
  nlohmann::json info;
  if (!te.weights.empty()) {
    const std::string bytes = read_file_bytes(te.weights);
    const SafetensorsFile f = parse_safetensors(bytes, te.weights);
    const auto sym = f.metadata.find("symbols");
    if (sym != f.metadata.end() && sym->second != symbol_table_name(te.symbols))
      throw ConfigError("model.text_encoder.weights: " + te.weights + " was made for the " +
                        quote(sym->second) + " symbol table, model.text_encoder.symbols is " +
                        quote(symbol_table_name(te.symbols)));
    try {
      load_named_tensors(encoder, f.tensors, te.weights);
    } catch (const DataError& e) {
      std::string sizes;
      for (const char* k : {"d_model", "layers", "heads", "ffn"})
        if (const auto it = f.metadata.find(k); it != f.metadata.end())
          sizes += std::string(sizes.empty() ? "" : ", ") + k + " " + it->second;
      throw DataError(std::string(e.what()) + (sizes.empty() ? "" : " (the file's encoder: " + sizes + ")") +
                      "; model.text_encoder has d_model " + std::to_string(encoder.options.d_model()) +
                      ", layers " + std::to_string(encoder.options.layers()) + ", heads " +
                      std::to_string(encoder.options.heads()) + ", ffn " +
                      std::to_string(encoder.options.ffn_dim()));
    }
    nlohmann::json meta = nlohmann::json::object();
    for (const auto& [k, v] : f.metadata) meta[k] = v;
    info = {{"file", te.weights}, {"checksum", hex64(fnv1a_64(bytes))}, {"metadata", meta}};
    spdlog::info("text encoder: weights {} ({} tensors, checksum {}){}", te.weights, f.tensors.size(),
                 info["checksum"].get<std::string>(), te.frozen ? ", frozen" : ", fine-tuned");
  }
  // Frozen only: an unfrozen encoder keeps what its owner froze (PhonemeNet's duration predictor).
  if (te.frozen) encoder.set_frozen(true);
  return info;
}

nlohmann::json stage_run_info(const ExperimentConfig& cfg, const TrainRunOptions& o, const BlendshapeRig& rig,
                              const std::vector<std::string>& subjects, int64_t motion_dim) {
  nlohmann::json info = {
      {"git", o.git_revision}, {"vertices", motion_dim / 3}, {"motion_dim", motion_dim},
      {"rig", cfg.data.rig},   {"rig_name", rig.name()},     {"rig_vertices", rig.num_vertices()},
      {"fps", cfg.data.fps},   {"data_root", cfg.data.root}, {"format", cfg.data.format}};
  nlohmann::json table = nlohmann::json::array();
  for (size_t i = 0; i < subjects.size(); ++i) table.push_back({{"id", i}, {"name", subjects[i]}});
  info["subjects"] = table;
  return info;
}

void check_stage1_fits(const std::string& vq_dir, const nlohmann::json& vq_info, const nlohmann::json& info,
                       const nlohmann::json& vq_layout, const nlohmann::json& wanted_layout) {
  std::vector<std::string> problems;
  auto cmp = [&](const std::string& what, const nlohmann::json& a, const nlohmann::json& b) {
    if (a != b)
      problems.push_back(what + " " + a.dump() + " (stage-1 run) vs " + b.dump() + " (this config)");
  };
  for (const char* key : {"vertices", "rig"})
    cmp(key, vq_info.value(key, nlohmann::json()), info.value(key, nlohmann::json()));
  // Every stage-1 run written by this trainer records the rig's vertex count; older ones may not.
  if (vq_info.contains("rig_vertices"))
    cmp("rig_vertices", vq_info["rig_vertices"], info.value("rig_vertices", nlohmann::json()));
  cmp("code layout", vq_layout, wanted_layout);
  if (!problems.empty())
    throw DataError(vq_dir + ": the stage-1 run does not fit this config: " + join(problems, "; ") +
                    " (model.vqvae_run)");
}

TrainerOptions stage_trainer_options(const ExperimentConfig& cfg, const TrainRunOptions& o,
                                     const StageTrainConfig& train, const std::string& dir,
                                     const torch::Device& device) {
  TrainerOptions to;
  to.train = train;
  to.dir = dir;
  to.config_yaml = cfg.resolved_yaml;
  to.device = device;
  to.seed = static_cast<uint64_t>(cfg.run.seed);
  to.resume = o.resume;
  to.progress = o.progress;
  to.handle_signals = o.handle_signals;
  to.dir_locked = true;
  return to;
}

}  // namespace phonemenet
