#pragma once
/// The top-level experiment configuration shared by every command:
///
///   base: other.yaml        # optional include (core/config.h)
///   data:  {root, format, rig, fps, max_frames, ...}
///   model: {...}            # sections added by the model issues
///   train: {...}
///   run:   {dir, seed, threads, device}
///
/// Every key is checked strictly; `resolved_yaml` holds the whole config with defaults
/// filled in, ready to be written next to a run's checkpoints.
#include <cstdint>
#include <string>
#include <vector>

#include "phonemenet/core/config.h"

namespace phonemenet {

/// `data:` where the corpus is and how it is sampled.
struct DataConfig {
  std::string root;                ///< corpus directory (required)
  std::string format = "arkit";    ///< arkit | beat | meshes | vocaset
  std::string rig = "procedural";  ///< "procedural" or a rig folder / manifest
  int fps = 30;                    ///< model frame rate (frames per second)
  int max_frames = 150;            ///< chunk length limit in frames (150 = 5 s at 30 fps)
  // Corpus preparation (datasets/corpus.h, `phonemenet data prepare`; datasets/README.md).
  std::vector<double> split_ratios = {0.85, 0.075, 0.075};  ///< train/val/test share of sentences
  std::string split_file;             ///< explicit split (YAML or text); "" = split_ratios
  int64_t split_seed = 0;             ///< seed of the sentence -> split assignment
  bool skip_invalid = false;          ///< skip bad utterances (always reported) instead of failing
  int frame_tolerance = 3;            ///< frames the motion may differ from the alignment
  std::string cache_dir;              ///< prepared-corpus cache folder; "" = <run.dir>/cache
  double source_fps = 0;              ///< motion rate of mesh corpora; 0 = corpus.yaml / format default
  double timecode_fps = 60;           ///< Live Link Face timecode frame rate
  bool swap_jaw_mouth_lr = false;     ///< swap Jaw/Mouth Left/Right columns of LLF CSVs
  std::vector<std::string> subjects;  ///< only these subjects; empty = all
};

/// `run:` where outputs go and how the process runs.
struct RunConfig {
  std::string dir = "runs/default";  ///< run directory (checkpoints, logs, resolved config)
  int64_t seed = 0;                  ///< seeds torch and every generator derived from it
  int threads = 0;                   ///< intra-op threads; 0 = all hardware threads
  std::string device = "cpu";        ///< cpu | cuda | cuda:N
};

/// `model.text_encoder:` the FastSpeech 2 encoder + duration predictor (modules/text_encoder.h).
struct TextEncoderConfig {
  int d_model = 384;                    ///< width C (even; heads must divide it)
  int layers = 4;                       ///< FFT blocks
  int heads = 2;                        ///< attention heads
  int ffn = 1024;                       ///< hidden channels of the conv feed-forward network
  std::vector<int> kernels = {9, 1};    ///< FFN conv kernel sizes (two, odd)
  int duration_kernel = 3;              ///< duration predictor conv kernel (odd)
  double dropout = 0.2;                 ///< encoder dropout in [0, 1)
  double duration_dropout = 0.5;        ///< duration predictor dropout in [0, 1)
  std::string weights;                  ///< converted safetensors file (as given); "" = random init
  bool frozen = false;                  ///< no gradients, eval mode; default: true iff weights != ""
  std::string symbols = "speechbrain";  ///< token table: speechbrain (42) | espnet (78)
};

/// `model.adapter:` how phoneme features are stretched to frames (modules/duration_adapter.h).
struct AdapterConfig {
  std::string mode = "interpolate";  ///< interpolate | interpolate_center | repeat
};

/// `model:` every model section.
struct ModelConfig {
  TextEncoderConfig text_encoder;
  AdapterConfig adapter;
};

struct ExperimentConfig {
  DataConfig data;
  ModelConfig model;
  RunConfig run;
  std::string source_file;    ///< the file the user gave ("" when built from text)
  std::string resolved_yaml;  ///< every key with defaults filled in
};

/// Converts a (merged, overridden) source into an ExperimentConfig, strictly.
ExperimentConfig experiment_from_source(const ConfigSource& source);

/// load_config_file(path) + apply_override for each `key=value` + experiment_from_source.
ExperimentConfig load_experiment(const std::string& path, const std::vector<std::string>& overrides);

/// Section converters (exposed for tests and for commands that need only one section).
DataConfig data_config_from(ConfigReader& reader);
RunConfig run_config_from(ConfigReader& reader);
ModelConfig model_config_from(ConfigReader& reader);
TextEncoderConfig text_encoder_config_from(ConfigReader& reader);
AdapterConfig adapter_config_from(ConfigReader& reader);

/// Options-struct conversions (defined beside the parsers; the option types live in modules/).
/// `vocab_size` / `padding_idx` come from the symbol table (Tokenizer(table).size() / pad_id()).
struct TextEncoderOptions;
struct DurationAdapterOptions;
TextEncoderOptions text_encoder_options(const TextEncoderConfig& config, int64_t vocab_size,
                                        int64_t padding_idx);
DurationAdapterOptions duration_adapter_options(const AdapterConfig& config);

}  // namespace phonemenet
