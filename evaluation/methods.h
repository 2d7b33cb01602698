#pragma once
/// What the evaluator compares: the test split as sequences, and "methods" that predict vertex
/// deltas for them (in-repo baselines, trained PhonemeNet runs, or files written by anyone).
///
/// A test sequence is one whole test UTTERANCE (its corpus chunks concatenated in order), so
/// external tools predict one file per utterance and never need to know about chunking.
/// Vertex space: every tensor here is a delta from the subject's neutral template on the D/3
/// vertices of the prepared corpus' delta rows (the rig's masked vertices for ARKit corpora and
/// rig-masked mesh corpora; all template vertices otherwise), D = 3 * vertices.
#include <nlohmann/json.hpp>
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "datasets/corpus.h"
#include "datasets/rig.h"
#include "evaluation/lipsync.h"
#include "evaluation/metrics.h"

namespace phonemenet {

/// One test utterance.
struct TestSequence {
  std::string id;                   ///< utterance id ("<subject>/<utt>")
  std::string file_stem;            ///< id with '/' replaced by "__" (the external file name without .npy)
  int64_t subject = 0;              ///< index into PreparedCorpus::subjects
  std::string subject_name;         ///< PreparedCorpus::subjects[subject]
  std::string text;                 ///< the transcript
  std::vector<std::string> phones;  ///< phones the methods are driven by (alignment or TTS)
  std::vector<int64_t> durations;   ///< frames per phone (Σ = predicted length)
  /// The corpus alignment (kept under --durations tts): the GT's timing, which the lip-sync
  /// metrics measure every method against.
  std::vector<std::string> aligned_phones;
  std::vector<int64_t> aligned_durations;
  std::vector<int64_t> chunks;  ///< PreparedCorpus::samples indices of the utterance, in order
  int64_t frames = 0;           ///< ground-truth frames (Σ of the chunks' frames)
};

/// The test split grouped into utterances (corpus order). Durations come from the alignments.
std::vector<TestSequence> test_sequences(const PreparedCorpus& corpus, Split split = Split::kTest);

/// Replaces each sequence's phones/durations by the TTS ones (flite G2P of the transcript at the
/// corpus fps, edge silences kept): the `--durations tts` protocol. Throws DataError naming the
/// utterance when its text cannot be spoken.
void use_tts_durations(std::vector<TestSequence>& sequences, int fps);

/// The shared facts the methods and the evaluator need about the corpus' vertex space.
struct EvalSpace {
  std::shared_ptr<const PreparedCorpus> corpus;
  std::shared_ptr<const BlendshapeRig> rig;
  int64_t vertices = 0;       ///< V of the delta rows (D = 3V)
  torch::Tensor vertex_map;   ///< [V] int64 full-mesh index of each delta vertex (rig mask or arange)
  int64_t full_vertices = 0;  ///< vertices of the full mesh (rig / template)
  MetricRegions regions;      ///< lips / upper face, indices into the V delta vertices
  /// Inner lips, mouth corners and vertical axis of the lip-sync metrics (lipsync.h): the rig's
  /// lip_inner_upper / lip_inner_lower / mouth_corner_left / mouth_corner_right regions when it
  /// declares all four, otherwise derived from the lip region (see make_eval_space; `source` says which).
  LipSyncRegions lipsync;
  std::string lip_region = "lips", upper_region = "upper_face";
  std::vector<torch::Tensor> templates;  ///< per subject: full neutral mesh [full_vertices, 3] float32
  std::string units;                     ///< length unit ("cm", "" when unknown)
  double mm_per_unit = 0;                ///< 0 when unknown

