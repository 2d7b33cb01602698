#pragma once
/// Corpus loaders: turn a corpus folder into Samples at the model frame rate (30 fps), chunked
/// to ≤ data.max_frames frames at word boundaries and split train/val/test by sentence content.
///
/// Formats (data.format; layouts in datasets/README.md):
///   arkit   - COMOCAP-style: DIR/subjects/<subject>/<utt>.csv (Live Link Face) + .TextGrid (+ .txt),
///             or Live Link Face export folders as the app writes them (one folder per take: the
///             blendshape CSV, the .mov, take.json) under DIR/subjects/<subject>/, DIR/<subject>/ or
///             DIR itself (then the subject is corpus.yaml's `subject`, else DIR's name); id
///             "<subject>/<take folder>"
///   beat    - DIR/subjects/<subject>/<utt>.json (BEAT facial JSON) + .TextGrid (+ .txt)
///             (both also accept DIR/<subject>/... when DIR has no subjects/ folder)
///   meshes  - single subject: DIR/neutral.obj|ply, DIR/<utt>/*.obj|ply or DIR/<utt>.npy, DIR/<utt>.TextGrid
///   vocaset - DIR/vertices_npy/<subject>_<sentence>.npy, DIR/templates/<subject>.obj|ply|npy,
///             optional DIR/textgrids/<stem>.TextGrid and DIR/transcripts/<stem>.txt
///
/// Frame rule: motion sampled at f_src with N samples lasts N / f_src seconds and becomes
/// T = round(N * fps / f_src) frames; with an alignment, T = round(alignment seconds * fps) and the
/// motion must agree within data.frame_tolerance frames. Frame t is the linear interpolation of the
/// source at time t / fps (held at the last sample past the end), so 60 → 30 fps is exactly [::2].
/// Source samples are taken as uniform at their rate (Live Link Face: the rate inferred from the
/// timecodes, on the reader's repaired time axis, so sub-frame timecode jitter is clock noise, not a
/// sampling time).
///
/// Real captures (Live Link Face): the reader repairs clamped weights, tracking loss, dropped and
/// duplicated frames (formats/llf_csv.h, data.strict / weight_tolerance / max_gap_frames /
/// gap_policy). A gap longer than data.max_gap_frames either splits the take into several utterances
/// "<subject>/<utt>#1", "#2", ... (gap_policy: split; only where the gap lies between words, else
/// the take is invalid and listed) or stays as frames with Sample::valid false (gap_policy: mask).
/// Every repair is counted in PreparedCorpus::repairs and the `data prepare` summary.
///
/// Files by job: corpus_index.cpp (layouts), corpus_alignment.cpp (TextGrids, resampling),
/// corpus_chunking.cpp, corpus_splits.cpp, corpus_load.cpp (utterances, build_corpus),
/// corpus_summary.cpp; inspect.h for `data inspect`.
///
/// Bad input never disappears silently: every bad utterance is recorded as a CorpusProblem; with
/// data.skip_invalid false (default) build_corpus throws one DataError listing all of them, with
/// true it skips them and the summary reports how many and why.
#include <nlohmann/json.hpp>
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "datasets/sample.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/textgrid.h"

