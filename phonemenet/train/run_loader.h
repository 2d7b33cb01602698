#pragma once
/// Loading a finished run for inference and evaluation (`phonemenet synthesize`, `evaluate`).
///
///   LoadedRun run = load_run("runs/quickstart");          // or runs/quickstart/phonemenet
///   Tokenizer tok(run.symbols);
///   torch::NoGradGuard ng;
///   GenerateOutput g = run.model->generate(ids, phone_lengths, durations, subject, GenerateOptions());
///   // g.deltas [K, B, T, Vm*3] on the masked vertices of run.rig (add run.rig->template_ / neutral)
///
/// The stage-2 checkpoint holds the whole model (frozen text encoder and VQ-VAE included), so the
/// stage-2 folder alone is enough; the model is rebuilt from the stored resolved config and every
/// tensor's name and shape is checked before loading.
#include <nlohmann/json.hpp>

#include <memory>
#include <string>
#include <vector>

#include "datasets/rig.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/modules/phonemenet.h"
#include "phonemenet/modules/vqvae.h"
#include "phonemenet/text/tokenizer.h"

namespace phonemenet {

/// What every trained run has, whatever its family (train/family.h), read from its stage folder.
struct RunHeader {
  std::string dir;                           ///< the stage folder that was loaded
  std::string checkpoint;                    ///< the checkpoint file chosen (best | last | given)
  std::string family;                        ///< the family's name (= run.json `stage`)
  ExperimentConfig config;                   ///< config.yaml: the resolved config it was trained with
  nlohmann::json info;                       ///< run.json
  std::shared_ptr<const BlendshapeRig> rig;  ///< the rig the motion lives on (data.rig)
  std::vector<std::string> subjects;         ///< subject table: id = index (modulation's f_ID rows)
  int64_t vertices = 0;                      ///< masked vertices Vm (deltas are [.., Vm*3])
  int fps = 30;

  /// Row of a subject name; "" = 0. DataError listing the run's subjects for an unknown name.
  int64_t subject_row(const std::string& name) const;
  /// The sizes of the frozen stage-1 VQ-VAE inside the run (from run.json's vqvae_config, the
  /// resolved config it was built from). DataError when run.json has no vqvae_config.
  VqVaeOptions stage1_options() const;
};

/// Reads config.yaml, run.json and the rig of `stage_dir` and resolves `which` (resolve_checkpoint).
/// DataError naming the file for a missing or malformed one.
RunHeader read_run_header(const std::string& stage_dir, const std::string& which);

/// A PhonemeNet run (text-driven).
struct LoadedRun : RunHeader {
  PhonemeNet model{nullptr};                        ///< eval mode, on `device`
  SymbolTable symbols = SymbolTable::kSpeechBrain;  ///< the text encoder's token table
};

/// Loads a stage-2 run: `dir` is the stage folder or the run dir containing `phonemenet/`.
/// `which` = "best" (falls back to "last" when no validation ran) | "last" | a checkpoint file.
/// Throws DataError for a missing folder/checkpoint or a checkpoint that does not fit its config.
LoadedRun load_run(const std::string& dir, const std::string& device = "cpu",
                   const std::string& which = "best");

/// Loads a stage-1 run (stage folder or run dir containing `vqvae/`) into a VqVae (eval mode).
VqVae load_vqvae_run(const std::string& dir, ExperimentConfig* config = nullptr,
                     nlohmann::json* info = nullptr, const std::string& which = "best");

/// The stage folder inside `dir` for `stage` ("vqvae" | "phonemenet"): dir itself when it holds
/// run.json of that stage, else dir/<stage>. Throws DataError when neither exists.
std::string resolve_stage_dir(const std::string& dir, const std::string& stage);

/// checkpoints/best.pt when it exists and `which` is "best", else checkpoints/last.pt.
std::string resolve_checkpoint(const std::string& stage_dir, const std::string& which);

/// run.json's `stage` of the folder `dir`, "" when it has none or it does not parse.
std::string run_stage(const std::string& dir);

/// The JSON document in `path` (run.json, results.json, ...). DataError naming the file when it is
/// missing or not valid JSON.
nlohmann::json read_json_file(const std::string& path);

}  // namespace phonemenet
