#include "phonemenet/train/run_loader.h"

#include <torch/torch.h>

#include <filesystem>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/train_run.h"

namespace phonemenet {

nlohmann::json read_json_file(const std::string& path) {
  try {
    return nlohmann::json::parse(read_file_bytes(path));
  } catch (const nlohmann::json::exception& e) {
    throw DataError(path + ": not valid JSON: " + e.what());
  }
}

namespace run_loader_detail {

ExperimentConfig read_config(const std::string& stage_dir) {
  const std::string path = stage_dir + "/config.yaml";
  const ConfigSource src = load_config_string(read_file_bytes(path), path, stage_dir);
  return experiment_from_source(src);
}

}  // namespace run_loader_detail

RunHeader read_run_header(const std::string& stage_dir, const std::string& which) {
  RunHeader h;
  h.dir = stage_dir;
  h.info = read_json_file(stage_dir + "/run.json");
  h.family = h.info.value("stage", std::string());
  h.config = run_loader_detail::read_config(stage_dir);
  try {
    h.vertices = h.info.at("vertices").get<int64_t>();
    h.fps = h.info.value("fps", 30);
    for (const auto& s : h.info.at("subjects")) h.subjects.push_back(s.at("name").get<std::string>());
    h.rig = std::make_shared<const BlendshapeRig>(BlendshapeRig::load(h.info.at("rig").get<std::string>()));
  } catch (const nlohmann::json::exception& e) {
    throw DataError(stage_dir + "/run.json: " + e.what() + " (vertices, subjects and rig are required)");
  }
  h.checkpoint = resolve_checkpoint(stage_dir, which);
  return h;
}

int64_t RunHeader::subject_row(const std::string& name) const {
  if (name.empty()) return 0;
  for (size_t i = 0; i < subjects.size(); ++i)
    if (subjects[i] == name) return static_cast<int64_t>(i);
  throw DataError(dir + ": subject " + quote(name) + " is not in the run's subject table (" +
                  join(subjects, ", ") + ")");
}

VqVaeOptions RunHeader::stage1_options() const {
  if (!info.contains("vqvae_config"))
    throw DataError(dir + "/run.json: no vqvae_config (the stage-1 config this run was trained with)");
  const ConfigSource src =
      load_config_string(info["vqvae_config"].get<std::string>(), dir + "/run.json:vqvae_config");
  return vqvae_options(experiment_from_source(src).model, vertices);
}

std::string run_stage(const std::string& dir) {
  const std::filesystem::path json = std::filesystem::path(dir) / "run.json";
  if (!std::filesystem::is_regular_file(json)) return "";
  try {
    return read_json_file(json.string()).value("stage", "");
  } catch (const std::exception&) {
    return "";
  }
}

std::string resolve_stage_dir(const std::string& dir, const std::string& stage) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(dir)) throw DataError(dir + ": run directory not found");
  if (run_stage(dir) == stage) return dir;
  const fs::path sub = fs::path(dir) / stage;
  if (run_stage(sub.string()) == stage) return sub.string();
  throw DataError(dir + ": no " + stage + " run here (expected " + dir + "/run.json or " + sub.string() +
                  "/run.json with stage '" + stage + "')");
}

std::string resolve_checkpoint(const std::string& stage_dir, const std::string& which) {
  namespace fs = std::filesystem;
  if (which != "best" && which != "last") {
    if (!fs::is_regular_file(which)) throw DataError(which + ": checkpoint not found");
    return which;
  }
  const std::string best = stage_dir + "/checkpoints/best.pt", last = stage_dir + "/checkpoints/last.pt";
  if (which == "best" && fs::is_regular_file(best)) return best;
  if (fs::is_regular_file(last)) return last;
  throw DataError(stage_dir + ": no checkpoint (checkpoints/last.pt missing)");
}

VqVae load_vqvae_run(const std::string& dir, ExperimentConfig* config, nlohmann::json* info,
                     const std::string& which) {
  const std::string sdir = resolve_stage_dir(dir, "vqvae");
  const nlohmann::json meta = read_json_file(sdir + "/run.json");
  const ExperimentConfig cfg = run_loader_detail::read_config(sdir);
  VqVae model(vqvae_options(cfg.model, meta.at("vertices").get<int64_t>()));
  load_checkpoint(resolve_checkpoint(sdir, which), *model, nullptr);
  model->eval();
  if (config) *config = cfg;
  if (info) *info = meta;
  return model;
}

LoadedRun load_run(const std::string& dir, const std::string& device, const std::string& which) {
  // The text family whose run this is, through the family registry's load_text slot, as
  // load_speech_run does for the speech families.
  const ModelFamily* f = text_family_of_run(dir);
  if (!f) throw DataError(dir + ": no text-driven model family can load runs (train/family.cpp)");
  LoadedRun run;
  static_cast<RunHeader&>(run) = read_run_header(resolve_stage_dir(dir, f->name), which);
  f->load_text(run, torch::Device(device));
  return run;
}

}  // namespace phonemenet
