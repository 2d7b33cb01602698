#pragma once
/// Text -> facial animation with a trained run (`phonemenet synthesize`).
///
///   LoadedRun run = load_run("runs/quickstart");
///   SynthesisResult r = synthesize_text(run, "Bob met Pam.", SynthesisOptions().subject("S01"));
///   // r.deltas [K, T, Vm*3] on the masked vertices of run.rig; r.timing = the phones and frames
///
/// Pipeline: flite G2P + durations (frames at the run's fps) -> tokens of the run's symbol table ->
/// text encoder -> duration adapter -> modulation (K samples, batched) -> autoregressive aligner
/// with its KV cache -> VQ decoder.
///
/// Long texts: an utterance longer than `max_frames` is split at word boundaries (preferring
/// pauses) into pieces of at most `max_frames` frames. Each piece is generated with `overlap_words`
/// extra words of context on its left; the overlapping frames of the two generations are cross-faded
/// linearly (weight of the new piece rising from 0 to 1 over the overlap), then the piece continues
/// alone. Frames are never duplicated or dropped: the output has exactly Σ durations frames.
#include <nlohmann/json.hpp>
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "phonemenet/export/exporters.h"
#include "phonemenet/modules/modulation.h"
#include "phonemenet/modules/phonemenet.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/run_loader.h"

namespace phonemenet {

struct SynthesisOptions {
  /// Subject name (multi-subject runs; "" = the first subject of the run's table).
  TORCH_ARG(std::string, subject) = "";
  /// K stochastic samples (batched through the model in one pass).
  TORCH_ARG(int64_t, samples) = 1;
  /// Seed of torch's generator for the latent samples.
  TORCH_ARG(uint64_t, seed) = 0;
  /// posterior (paper) | prior | mean, and the sampling temperature.
  TORCH_ARG(LatentMode, latent) = LatentMode::kPosterior;
  TORCH_ARG(double, temperature) = 1.0;
  /// Speaking rate for flite's durations (> 1 faster).
  TORCH_ARG(double, speaking_rate) = 1.0;
  /// Longest piece generated in one pass (frames); 0 = the model's data.max_frames.
  TORCH_ARG(int64_t, max_frames) = 0;
  /// Longest text of one utterance, in characters (about 2 minutes of speech at 2000): longer texts
  /// are refused before any work, naming the length (split them into lines: --text-file). 0 = none.
  TORCH_ARG(int64_t, max_characters) = 2000;
  /// Words of left context a piece re-generates and cross-fades with the previous one.
  TORCH_ARG(int64_t, overlap_words) = 2;
  /// exact (default: the autoregressive loop's frames) | fast (approximate, see GenerateMode).
  TORCH_ARG(GenerateMode, mode) = GenerateMode::kExact;
  /// Fast mode: sweeps per chunk and frames per chunk (GenerateOptions).
  TORCH_ARG(int64_t, fast_sweeps) = 2;
  TORCH_ARG(int64_t, fast_chunk) = 50;
  /// Runs with a causal VQ decoder, exact mode, text within max_frames (one piece): each frame's
  /// deltas [1, Vm*3] as soon as it is made (GenerateOptions::on_frame). Otherwise not called
  /// (SynthesisResult::streamed false).
  TORCH_ARG(FrameCallback, on_frame) = nullptr;
  /// Called once with the text's phone timing at the run's fps, after G2P and before generation.
  TORCH_ARG(std::function<void(const G2pResult&)>, on_timing) = nullptr;
};

struct SynthesisResult {
  G2pResult timing;       ///< phones, words, frames (sum = T) at the run's fps
  torch::Tensor deltas;   ///< [K, T, Vm*3] float32 on the CPU
  int64_t subject = 0;    ///< row of the subject table used
  int64_t pieces = 1;     ///< generation passes (1 unless the text was split)
  double seconds = 0;     ///< wall time of the model part
  bool streamed = false;  ///< on_frame was called for every frame
};

/// The valid subject names of a run, for messages.
std::string subject_list(const LoadedRun& run);

/// Animates `text`. DataError for empty/unpronounceable text (from G2P), an unknown subject (listing
/// the valid ones) or samples < 1.
SynthesisResult synthesize_text(const LoadedRun& run, const std::string& text,
                                const SynthesisOptions& options = SynthesisOptions());

/// Generates one timing (phones + frames) directly; no splitting. deltas [K, T, Vm*3].
torch::Tensor generate_timing(const LoadedRun& run, const std::vector<std::string>& phones,
                              const std::vector<int64_t>& frames, int64_t subject,
                              const SynthesisOptions& options);

/// Text → animation files (`phonemenet synthesize --text/--text-file`): each text is one utterance,
/// synthesised with `options` and exported with `export_options` into `out` (utt<N>/ when there are
/// several texts, sample<k>/ when K > 1), then committed (StagedDir: the folder appears complete or
/// not at all). Returns the report the CLI prints: run, subject, samples, mode, utterances
/// [{text, sample, dir, files, frames, seconds, arkit_residual_rms}], frames, seconds,
/// compute_seconds, real_time_factor (paths are the final ones).
nlohmann::json synthesize_texts_to_dir(const LoadedRun& run, const std::vector<std::string>& texts,
                                       const SynthesisOptions& options, ExportOptions export_options,
                                       StagedDir& out);

/// One folder synthesize_panels made: the export (glb + wav) of one subject's animation.
struct SynthesizedPanel {
  std::string dir;      ///< DIR/<subject>, or DIR/PhonemeNet for a single-subject run
  std::string subject;  ///< the run's subject ("" for a single-subject run)
};

/// `phonemenet view --run DIR --text T [--subject S]...`: `text` animated by `run` for each of
/// `subjects` (empty: the run's first, or its one unnamed subject) with seed `seed`, each exported as
/// glb + wav into its own committed folder under `dir` (an existing folder). DataError for a subject
/// the run does not have (synthesize_text's message).
std::vector<SynthesizedPanel> synthesize_panels(const LoadedRun& run, const std::string& text,
                                                std::vector<std::string> subjects, uint64_t seed,
                                                const std::string& dir);

/// Speech → animation files with a run of a speech-driven family (`synthesize --audio`): the recording
/// (any rate, mixed to mono) drives `run` for `subject` (a row of run.subjects); the formats of
/// `export_options` are written into `out`, "wav" as the input recording itself, then committed.
/// Returns the report the CLI prints (run, family, audio, audio_conversion, subject, dir, files,
/// frames, seconds, compute_seconds, real_time_factor, arkit_residual_rms).
nlohmann::json synthesize_audio_to_dir(const LoadedSpeechRun& run, const std::string& audio, int64_t subject,
                                       ExportOptions export_options, StagedDir& out);

}  // namespace phonemenet
