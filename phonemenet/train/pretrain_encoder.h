#pragma once
/// `phonemenet pretrain encoder`: FastSpeech 2 trained as a TTS model on speech that flite makes here,
/// so PhonemeNet can freeze a *pretrained* phoneme encoder as the paper does (§3.2–3.3, §4.2) without
/// downloading one. docs/pretraining.md has the measured runs.
///
/// Data (built in memory, deterministically, from the config alone):
///   text     `pretrain.sentences` distinct sentences from `pretrain.sentence_source` (by default
///            datasets/synthetic/pretrain_sentences.txt: hand-written ones, then templates), split by
///            sentence into train / validation / test (`pretrain.held_out`: half validation, half test);
///   speech   every sentence spoken by every voice of `pretrain.voices` (flite, text/speech.h), with
///            flite's own durations (so phone durations are known exactly, not aligned);
///   targets  per 10 ms frame (16 kHz, hop 160): the 80-band log-mel of the baselines' front end
///            (modules/audio_frontend.h LogMel), normalised per band over the training frames; pitch
///            (estimate_pitch below) as log F0, unvoiced frames interpolated, z-scored per voice; energy
///            (frame_log_energy), z-scored over the training frames. Pitch and energy are averaged per
///            phone (FastSpeech2's phone-level variance targets). Phone durations are decoder frames
///            (cumulative rounding at 100 fps) and, for the duration predictor, SpeechBrain mel frames
///            (seconds × 22050 / 256: the unit model.text_encoder's predictor is read in).
/// Model: modules/fastspeech2.h. Loss: L1(mel) + MSE(log1p duration) + MSE(pitch) + MSE(energy), each
/// over real frames / phones. The Trainer (train/trainer.h) runs it: resume, metrics.jsonl, checkpoints.
///
/// DIR (--out):
///   config.yaml run.json metrics.jsonl train.log checkpoints/   the Trainer's run folder (stage "encoder")
///   encoder.safetensors   the encoder + duration predictor of the best validation checkpoint, in the
///                         layout model.text_encoder.weights loads (metadata: sizes, symbols, voices)
///   probe.json            the phone probes of the pretrained and of a randomly initialised encoder
///   pretrain.json         what was built and measured (counts, seconds, losses, probes)
///   figures/loss.png      held-out and training losses (phonemenet plot; needs matplotlib)
///   figures/mel.png       a held-out sentence: flite's log-mel above the model's
#include <nlohmann/json.hpp>
#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "phonemenet/config/train_config.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/modules/fastspeech2.h"
#include "phonemenet/text/tokenizer.h"