  int64_t dim() const { return 3 * vertices; }
  /// Ground-truth deltas [T, D] float32 of a sequence (chunks concatenated, ARKit weights
  /// expanded by the rig).
  torch::Tensor ground_truth(const TestSequence& seq) const;
  /// [T] bool: false on ground-truth frames that hold no measured motion (tracking gaps kept as
  /// masked frames, Sample::valid), or undefined when every frame is measured. The evaluator
  /// computes the metrics over the measured frames only.
  torch::Tensor measured_frames(const TestSequence& seq) const;
  /// The subject's template on the delta vertices: [V, 3] float32.
  torch::Tensor delta_template(int64_t subject) const;
};

/// Builds the space: checks that the corpus' rows match the rig (masked or full vertex count;
/// DataError naming data.rig otherwise), resolves the two regions (DataError naming the rig, the
/// region and the known names), loads the subject templates (rig neutral for ARKit/BEAT corpora,
/// the corpus' neutral / templates/<subject> files for mesh corpora) and the lip-sync sets:
///   vertical axis  the coordinate axis nearest to (mean of the upper face − mean of the lips) on
///                  the first subject's template, pointing up;
///   declared       the four regions above, when the rig has all four (DataError naming the region
///                  when one has no animated vertex);
///   derived        otherwise, from the lip region on the template: its central band (within 15 % of
///                  its width of the centre, across the axis of its larger horizontal extent), split
///                  at its mean height; the quarter of the upper half lowest / of the lower half
///                  highest are the inner lips; the lip vertices of least and greatest horizontal
///                  coordinate are the corners. An approximation: the report says so.
EvalSpace make_eval_space(std::shared_ptr<const PreparedCorpus> corpus,
                          std::shared_ptr<const BlendshapeRig> rig, const DataConfig& data,
                          const std::string& lip_region = "lips",
                          const std::string& upper_region = "upper_face");

/// The test material of an experiment: the prepared corpus (cached at corpus_cache_path(data,
/// run_dir)), its vertex space on data.rig and the test utterances (alignment durations).
struct TestData {
  std::shared_ptr<const PreparedCorpus> corpus;
  EvalSpace space;
  std::vector<TestSequence> seqs;
  std::string cache_warning;  ///< the cache failed its content check and was rebuilt (why)
};

/// Loads it (see TestData). DataError naming data.root when the test split is empty, and whatever
/// preparing the corpus or building the space refuses.
TestData load_test_data(const DataConfig& data, const std::string& run_dir,
                        const std::string& lip_region = "lips",
                        const std::string& upper_region = "upper_face");

/// A predictor the evaluator can score. Implementations: zero, phoneme_mean, external files,
/// trained runs. predict() is called once per test sequence, in test order.
class Method {
 public:
  virtual ~Method() = default;
  virtual const std::string& name() const = 0;
  /// Deterministic methods always return one sample (Div, MEE and CE are N/A for them).
  virtual bool deterministic() const = 0;
  /// Samples predict() returns when `requested` are asked for.
  virtual int64_t samples(int64_t requested) const { return deterministic() ? 1 : requested; }
  /// Deltas [K, T, D] float32 for the sequence (T may differ from seq.frames; the metrics
  /// truncate to the shorter).
  virtual torch::Tensor predict(const TestSequence& seq, int64_t k) = 0;
  /// A short description for the report ("neutral face", a run directory, a folder).
  virtual std::string source() const { return ""; }
  /// Subject conditions the method can be driven with other than the sequence's own (multi-subject
  /// models: the training subjects); empty when it cannot (Diversity across styles is then N/A).
  virtual std::vector<std::string> conditions() const { return {}; }
  /// Diagnostics the method measured while predicting (a PhonemeNet run: code accuracy, the share of
  /// frames x code slots whose quantized code equals the ground truth's, overall and per utterance);
  /// null when it has none. Written beside the metrics in results.json.
  virtual nlohmann::json diagnostics() const { return nullptr; }
  /// One prediction [T, D] of the sequence conditioned on subject `condition` (one of conditions()).
  virtual torch::Tensor predict_condition(const TestSequence& seq, const std::string& condition) {
    (void)condition;
    return predict(seq, 1)[0];
  }
};

/// The neutral face: zero deltas, T = seq.frames.
std::unique_ptr<Method> make_zero_method(const EvalSpace& space);

/// Per-phoneme mean delta over the frames of each phone of the TRAINING split, laid out over the
/// sequence's durations with the paper's duration adapter (keyframe at the start of each phone's
/// window, linear interpolation to the next one). A test phone never seen in training uses its
/// stress-less form ("AH" for "AH1"), then the mean over all training frames. stressed = false:
/// `phoneme_mean_unstressed`, keyed by the stress-less form alone (every AH0/AH1/AH2 frame pooled),
/// the information a model on the stress-free symbol table gets.
std::unique_ptr<Method> make_phoneme_mean_method(const EvalSpace& space, bool stressed = true);

/// `PRED_DIR/method.yaml` (kind: deltas|positions, vertices: N, optional samples: K, optional
/// name) and one `PRED_DIR/<file_stem>.npy` per test sequence, float32, [T, N*3] or [T, N, 3], or
/// [K, T, N*3] / [K, T, N, 3] when samples K > 1. N is the delta vertex count or the full mesh's
/// (then the delta vertices are selected); positions have the subject's template subtracted.
/// Construction lists every missing and every extra .npy in ONE DataError. predict() throws
/// DataError naming the file for a wrong dtype, shape, vertex count or sample count (disagreeing
/// with method.yaml), non-finite values, or fewer frames than ground truth beyond
/// `frame_tolerance`. ConfigError naming method.yaml when `samples` does not split into the
/// paired Diversity's halves (check_diversity_samples with `metrics`).
std::unique_ptr<Method> make_external_method(const std::string& name, const std::string& dir,
                                             const EvalSpace& space,
                                             const std::vector<TestSequence>& sequences,
                                             int64_t frame_tolerance, const MetricOptions& metrics = {});

/// The evaluator's ground truth in the external contract (method.yaml kind: deltas, one .npy per
/// sequence, templates/<subject>.npy [V, 3], regions.json with the lip-sync sets, alignments/<file>.json
/// with each utterance's phones and frame durations): an external method read back from it
/// reproduces the ground truth exactly.
class GroundTruthWriter {
 public:
  GroundTruthWriter(const std::string& dir, const EvalSpace& space);
  void write(const TestSequence& seq, const torch::Tensor& gt);

 private:
  std::string dir_;
};

}  // namespace phonemenet
