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
};

/// `run:` where outputs go and how the process runs.
struct RunConfig {
  std::string dir = "runs/default";  ///< run directory (checkpoints, logs, resolved config)
  int64_t seed = 0;                  ///< seeds torch and every generator derived from it
  int threads = 0;                   ///< intra-op threads; 0 = all hardware threads
  std::string device = "cpu";        ///< cpu | cuda | cuda:N
};

struct ExperimentConfig {
  DataConfig data;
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

}  // namespace phonemenet
