#pragma once
/// The synthetic COMOCAP-style corpus: sentences, per-subject timing, and the files on disk.
///
/// The paper's multi-subject data (COMOCAP) is not public. This generator writes a corpus of the
/// same shape and the same hard property -- the same text is articulated differently by
/// different subjects (one-to-many) -- in the real on-disk formats, so it goes through the real
/// loaders (`data.format: arkit` for multi, `meshes` for single).
///
/// Multi-subject layout (`--kind multi`):
///   DIR/corpus.yaml                      generator, version, seed, rig, fps, subjects, sentences
///                                        with their split, counts (see write_corpus_yaml); with
///                                        take_variation > 0 also take_variation,
///                                        take_style_fields, take_style_clamped and `takes`:
///                                        subject -> utterance -> the take's drawn style fields
///                                        (+ `clamped: [fields]` where a draw was clamped).
///                                        Without the key the corpus has no per-take variation
///                                        (readers take a missing take_variation as 0).
///   DIR/subjects.yaml                    SubjectStyle of every subject
///   DIR/splits.yaml                      train/val/test lists of utterance stems (data.split_file)
///   DIR/subjects/<S01>/<sent_0001>.csv       Live Link Face CSV, 60 fps on a 60 fps timecode
///   DIR/subjects/<S01>/<sent_0001>.TextGrid  MFA style: `words` and `phones` tiers, ARPAbet with
///                                        stress, silences as empty intervals, span = the take
///   DIR/subjects/<S01>/<sent_0001>.txt       transcript
///   DIR/subjects/<S01>/<sent_0001>.wav       flite speech with the same phone timing (16 kHz)
/// Every subject speaks every sentence; stems are shared across subjects (same stem = same text).
///
/// Single-subject layout (`--kind single`): DIR/corpus.yaml, DIR/subjects.yaml, DIR/splits.yaml,
/// DIR/neutral.obj, DIR/regions.txt (the rig's regions), DIR/<sent_0001>.npy ([frames, vertices, 3]
/// float32: the rig applied to the weights, full head, no head motion; `mesh_format` obj|ply writes
/// DIR/<sent_0001>/frame_00000.obj ... instead), DIR/<sent_0001>.TextGrid, .txt and .wav.
/// Frame rate: `fps` (60 by default; 30 allowed), on a 60 fps timecode. The CSVs carry the eye
/// rotation columns (eye_rotations); `defects` adds capture defects (add_capture_defects).
///
/// Timing of an utterance (time_utterance): flite's phone durations at the subject's speaking
/// rate, times the subject's habitual vowel_length / consonant_length factors, then per-phone
/// log-normal jitter (sd phone_jitter), interior pauses scaled by
/// pause_scale, edge silences (the subject's lead_silence before, 0.3 s after, +- 0.03 s sd), minimum 30 ms
/// per phone (50 ms for P/B/M), boundaries on a 10 ms grid; the take has ceil(seconds * fps) frames and the
/// final silence is stretched to end exactly at frames / fps.
#include <nlohmann/json.hpp>
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "datasets/synthetic/articulation.h"
#include "phonemenet/formats/textgrid.h"
#include "phonemenet/text/g2p.h"

