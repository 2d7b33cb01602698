#include "phonemenet/config/experiment.h"

#include <filesystem>

#include "phonemenet/core/errors.h"

namespace phonemenet {

DataConfig data_config_from(ConfigReader& r) {
  DataConfig c;
  c.root = r.required<std::string>("root");
  c.format = r.choice("format", c.format, {"arkit", "beat", "meshes", "vocaset"});
  c.rig = r.get<std::string>("rig", c.rig);
  c.fps = r.get<int>("fps", c.fps);
  if (c.fps <= 0 || c.fps > 240) r.fail("fps", "expected 1..240, got " + std::to_string(c.fps));
  c.max_frames = r.get<int>("max_frames", c.max_frames);
  if (c.max_frames < 1)
    r.fail("max_frames", "expected a positive frame count, got " + std::to_string(c.max_frames));
  c.split_ratios = r.get<std::vector<double>>("split_ratios", c.split_ratios);
  {
    double sum = 0;
    bool ok = c.split_ratios.size() == 3;
    for (double v : c.split_ratios) {
      ok = ok && v >= 0 && v <= 1;
      sum += v;
    }
    if (!ok || sum < 0.999 || sum > 1.001)
      r.fail("split_ratios", "expected [train, val, test] fractions in [0, 1] summing to 1");
  }
  c.split_file = r.get<std::string>("split_file", c.split_file);
  c.split_seed = r.get<int64_t>("split_seed", c.split_seed);
  if (c.split_seed < 0)  // hashed as an unsigned number: a negative seed would wrap silently
    r.fail("split_seed", "expected a seed >= 0, got " + std::to_string(c.split_seed));
  c.skip_invalid = r.get<bool>("skip_invalid", c.skip_invalid);
  c.frame_tolerance = r.get<int>("frame_tolerance", c.frame_tolerance);
  if (c.frame_tolerance < 0)
    r.fail("frame_tolerance", "expected >= 0 frames, got " + std::to_string(c.frame_tolerance));
  c.cache_dir = r.get<std::string>("cache_dir", c.cache_dir);
  c.source_fps = r.get<double>("source_fps", c.source_fps);
  if (!(c.source_fps >= 0 && c.source_fps <= 1000))
    r.fail("source_fps", "expected 0 (from the corpus) or a rate in (0, 1000]");
  c.timecode_fps = r.get<double>("timecode_fps", c.timecode_fps);
  if (!(c.timecode_fps >= 0 && c.timecode_fps <= 1000))
    r.fail("timecode_fps", "expected 0 (corpus.yaml, else 60) or a rate in (0, 1000]");
  c.swap_jaw_mouth_lr = r.get<bool>("swap_jaw_mouth_lr", c.swap_jaw_mouth_lr);
  c.subjects = r.get<std::vector<std::string>>("subjects", c.subjects);
  c.strict = r.get<bool>("strict", c.strict);
  c.weight_tolerance = r.get<double>("weight_tolerance", c.weight_tolerance);
  if (!(c.weight_tolerance >= 0 && c.weight_tolerance <= 1))
    r.fail("weight_tolerance", "expected a tolerance in [0, 1]");
  c.max_gap_frames = r.get<int>("max_gap_frames", c.max_gap_frames);
  if (c.max_gap_frames < 0)
    r.fail("max_gap_frames", "expected >= 0 frames, got " + std::to_string(c.max_gap_frames));
  c.gap_policy = r.choice("gap_policy", c.gap_policy, {"split", "mask"});
  c.alignments = r.choice("alignments", c.alignments, {"textgrid", "auto"});
  c.align_max_cost = r.get<double>("align_max_cost", c.align_max_cost);
  if (!(c.align_max_cost >= 0)) r.fail("align_max_cost", "expected >= 0 (0 = never refuse)");
  r.finish();
  return c;
}

RunConfig run_config_from(ConfigReader& r) {
  RunConfig c;
  c.dir = r.get<std::string>("dir", c.dir);
  if (c.dir.empty()) r.fail("dir", "must not be empty");
  c.seed = r.get<int64_t>("seed", c.seed);
  if (c.seed < 0)  // torch takes an unsigned seed: a negative one would wrap to 2^64 - |seed| silently
    r.fail("seed", "expected a seed >= 0, got " + std::to_string(c.seed));
  c.threads = r.get<int>("threads", c.threads);
  if (c.threads < 0 || c.threads > 1024)
    r.fail("threads", "expected 0 (auto: the free cores) or 1..1024, got " + std::to_string(c.threads));
  c.device = r.get<std::string>("device", c.device);
  const bool cuda = c.device == "cuda" || (c.device.rfind("cuda:", 0) == 0 && c.device.size() > 5 &&
                                           c.device.find_first_not_of("0123456789", 5) == std::string::npos);
  if (c.device != "cpu" && !cuda) r.fail("device", "expected cpu, cuda or cuda:N, got " + quote(c.device));
  c.dist_backend = r.get<std::string>("dist_backend", c.dist_backend);
  if (c.dist_backend != "auto" && c.dist_backend != "gloo" && c.dist_backend != "nccl")
    r.fail("dist_backend", "expected gloo, nccl or auto, got " + quote(c.dist_backend));
  c.dist_timeout_s = r.get<double>("dist_timeout_s", c.dist_timeout_s);
  if (!(c.dist_timeout_s > 0) || c.dist_timeout_s > 86400)
    r.fail("dist_timeout_s", "expected seconds in (0, 86400], got " + std::to_string(c.dist_timeout_s));
  r.finish();
  return c;
}

ExperimentConfig experiment_from_source(const ConfigSource& source) {
  ConfigReader root(source);
  ExperimentConfig cfg;
  cfg.source_file = source.main_file;
  {
    ConfigReader data = root.section("data");
    cfg.data = data_config_from(data);
    if (!source.main_file.empty())
      cfg.data.config_dir = std::filesystem::absolute(source.main_file).parent_path().string();
  }
  {
    ConfigReader model = root.section("model");
    cfg.train.vqvae_run = model.get<std::string>("vqvae_run", "");  // stage 2: the stage-1 run
    cfg.model = model_config_from(model);
  }
  {
    ConfigReader train = root.section("train");
    const std::string vqvae_run = cfg.train.vqvae_run;
    cfg.train = train_config_from(train);
    cfg.train.vqvae_run = vqvae_run;
  }
  {
    ConfigReader run = root.section("run");
    cfg.run = run_config_from(run);
  }
  root.finish();
  cfg.resolved_yaml = emit_yaml(root.resolved());
  return cfg;
}

ExperimentConfig load_experiment(const std::string& path, const std::vector<std::string>& overrides) {
  ConfigSource src = load_config_file(path);
  for (const auto& o : overrides) apply_override(src, o);
  return experiment_from_source(src);
}

}  // namespace phonemenet