namespace phonemenet {

namespace synth {
struct SentenceMaterial;
}

/// The pretraining config (experiments/pretrain_encoder.yaml documents every key).
struct PretrainConfig {
  std::vector<std::string> voices = {"kal16", "awb", "rms", "slt"};  ///< pretrain.voices (flite_voices())
  int sentences = 2000;  ///< pretrain.sentences (distinct texts, ≥ 4)
  /// pretrain.sentence_source: `builtin` (datasets/synthetic/pretrain_sentences.txt), `corpus` (the
  /// synthetic corpus' datasets/synthetic/sentences.txt), or a file: sentence material in that format
  /// ([sentences] / [templates] / [words NAME]) or plain text, one sentence a line ('#' lines skipped);
  /// a relative path is looked up from the working directory, then beside the config file.
  std::string sentence_source = "builtin";
  std::shared_ptr<const synth::SentenceMaterial> material;  ///< what sentence_source names (parsed)
  double held_out = 0.1;       ///< pretrain.held_out: share of sentences held out, (0, 0.5]
  uint64_t sentence_seed = 0;  ///< pretrain.sentence_seed: template draws and the split
  double stretch = 1.0;        ///< pretrain.stretch: flite duration_stretch (> 0)
  int probe_sentences = 0;     ///< pretrain.probe_sentences: test sentences probed; 0 = all
  FastSpeech2Options model;    ///< model.text_encoder, model.decoder, model.variance, model.n_mels
  SymbolTable symbols = SymbolTable::kSpeechBrain;  ///< model.text_encoder.symbols
  StageTrainConfig train;                           ///< train: (the Trainer's keys)
  RunConfig run;                                    ///< run.seed, run.threads, run.device (run.dir = --out)
  std::string scale;                                ///< the --scale applied ("" = none)
  std::string source_file;
  std::string resolved_yaml;  ///< what config.yaml holds
};

/// Reads a pretraining config: `scales.<scale>` (when `scale` is not empty; ConfigError listing the
/// scales otherwise) is merged over the rest, then the `--set` overrides. Strict: unknown keys, bad
/// ranges, an unknown voice (listing flite_voices()), an empty sentence source are ConfigErrors naming
/// file:line and the key.
PretrainConfig load_pretrain_config(const std::string& path, const std::string& scale,
                                    const std::vector<std::string>& overrides);

struct PretrainOptions {
  std::string out;  ///< DIR
  bool resume = false;
  bool progress = true;
  std::string git_revision;
  std::string python = "/usr/bin/python3";  ///< figures/loss.png (skipped with a warning without matplotlib)
};

/// Builds the speech, trains, exports and probes (file comment). Returns pretrain.json's content;
/// `interrupted` in it is true when a signal stopped training (rerun with resume to continue).
nlohmann::json pretrain_encoder(const PretrainConfig& config, const PretrainOptions& options);

/// The probes of an encoder file (`pretrain encoder`'s encoder.safetensors, or any file in that layout of
/// the config's encoder sizes) against the random initialisation the pretraining starts from (the config's
/// run.seed), on the held-out sentences of the config as its first voice says them (their speech is made
/// again): linear classifiers of the phone, the previous and the next phone (accuracy; majority = chance),
/// ridge regressions of the phone's mean log-mel and log duration (R²), fitted on the validation sentences
/// and scored on the test sentences. `phonemenet pretrain probe` and the end of pretrain_encoder.
nlohmann::json probe_encoder_file(const PretrainConfig& config, const std::string& encoder_file);

/// DIR/probe.json and DIR/figures/probe.png (scripts/plot_probe.py; a warning without matplotlib).
void write_probe_report(const nlohmann::json& probe, const std::string& dir, const std::string& python);

// ---------------------------------------------------------------------------------------------
// Building blocks (public for tests).

/// A pitch track: one value per frame centred at k·hop (k = 0 … 1 + N / hop − 1, like LogMel).
struct PitchTrack {
  torch::Tensor f0;      ///< [T] float32 Hz, 0 where unvoiced
  torch::Tensor voiced;  ///< [T] bool
};

/// F0 by normalised cross-correlation (NCCF) over a 40 ms window: for each lag l from sr/f_max to
/// sr/f_min, Σ x_i x_{i+l} / sqrt(Σ x_i² · Σ x_{i+l}²) over the window's overlap; the lag is the
/// smallest local maximum within 0.85 of the best (against octave-too-low errors), refined by a
/// parabola. Voiced where the best NCCF ≥ `threshold` and the frame's RMS is above −50 dB of the
/// loudest frame. wave [N] float32 at `sample_rate`.
PitchTrack estimate_pitch(const torch::Tensor& wave, int64_t sample_rate, int64_t hop, double f_min = 60,
                          double f_max = 400, double threshold = 0.5);

/// log(mean x² + 1e-8) over `window` samples centred at k·hop (zero padded): [1 + N / hop] float32.
torch::Tensor frame_log_energy(const torch::Tensor& wave, int64_t hop, int64_t window);

/// log F0 with unvoiced frames linearly interpolated from their voiced neighbours (held flat at the
/// ends); all zeros when no frame is voiced.
torch::Tensor interpolated_log_f0(const PitchTrack& track);

/// Per-phone means of frame values: values [T] (or [T, K]), frames [S] int64 summing to T → [S] (or
/// [S, K]); 0 for a phone of 0 frames.
torch::Tensor phone_means(const torch::Tensor& values, const torch::Tensor& frames);

/// Accuracy of a linear (softmax) classifier on features [N, C] → labels [N] int64, trained on the
/// rows where `train` [N] bool is true and scored on the others (features standardised with the
/// training rows' statistics; full-batch Adam, `steps` steps, weight decay 1e-4, deterministic).
struct ProbeScore {
  double accuracy = 0;  ///< on the held rows
  double majority = 0;  ///< the most frequent training label's share of the held rows (chance)
  int64_t train_rows = 0, test_rows = 0, classes = 0;
};
ProbeScore linear_probe(const torch::Tensor& features, const torch::Tensor& labels,
                        const torch::Tensor& train, int64_t steps = 300);

}  // namespace phonemenet