namespace phonemenet::synth {

/// Version written to corpus.yaml; bump when the output for a given seed changes.
constexpr int kGeneratorVersion = 2;

enum class CorpusKind { kMulti, kSingle };

struct SynthOptions {
  std::string out;  ///< output directory (created; see synthesize_corpus for reuse)
  CorpusKind kind = CorpusKind::kMulti;
  int subjects = 8;                ///< multi: number of subjects (>= 1); single: must be 1
  int sentences = 0;               ///< sentences per subject (>= 1); 0 = 60 for multi, 8 for single
  std::string rig = "procedural";  ///< BlendshapeRig::load spec; multi: only validated and recorded
  uint64_t seed = 0;
  bool force = false;              ///< write into a non-empty folder that is not a synth output
  bool audio = true;               ///< write the .wav files
  double held_out_fraction = 0.2;  ///< share of sentences held out (half val, half test), [0, 0.9]
  double fps = 60;                 ///< motion frame rate (`--rate`: 60 like COMOCAP's source, or 30)
  std::string mesh_format =
      "npy";             ///< single: "npy" (one <utt>.npy [F, V, 3]) | "obj" | "ply" (frame folders)
  bool defects = false;  ///< multi: write capture defects into the CSVs (add_capture_defects)
  /// Within-subject style variation per take (`--take-variation`, finite, >= 0): every take draws
  /// its own energy, jaw, spread, smile and brow style around its subject's (vary_take_style,
  /// seeded by the take's utterance seed). 0 = one fixed style per subject (the output is
  /// byte-identical to a generator without the option); 1 = takes of one subject spread about as
  /// widely as the subjects do.
  double take_variation = 0;
  bool progress = true;  ///< show a progress bar on stderr
};

struct SynthSummary {
  std::string out, kind, rig;
  int64_t subjects = 0, sentences = 0, train_sentences = 0, val_sentences = 0, test_sentences = 0;
  int64_t utterances = 0, frames = 0, files = 0, bytes = 0;
  int64_t phone_coverage = 0;      ///< distinct ARPAbet base phones spoken (of 39)
  double take_variation = 0;       ///< SynthOptions::take_variation
  int64_t take_style_clamped = 0;  ///< take style draws clamped to their range (of takes x fields)
  double speech_seconds = 0;       ///< total duration of all takes
  double elapsed_seconds = 0;
  nlohmann::json to_json() const;
};

/// Generates a corpus. The output for the same options is byte-identical (elapsed time is only
/// in the summary). `out` must be absent, empty, or a previous synth output: the files of the
/// previous output (corpus.yaml, subjects.yaml, splits.yaml, subjects/, neutral.obj,
/// regions.txt, sent_*) are removed first; any other entry makes it refuse with a DataError
/// naming it, unless `force` (then other files are left alone and synth files overwritten).
/// DataError/ConfigError for bad options, a rig that does not load, or failed writes.
SynthSummary synthesize_corpus(const SynthOptions& options);

/// What a corpus will contain, decided from the options alone (no files): the sentence list and
/// split, the subjects and their styles, and the seed of every utterance.
struct SynthPlan {
  std::vector<std::string> subject_ids;   ///< "S01", "S02", ...
  std::vector<SubjectStyle> styles;       ///< one per subject
  std::vector<std::string> sentence_ids;  ///< "sent_0001", ... (the utterance stems)
  std::vector<std::string> sentences;     ///< texts
  std::vector<std::string> splits;        ///< "train" | "val" | "test" per sentence
  uint64_t seed = 0;
  double take_variation = 0;  ///< SynthOptions::take_variation
  /// take_variation > 0: take_styles[i][j] is subject i's style for sentence j, drawn by
  /// vary_take_style with derive_seed(utterance_seed(i, j), {4}); empty when take_variation is 0.
  std::vector<std::vector<TakeStyle>> take_styles;
  /// Seed of subject i speaking sentence j (synthesize_utterance's `seed`).
  uint64_t utterance_seed(int subject, int sentence) const;
  /// The style subject i speaks sentence j with: its take style, or styles[i] without variation.
  const SubjectStyle& take_style(int subject, int sentence) const;
  /// Clamped draws over all take styles (TakeStyle::clamped sizes summed).
  int64_t take_style_clamped() const;
};

/// The plan synthesize_corpus follows. ConfigError/DataError for bad options.
SynthPlan plan_corpus(const SynthOptions& options);

// ---------------------------------------------------------------------------------------------
// Building blocks (used by synthesize_corpus; public for tests and tools)

/// The parsed sentence material file (format in datasets/synthetic/sentences.txt).
struct SentenceMaterial {
  std::vector<std::string> sentences;  ///< hand-written list, in file order
  std::vector<std::string> templates;  ///< patterns with {list} slots
  std::map<std::string, std::vector<std::string>> lists;
};

/// Parses sentence material. FormatError "name:line: ..." for a line outside a section, an
/// unknown section, an empty list item, a template slot naming no list, or an empty file.
SentenceMaterial parse_sentence_material(const std::string& text, const std::string& name);

/// The embedded datasets/synthetic/sentences.txt (parsed once).
const SentenceMaterial& default_sentence_material();

/// `n` distinct sentences: the hand-written ones first (in order), then template sentences
/// drawn with `seed`. DataError when n < 1 or the material cannot give n distinct sentences.
std::vector<std::string> corpus_sentences(int n, uint64_t seed,
                                          const SentenceMaterial& material = default_sentence_material());

/// "train" / "val" / "test" for each of `n` sentences: held = round(n * held_out_fraction)
/// (at least 1 when n >= 2 and the fraction > 0), val = held / 2, test = the rest; which
/// sentences are held out is drawn with `seed`.
std::vector<std::string> assign_sentence_splits(int n, double held_out_fraction, uint64_t seed);

/// One utterance's timing: phones and words in seconds (G2pResult conventions: contiguous
/// phones from 0, frames at `fps`), num_frames = round(total_seconds * fps) exactly.
struct UtteranceTiming {
  G2pResult timing;
  int64_t num_frames = 0;
  double fps = 60;
};

/// Times `text` for a subject (see the file comment); `seed` drives the jitter.
UtteranceTiming time_utterance(const std::string& text, const SubjectStyle& style, uint64_t seed,
                               double fps = 60);

/// MFA-style TextGrid of a timing: tiers "words" and "phones" spanning [0, num_frames / fps];
/// silences are empty intervals; word labels are flite's normalised lower-case words.
TextGrid timing_to_textgrid(const UtteranceTiming& timing);

/// A complete synthetic utterance: timing plus weights [T, 52] float32 in [0, 1] at timing.fps.
struct SynthUtterance {
  UtteranceTiming timing;
  torch::Tensor weights;
  torch::Tensor rotations;  ///< [T, 9] float32 LLF rotation columns (eye_rotations(weights))
};

/// time_utterance(text, style, derive_seed(seed, {1})) + articulate(..., derive_seed(seed, {2})).
SynthUtterance synthesize_utterance(const std::string& text, const SubjectStyle& style, uint64_t seed,
                                    double fps = 60);

/// What add_capture_defects changed.
struct CaptureDefects {
  std::string csv;                 ///< the take with its defects
  int64_t tracking_loss_rows = 0;  ///< rows whose shapes and rotations were all set to 0
  int64_t dropped_frames = 0;      ///< rows removed (the timecode jumps by two frames there)
  int64_t values_above_one = 0;    ///< eyeBlink cells written as 1.0001..1.0009
};

/// The defects real Live Link Face exports have, written into an encoded take (encode_llf_csv text),
/// drawn with `seed`: with probability 0.6 a run of 2-8 tracking-loss rows (every shape and rotation
/// 0, timecodes kept), with probability 0.5 one or two dropped rows (never the first two or last
/// two, nor a tracking-loss row), and about half of the eyeBlink cells >= 0.97 written slightly above 1 (by <
/// 1e-3). Takes of fewer than 11 rows are returned unchanged. Used by `data synth --defects` (off by
/// default).
CaptureDefects add_capture_defects(const std::string& csv, uint64_t seed);

/// Distinct ARPAbet base phones (no stress, no silence) of the sentences, via text_to_phones.
std::vector<std::string> phones_covered(const std::vector<std::string>& sentences);

}  // namespace phonemenet::synth