namespace phonemenet {

// ---------------------------------------------------------------------------------------------
// Pure helpers (no files)

/// Frames at `fps` for N samples at `source_fps`: round(N * fps / source_fps).
int64_t resampled_frame_count(int64_t num_samples, double source_fps, int fps);

/// Linear interpolation on the time axis. values [N, D] float32 sampled at `source_times` seconds
/// (N increasing, first = 0 is not required: times are taken relative to source_times[0]);
/// returns [frames, D] float32 at t / fps, t = 0..frames-1, clamped to the last sample.
torch::Tensor resample_linear(const torch::Tensor& values, const std::vector<double>& source_times,
                              int64_t frames, int fps);
/// Same with uniform source times i / source_fps.
torch::Tensor resample_linear(const torch::Tensor& values, double source_fps, int64_t frames, int fps);

/// Lower case, letters/digits/apostrophes kept, everything else a word break, single spaces:
/// "Hello, World!" -> "hello world". The key that makes two utterances "the same sentence".
std::string normalize_transcript(const std::string& text);

/// Words, phones and frame durations of one utterance.
struct Alignment {
  std::vector<WordSpan> words;      ///< non-silent words with frame spans
  std::vector<std::string> phones;  ///< ARPAbet with stress or "sil"
  std::vector<int64_t> durations;   ///< frames per phone (cumulative rounding; may be 0)
  bool phones_from_words = false;   ///< phones distributed inside words (no phones tier)
  int64_t num_frames() const;       ///< sum of durations
};

/// Alignment from a TextGrid at `fps`, times relative to tg.xmin. Phones tier labels are ARPAbet
/// (when every label of the tier is) or IPA (mapped with ipa_to_arpabet; a label that maps to k
/// phones is split into k equal parts); silence labels become "sil". Seconds become frames by
/// cumulative rounding (durations_to_frames). Without a phones tier, each word of the words tier
/// gets word_to_phones() phones with relative_phone_durations() scaled to the word's interval, and
/// phones_from_words is set. Throws DataError naming `name` when neither tier exists, or for an
/// unknown phone or unpronounceable word.
Alignment alignment_from_textgrid(const TextGrid& tg, int fps, const std::string& name);

/// A word that was longer than the chunk limit and had to be cut at phone (or frame) boundaries.
struct PhoneSplitWord {
  std::string utterance, word;
  int64_t frames = 0;
};

/// Frames [begin, end) of a sample: phones clipped to the range (zero-length phones kept when they lie
/// inside it), words that overlap it (clipped), motion and validity narrowed; chunk = `chunk`.
Sample slice_sample(const Sample& sample, int64_t begin, int64_t end, int64_t chunk = 0);

/// Splits a sample into chunks of at most `max_frames` frames: greedily as many whole words as fit
/// (cuts only where no word is interrupted, i.e. between words or at silence phone boundaries); a
/// single word longer than the limit is cut at phone boundaries (recorded in `phone_split`; the chunk
/// before it is then filled up to the limit at phone boundaries rather than ending early), and a
/// single phone longer than the limit at frame boundaries. Without phones the cut is every
/// max_frames frames. Chunks get chunk = 0, 1, ...; their frames sum to sample.num_frames().
std::vector<Sample> chunk_sample(const Sample& sample, int64_t max_frames,
                                 std::vector<PhoneSplitWord>* phone_split = nullptr);

/// Deterministic sentence → split assignment: unique keys are ordered by a seeded 64-bit hash and
/// the first round(n * ratios[0]) go to train, the next round(n * ratios[1]) to val, the rest to
/// test (a non-zero val/test ratio gets at least one sentence when n >= 3).
std::map<std::string, Split> assign_splits(const std::vector<std::string>& sentence_keys,
                                           const std::vector<double>& ratios, int64_t seed);

/// An explicit split file: key (utterance id, utterance stem, or a sentence) → split.
/// YAML: `train: [key, ...]`, `val: [...]`, `test: [...]`. Text (any other extension): one
/// `train|val|test<whitespace>key` per line, '#' comments. Throws FormatError(file:line) on bad lines.
std::map<std::string, Split> parse_split_file(const std::string& bytes, const std::string& name);
std::map<std::string, Split> read_split_file(const std::string& path);

/// The split file data.split_file stands for: "" for split_ratios ("" / "ratios", or "auto" without
/// ROOT/splits.yaml), ROOT/splits.yaml for "auto", an absolute path as is; a relative path is looked
/// up under data.root, then in data.config_dir, then in the working directory (the first that exists).
/// Throws DataError naming every place tried when a named file exists nowhere.
std::string resolve_split_file(const DataConfig& data);

// ---------------------------------------------------------------------------------------------
// Corpus folders

/// One bad utterance or subject: the file and why.
struct CorpusProblem {
  std::string file;
  std::string reason;
};

/// The files of one utterance.
struct UtteranceFiles {
  std::string id;  ///< "<subject>/<utt>" (vocaset: "<subject>/<sentence>")
  std::string subject;
  std::string motion;      ///< .csv | .json | .npy file, or a folder of mesh frames
  std::string textgrid;    ///< "" when absent (allowed for vocaset only)
  std::string transcript;  ///< .txt or ""
  std::string audio;  ///< the take's recording where the layout names one (Live Link Face: the .mov), else ""
};

/// What index_corpus found on disk.
struct CorpusIndex {
  std::string root, format;
  std::vector<std::string> subjects;       ///< sorted subject names with at least one utterance
  std::vector<UtteranceFiles> utterances;  ///< sorted by id
  std::vector<CorpusProblem> problems;     ///< missing partners, empty subjects, unknown subjects
  /// Take folders left out by design (Live Link Face exports without what an utterance needs: no
  /// alignment and no transcript or audio to make one), with the reason; counted, never an error.
  std::vector<CorpusProblem> skipped;
  std::vector<std::string> source_files;         ///< every file read (for cache invalidation), sorted
  std::string neutral;                           ///< meshes: the neutral mesh file
  std::map<std::string, std::string> templates;  ///< vocaset: subject → template file
  double source_fps = 0;                         ///< from data.source_fps, corpus.yaml or the format
  double timecode_fps = 60;                      ///< LLF timecode rate: data.timecode_fps, corpus.yaml or 60
  std::string split_file;                        ///< resolve_split_file(data): "" = split ratios
};

/// vocaset: the template of `subject`, ROOT/templates/<subject>.obj|.ply|.off|.npy (the first that
/// exists), or "" when there is none.
std::string vocaset_template_file(const std::string& root, const std::string& subject);

/// Lists the utterances of data.root for data.format (data.subjects filters subjects).
/// Throws DataError when the root is missing or has no recognisable layout.
CorpusIndex index_corpus(const DataConfig& data);

/// Vertex layout that mesh corpora must match: the rig's vertex count and mask (deltas are taken
/// on mask vertices only). num_vertices < 0: no rig check and all vertices.
struct VertexLayout {
  int64_t num_vertices = -1;
  torch::Tensor mask;  ///< [Vm] int64 ascending indices, or undefined for all
};

/// The layout data.format needs: the rig's vertex count and mask for mesh corpora (loads data.rig),
/// the default (no check) for ARKit-weight corpora.
VertexLayout vertex_layout_for(const DataConfig& data);

/// LlfReadOptions from data: (strict, weight_tolerance, max_gap_frames, gap_policy, swap) at
/// `timecode_fps`.
LlfReadOptions llf_read_options(const DataConfig& data, double timecode_fps);

/// One utterance as loaded: usually one Sample; one per segment when a long tracking gap split the
/// take (ids "<id>#1", "#2", ...; each keeps the whole take's text, so all go to one split).
struct LoadedUtterance {
  std::vector<Sample> parts;
  /// What the capture reader repaired: llf_repairs_json() plus utterance, file, fps, segments,
  /// masked_frames (at data.fps); null when nothing was repaired.
  nlohmann::json repairs;
  /// data.alignments: auto, no TextGrid: the derived alignment {utterance, audio, textgrid (the file
  /// written, "" when none), cost, voices, seconds}; null when the alignment was read from a TextGrid.
  nlohmann::json alignment;
};

/// Loads one utterance into full (unchunked) Samples; subject index left 0. Throws on bad input,
/// including a long gap inside a word under gap_policy: split.
LoadedUtterance load_utterance(const CorpusIndex& index, const UtteranceFiles& files, const DataConfig& data,
                               const VertexLayout& layout = {});

/// A prepared corpus: chunks, their splits, the subject table and what happened on the way.
struct PreparedCorpus {
  std::string format;       ///< data.format
  std::string motion_kind;  ///< "weights" ([T, 52]) or "deltas" ([T, Vm*3])
  int fps = 30;
  std::vector<std::string> subjects;   ///< Sample::subject indexes this
  std::vector<Sample> samples;         ///< chunks, utterance order then chunk order
  std::vector<Split> splits;           ///< one per sample
  int64_t utterances = 0;              ///< utterances kept
  int64_t source_frames = 0;           ///< total frames of the kept utterances (= sum of chunk frames)
  int64_t phones_from_words = 0;       ///< utterances whose phones were distributed from words
  std::vector<CorpusProblem> skipped;  ///< bad utterances skipped (skip_invalid) or empty subjects
  std::vector<PhoneSplitWord> phone_split_words;
  /// Capture repairs summed over the corpus (repairs_summary_json()): counts, clamped per shape, and
  /// the list of repaired takes.
  nlohmann::json repairs = nlohmann::json::object();
  /// Alignments made by data.alignments: auto: {derived: n, takes: [LoadedUtterance::alignment...]}.
  nlohmann::json alignments = nlohmann::json::object();

