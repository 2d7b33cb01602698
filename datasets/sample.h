#pragma once
/// One training/evaluation example: a chunk (≤ data.max_frames frames) of one utterance of one
/// subject, with its words, phones and motion at the model frame rate (30 fps).
///
/// Motion is stored in exactly one of two forms:
///   - `weights` [T, 52] float32 ARKit weights in [0, 1], canonical order (arkit_names()), for ARKit
///     corpora (COMOCAP-style Live Link Face CSV, BEAT JSON). The rig expands them to vertex deltas
///     at batch time (BlendshapeRig::deltas), because vertices for a whole corpus do not fit in memory.
///   - `deltas` [T, Vm*3] float32 vertex offsets from the subject's neutral mesh (x, y, z per masked
///     vertex, in the corpus' units), for mesh corpora (single-subject sequences, VOCASET/BIWI).
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

namespace phonemenet {

/// A word and the frames it covers, [start, end) relative to the start of its Sample.
struct WordSpan {
  std::string text;   ///< as written in the alignment (TextGrid words tier)
  int64_t start = 0;  ///< first frame
  int64_t end = 0;    ///< one past the last frame (end >= start)
};

/// The three disjoint parts of a corpus (disjoint in sentence content, not in subjects).
enum class Split : uint8_t { kTrain = 0, kVal = 1, kTest = 2 };

/// "train" | "val" | "test".
const char* split_name(Split split);
/// Inverse of split_name(); also accepts "validation" and "dev" for kVal. Throws DataError otherwise.
Split split_from_name(const std::string& name);

struct Sample {
  int64_t subject = 0;              ///< index into the corpus' subject table (PreparedCorpus::subjects)
  std::string utterance;            ///< utterance id, unique in the corpus ("<subject>/<utt>")
  int64_t chunk = 0;                ///< index of this chunk within its utterance (0 when not split)
  std::string text;                 ///< normalised transcript of the whole utterance (the split key)
  std::vector<WordSpan> words;      ///< words that lie inside this chunk, in order
  std::vector<std::string> phones;  ///< ARPAbet with stress ("AH0") or "sil"; one per duration
  std::vector<int64_t> phone_ids;   ///< tokenizer ids of `phones` (empty until encoded)
  std::vector<int64_t> durations;   ///< frames per phone; sum == num_frames() (empty without text)
  bool phones_from_words = false;   ///< phones were distributed inside words (words-only TextGrid)
  torch::Tensor weights;            ///< [T, 52] float32 ARKit weights, or undefined
  torch::Tensor deltas;             ///< [T, Vm*3] float32 vertex deltas, or undefined
  /// [T] bool: false on frames that hold no measured motion (a tracking gap kept by
  /// data.gap_policy: mask; their values are interpolated placeholders that losses and metrics must
  /// skip), or undefined when every frame is valid.
  torch::Tensor valid;
  int fps = 30;  ///< frame rate of weights/deltas/durations

  /// T: rows of weights or deltas (0 when neither is set).
  int64_t num_frames() const {
    if (weights.defined()) return weights.size(0);
    if (deltas.defined()) return deltas.size(0);
    return 0;
  }
  /// The motion tensor that is set (weights or deltas).
  const torch::Tensor& motion() const { return weights.defined() ? weights : deltas; }
};

}  // namespace phonemenet
