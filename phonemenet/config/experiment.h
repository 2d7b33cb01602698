#pragma once
/// The top-level experiment configuration shared by every command:
///
///   base: other.yaml        # optional include (core/config.h)
///   data:  {root, format, rig, fps, max_frames, ...}
///   model: {text_encoder, adapter, ...}   # each family -> its Options (modules/)
///   train: {...}
///   run:   {dir, seed, threads, device}
///
/// Every key is checked strictly; `resolved_yaml` holds the whole config with defaults
/// filled in, ready to be written next to a run's checkpoints.
#include <cstdint>
#include <string>
#include <vector>

#include "phonemenet/config/model_config.h"
#include "phonemenet/config/train_config.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/runtime.h"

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
  /// Explicit split (YAML or text). "auto": ROOT/splits.yaml when it exists, else split_ratios;
  /// "" or "ratios": split_ratios. A relative path is looked up under data.root, then beside the
  /// config file, then in the working directory (resolve_split_file, datasets/corpus_splits.h).
  std::string split_file = "auto";
  int64_t split_seed = 0;             ///< seed of the sentence -> split assignment
  bool skip_invalid = false;          ///< skip bad utterances (always reported) instead of failing
  int frame_tolerance = 3;            ///< frames the motion may differ from the alignment
  std::string cache_dir;              ///< prepared-corpus cache folder; "" = <run.dir>/cache
  double source_fps = 0;              ///< motion rate of mesh corpora; 0 = corpus.yaml / format default
  double timecode_fps = 0;            ///< Live Link Face timecode rate; 0 = corpus.yaml timecode_fps, else 60
  bool swap_jaw_mouth_lr = false;     ///< swap Jaw/Mouth Left/Right columns of LLF CSVs
  std::vector<std::string> subjects;  ///< only these subjects; empty = all
  // Repair policy for real captures (formats/llf_csv.h; every repair is counted and reported).
  bool strict = false;            ///< refuse tracking loss, dropped/duplicated frames, weights beyond 1e-3
  double weight_tolerance = 0.1;  ///< weights this far outside [0, 1] are clamped (counted); more is an error
  int max_gap_frames = 5;         ///< gaps up to this many samples (take rate) are interpolated
  /// Longer gaps: "split" the take into utterances where the alignment allows it (else the take is
  /// invalid), or "mask" (keep the take; the gap's frames are flagged in Sample::valid).
  std::string gap_policy = "split";
  /// Utterances without a TextGrid: "textgrid" (a missing TextGrid is a problem) or "auto" (aligned
  /// from their audio and transcript as `phonemenet align` does, text/align.h; the derived TextGrids
  /// are written to <cache folder>/alignments/ and counted in the summary).
  std::string alignments = "textgrid";
  /// data.alignments: auto refuses a transcript whose alignment cost exceeds this (AlignOptions::max_cost).
  double align_max_cost = 0.93;
  /// Not a key: where build_corpus writes derived TextGrids ("" = not written; prepare_corpus sets it).
  std::string alignment_dir;
  /// Not a key: the folder of the config file, for relative split_file paths ("" = none).
  std::string config_dir;
};

struct ExperimentConfig {
  DataConfig data;
  ModelConfig model;
  TrainConfig train;  ///< train: (and model.vqvae_run in train.vqvae_run)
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
