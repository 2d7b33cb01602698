#include "phonemenet/core/experiment.h"

#include "phonemenet/core/errors.h"
#include "phonemenet/modules/duration_adapter.h"
#include "phonemenet/modules/text_encoder.h"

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
  c.skip_invalid = r.get<bool>("skip_invalid", c.skip_invalid);
  c.frame_tolerance = r.get<int>("frame_tolerance", c.frame_tolerance);
  if (c.frame_tolerance < 0)
    r.fail("frame_tolerance", "expected >= 0 frames, got " + std::to_string(c.frame_tolerance));
  c.cache_dir = r.get<std::string>("cache_dir", c.cache_dir);
  c.source_fps = r.get<double>("source_fps", c.source_fps);
  if (!(c.source_fps >= 0 && c.source_fps <= 1000))
    r.fail("source_fps", "expected 0 (from the corpus) or a rate in (0, 1000]");
  c.timecode_fps = r.get<double>("timecode_fps", c.timecode_fps);
  if (!(c.timecode_fps > 0 && c.timecode_fps <= 1000)) r.fail("timecode_fps", "expected a rate in (0, 1000]");
  c.swap_jaw_mouth_lr = r.get<bool>("swap_jaw_mouth_lr", c.swap_jaw_mouth_lr);
  c.subjects = r.get<std::vector<std::string>>("subjects", c.subjects);
  r.finish();
  return c;
}

RunConfig run_config_from(ConfigReader& r) {
  RunConfig c;
  c.dir = r.get<std::string>("dir", c.dir);
  if (c.dir.empty()) r.fail("dir", "must not be empty");
  c.seed = r.get<int64_t>("seed", c.seed);
  c.threads = r.get<int>("threads", c.threads);
  if (c.threads < 0 || c.threads > 1024)
    r.fail("threads", "expected 0 (all cores) or 1..1024, got " + std::to_string(c.threads));
  c.device = r.get<std::string>("device", c.device);
  const bool cuda = c.device == "cuda" || (c.device.rfind("cuda:", 0) == 0 && c.device.size() > 5 &&
                                           c.device.find_first_not_of("0123456789", 5) == std::string::npos);
  if (c.device != "cpu" && !cuda) r.fail("device", "expected cpu, cuda or cuda:N, got " + quote(c.device));
  r.finish();
  return c;
}

TextEncoderConfig text_encoder_config_from(ConfigReader& r) {
  TextEncoderConfig c;
  auto positive = [&r](const char* key, int value) {
    if (value < 1) r.fail(key, "expected a positive integer, got " + std::to_string(value));
  };
  c.d_model = r.get<int>("d_model", c.d_model);
  positive("d_model", c.d_model);
  if (c.d_model % 2 != 0) r.fail("d_model", "expected an even width, got " + std::to_string(c.d_model));
  c.layers = r.get<int>("layers", c.layers);
  positive("layers", c.layers);
  c.heads = r.get<int>("heads", c.heads);
  positive("heads", c.heads);
  if (c.d_model % c.heads != 0)
    r.fail("heads", std::to_string(c.heads) + " heads do not divide d_model " + std::to_string(c.d_model));
  c.ffn = r.get<int>("ffn", c.ffn);
  positive("ffn", c.ffn);
  c.kernels = r.get<std::vector<int>>("kernels", c.kernels);
  if (c.kernels.size() != 2 || c.kernels[0] < 1 || c.kernels[0] % 2 == 0 || c.kernels[1] < 1 ||
      c.kernels[1] % 2 == 0)
    r.fail("kernels", "expected two odd positive kernel sizes, e.g. [9, 1]");
  c.duration_kernel = r.get<int>("duration_kernel", c.duration_kernel);
  if (c.duration_kernel < 1 || c.duration_kernel % 2 == 0)
    r.fail("duration_kernel",
           "expected an odd positive kernel size, got " + std::to_string(c.duration_kernel));
  c.dropout = r.get<double>("dropout", c.dropout);
  if (!(c.dropout >= 0 && c.dropout < 1)) r.fail("dropout", "expected a probability in [0, 1)");
  c.duration_dropout = r.get<double>("duration_dropout", c.duration_dropout);
  if (!(c.duration_dropout >= 0 && c.duration_dropout < 1))
    r.fail("duration_dropout", "expected a probability in [0, 1)");
  c.weights = r.get<std::string>("weights", c.weights);
  c.frozen = r.get<bool>("frozen", !c.weights.empty());
  c.symbols = r.choice("symbols", c.symbols, {"speechbrain", "espnet"});
  r.finish();
  return c;
}

AdapterConfig adapter_config_from(ConfigReader& r) {
  AdapterConfig c;
  c.mode = r.choice("mode", c.mode, {"interpolate", "interpolate_center", "repeat"});
  r.finish();
  return c;
}

ModelConfig model_config_from(ConfigReader& r) {
  ModelConfig c;
  {
    ConfigReader s = r.section("text_encoder");
    c.text_encoder = text_encoder_config_from(s);
  }
  {
    ConfigReader s = r.section("adapter");
    c.adapter = adapter_config_from(s);
  }
  r.finish();
  return c;
}

TextEncoderOptions text_encoder_options(const TextEncoderConfig& c, int64_t vocab_size, int64_t padding_idx) {
  return TextEncoderOptions(vocab_size)
      .padding_idx(padding_idx)
      .d_model(c.d_model)
      .layers(c.layers)
      .heads(c.heads)
      .ffn_dim(c.ffn)
      .ffn_kernels({c.kernels.at(0), c.kernels.at(1)})
      .dropout(c.dropout)
      .duration_kernel(c.duration_kernel)
      .duration_dropout(c.duration_dropout);
}

DurationAdapterOptions duration_adapter_options(const AdapterConfig& c) {
  DurationAdapterOptions o;
  if (c.mode == "interpolate") return o.mode(AdapterMode::kInterpolate);
  if (c.mode == "interpolate_center") return o.mode(AdapterMode::kInterpolateCenter);
  if (c.mode == "repeat") return o.mode(AdapterMode::kRepeat);
  throw ConfigError("model.adapter.mode: expected interpolate|interpolate_center|repeat, got " +
                    quote(c.mode));
}

ExperimentConfig experiment_from_source(const ConfigSource& source) {
  ConfigReader root(source);
  ExperimentConfig cfg;
  cfg.source_file = source.main_file;
  {
    ConfigReader data = root.section("data");
    cfg.data = data_config_from(data);
  }
  {
    ConfigReader model = root.section("model");
    cfg.model = model_config_from(model);
  }
  {
    ConfigReader train = root.section("train");
    train.finish();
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