  /// Indices of the samples of one split.
  std::vector<int64_t> indices(Split split) const;
};

/// index_corpus + load_utterance for each + chunking + splits. Throws DataError listing every bad
/// utterance unless data.skip_invalid; logs a progress bar to stderr. Splits: the resolved split
/// file if any (every utterance must be listed, by id, stem or sentence), else
/// assign_splits(data.split_ratios, data.split_seed) over the normalised transcripts (vocaset without text:
/// "sentence:<sentence>").
PreparedCorpus build_corpus(const DataConfig& data, const VertexLayout& layout = {});

/// Sums per-take repair reports (LoadedUtterance::repairs, nulls ignored) into {takes_repaired,
/// clamped: {shape: n}, clamped_total, tracking_loss_rows, duplicate_rows, rows_removed,
/// dropped_frames, gaps, filled_frames, invalid_frames, gaps_split, gaps_masked, masked_frames,
/// takes_split, takes: [...]}.
nlohmann::json repairs_summary_json(const std::vector<nlohmann::json>& takes);

/// JSON summary: format, motion, subjects, utterances, chunks, frames, per split {utterances, chunks,
/// frames, sentences}, per subject {train, val, test} chunk counts, skipped (count + list),
/// phone_split_words, phones_from_words, repairs.
nlohmann::json corpus_summary_json(const PreparedCorpus& corpus);

/// Human-readable counts per split and per subject (several lines).
std::string corpus_summary_text(const PreparedCorpus& corpus);

}  // namespace phonemenet
