#pragma once
/// A trained PhonemeNet run as an evaluation Method (`phonemenet evaluate --run DIR`).
#include <memory>
#include <string>
#include <vector>

#include "evaluation/methods.h"
#include "phonemenet/config/experiment.h"

namespace phonemenet {

/// What a PhonemeNet run's method predicts (`evaluate --diagnose` adds the last two as extra rows).
enum class RunVariant {
  kGenerate,       ///< the model's own autoregressive inference (the run's row)
  kTeacherForced,  ///< one teacher-forced pass: the aligner sees the ground-truth previous frames
  kTrainFed,       ///< one pass on training's own feed (train.phonemenet.feedback: stage2_feed)
  kReconstruction  ///< the stage-1 VQ-VAE's reconstruction of the ground truth (the code space's bound)
};

struct RunMethodOptions {
  RunVariant variant = RunVariant::kGenerate;
  std::string device = "cpu";
  std::string checkpoint = "best";   ///< load_run's `which`: best | last | a file
  std::string latent = "posterior";  ///< GenerateOptions::latent for the K samples (posterior | prior | mean)
  double temperature = 1.0;
  /// The evaluated corpus (audio-driven baseline runs read the test utterances' speech through it and
  /// must have been trained on the same corpus and rig); data.frame_tolerance bounds audio/motion
  /// length disagreements.
  DataConfig data;
};

/// Loads the stage-2 run in `dir` (train/run_loader.h) and predicts each test utterance chunk by
/// chunk (the corpus chunks the model was trained on, ≤ data.max_frames; with TTS durations the
/// whole utterance in one pass), concatenating the chunks: deltas [K, T, D]. The method is named
/// after the run folder. Multi-subject runs condition on the utterance's subject (DataError when
/// the run's subject table does not contain it) and are stochastic (K samples); single-subject runs
/// are deterministic. DataError when the run's vertex count or rig differs from the evaluated corpus.
///
/// Variants (PhonemeNet runs only, alignment durations only; named "<run>/teacher_forced",
/// "<run>/train_fed" and "<run>/vq_recon", deterministic): kTeacherForced runs the forward pass on each
/// test chunk with the ground truth fed (a posterior latent sample), kTrainFed the same pass on the
/// input training fed it (train.phonemenet.feedback / scheduled_sampling: the prefix decodes of the
/// codes, drawn from a fixed seed; equal to teacher_forced for a run trained with teacher forcing),
/// and kReconstruction decodes the quantised stage-1 encoding of the ground truth; with kGenerate they
/// split a run's error into what the code space loses, what the aligner loses given the true past or
/// training's own input, and what autoregressive feedback adds. Runs with the VQ prior measure the code
/// accuracy of each row (Method::diagnostics: the share of frames x code slots whose quantized code is
/// the ground truth's code, per utterance and overall). ConfigError for a
/// baseline run, a run without the VQ prior (kReconstruction) or TTS durations.
///
/// Runs of a speech-driven family (FaceFormer, CodeTalker: train/family.h) are loaded by their family: each
/// test utterance is predicted in one autoregressive pass from its speech (the chunks' audio concatenated,
/// formats/audio_input.h) for seq.frames frames, conditioned on the utterance's subject; deterministic;
/// conditions() = the run's subjects. DataError when the run was trained on another corpus (data.root /
/// format) or rig than the evaluated one, or when a test utterance has no audio.
std::unique_ptr<Method> make_run_method(const std::string& dir, const EvalSpace& space,
                                        const RunMethodOptions& options = {});

/// The rows of `evaluate --run DIR`: the run's own row and, with `diagnose` and a PhonemeNet run,
/// its RUN/teacher_forced, RUN/train_fed and RUN/vq_recon rows (options.variant is ignored).
std::vector<std::unique_ptr<Method>> make_run_methods(const std::string& dir, const EvalSpace& space,
                                                      RunMethodOptions options, bool diagnose);

}  // namespace phonemenet
