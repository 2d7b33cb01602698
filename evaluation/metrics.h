#pragma once
/// Metrics for 3D facial animation (shared/reference/metrics.md, the CodeTalker / FaceDiffuser /
/// ProbTalk3D definitions), computed on vertex offsets from the subject's neutral template.
///
/// Every metric here is either translation-free (MVE, LVE, MEE, CE, Diversity compare two meshes
/// of the same subject, so template + delta cancels the template) or defined on the displacement
/// from the template (FDD), so the functions take DELTAS and never need absolute positions.
///
/// Per sequence s, with ground truth x [T_gt, V*3] and K predicted samples x̂ [K, T_pred, V*3]
/// (x, y, z per vertex), both are first truncated to T_s = min(T_gt, T_pred); all arithmetic is in
/// float64 (inputs are float32):
///   MVE   mean over frames and ALL vertices of ‖x_tv − x̂⁰_tv‖₂ (sample 0)
///   LVE   e_t = max over lip vertices of ‖x_tv − x̂⁰_tv‖₂² (squared), mean over frames
///   FDD   D_s − D̂_s with D = mean over upper-face vertices of the population std over time of
///         ‖m_tv‖₂², m = delta (sample 0); signed, one value per sequence (FDD_abs: |D_s − D̂_s|)
///   MEE   LVE of the coordinate-wise K-sample mean
///   CE    LVE of the sample k* with the smallest Σ_t e_t^(k) (first minimum wins)
///   Div   K = 2P samples shuffled by a seeded RNG, A = first P, B = last P, pairs (A_i, B_i);
///         d(P, Q) = mean over frames and ALL vertices of ‖p_tv − q_tv‖₂; mean over the P pairs
///   DivAll  the same d averaged over all K(K−1)/2 unordered pairs (deterministic; the expectation
///         of the paired estimator)
/// Reductions over the test set (MetricAccumulator): frame-pooled for MVE, LVE, MEE, CE (each
/// frame of each sequence counts once; the literature default) or, with
/// Averaging::kPerSequence, the mean of per-sequence means (DiffSpeaker style); FDD and
/// Diversity are always means over sequences.
///
/// Variants: LipError::kMeshTalk replaces the per-frame lip error by MeshTalk's (lip vertices of
/// each mesh centred on their own per-frame mean, max of the NON-squared L2) for LVE, MEE and CE.
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace phonemenet {

/// Per-frame lip error used by LVE, MEE and CE.
enum class LipError {
  kMaxSquared,  ///< max over lip vertices of the squared L2 (CodeTalker/FaceDiffuser/ProbTalk3D)
  kMeshTalk,    ///< lips centred per frame, max of the non-squared L2 (MeshTalk)
};
/// "max_squared" | "meshtalk"; parse_lip_error throws ConfigError listing both for anything else.
std::string lip_error_name(LipError e);
LipError parse_lip_error(const std::string& name);

/// How frame-level metrics (MVE, LVE, MEE, CE) are reduced over sequences.
enum class Averaging {
  kPooledFrames,  ///< Σ over all frames / total frames (default)
  kPerSequence,   ///< mean over sequences of the per-sequence frame means
};
/// "frames" | "sequences"; parse_averaging throws ConfigError for anything else.
std::string averaging_name(Averaging a);
Averaging parse_averaging(const std::string& name);

struct MetricOptions {
  LipError lip_error = LipError::kMaxSquared;
  Averaging averaging = Averaging::kPooledFrames;
  /// Pairs of the paired Diversity: it needs K == 2 * diversity_pairs samples (ProbTalk3D: 5).
  int64_t diversity_pairs = 5;
  /// Also compute the all-pairs Diversity (K(K−1)/2 = 45 pairs for K = 10: several times the cost
  /// of all the other metrics together, so it is opt-in: `evaluate --diversity-all-pairs`).
  bool diversity_all_pairs = false;
  /// Seed of the per-sequence shuffle (each sequence derives its own stream from its id).
  uint64_t seed = 0;
};

/// Vertex sets, as indices into the V vertices of the delta rows ([.., V*3]).
struct MetricRegions {
  int64_t num_vertices = 0;
  std::vector<int64_t> lips;        ///< LVE / MEE / CE
  std::vector<int64_t> upper_face;  ///< FDD
};

/// Everything one sequence contributes (sums over its T frames, so both reductions work).
struct SequenceMetrics {
  std::string id;
  int64_t frames = 0;                    ///< T after truncation
  int64_t samples = 1;                   ///< K
  double mve_sum = 0;                    ///< Σ_t mean_v ‖·‖ (sample 0)
  double lve_sum = 0;                    ///< Σ_t e_t (sample 0)
  double fdd = 0;                        ///< D_s − D̂_s (sample 0)
  double mee_sum = 0;                    ///< Σ_t e_t of the sample mean (== lve_sum when K == 1)
  double ce_sum = 0;                     ///< Σ_t e_t of the best sample
  int64_t best_sample = 0;               ///< k* of CE
  double div = 0;                        ///< paired Diversity (NaN when K != 2 * pairs)
  double div_all = 0;                    ///< all-pairs Diversity (NaN when K < 2 or not computed)
  std::vector<int64_t> diversity_order;  ///< the shuffled sample order (A = first P, B = last P)
  std::vector<double> lve_per_frame;     ///< e_t of sample 0, T entries (for plots)
  /// Metrics added to the metric table (metric_table.h add_metric): key -> the utterance's frame sum
  /// (pooled over frames) or value (pooled over utterances).
  std::map<std::string, double> extra;
};

/// Metrics of one sequence. gt [T_gt, V*3], preds [K, T_pred, V*3] (or [T_pred, V*3] for K = 1),
/// float (converted to contiguous float32). Throws c10::Error (TORCH_CHECK) naming the shapes when
/// the vertex dimensions differ, an index is out of range or the lip / upper-face sets are empty.
/// The paired Diversity needs K == 2 * options.diversity_pairs (otherwise it is NaN and
/// SequenceMetrics::div is NaN); check_diversity_samples() turns that into an error up front.
SequenceMetrics sequence_metrics(const std::string& id, const torch::Tensor& gt, const torch::Tensor& preds,
                                 const MetricRegions& regions, const MetricOptions& options);

/// Throws ConfigError naming `what` when K > 1 and K != 2 * options.diversity_pairs (the paired
/// Diversity cannot split the samples into two equal halves of diversity_pairs each).
void check_diversity_samples(int64_t k, const MetricOptions& options, const std::string& what);

/// The seeded permutation of K samples used by the paired Diversity of sequence `id`
/// (SplitMix64 seeded with derive_seed(seed, {fnv1a_64(id)}), Fisher–Yates).
std::vector<int64_t> diversity_order(const std::string& id, int64_t k, uint64_t seed);

/// Diversity across conditions (FaceDiffuser's "diversity" over speaker styles): predictions of
/// one sequence under n >= 2 subject conditions [n, T, V*3] -> the mean over the n(n−1)/2
/// unordered pairs of d(P, Q) (mean over frames and all vertices of the L2 distance).
/// c10::Error for n < 2 or a row size other than 3 * num_vertices.
double condition_diversity(const torch::Tensor& predictions, int64_t num_vertices);

/// Test-set values of one method. Div/DivAll/MEE/CE are NaN for deterministic methods (K == 1).
struct MethodMetrics {
  int64_t sequences = 0, frames = 0, samples = 1;
  double MVE = 0, LVE = 0, FDD = 0, FDD_abs = 0, MEE = 0, CE = 0, Div = 0, DivAll = 0;
};

/// Reduces SequenceMetrics over a test set (see the file comment for the reductions).
class MetricAccumulator {
 public:
  explicit MetricAccumulator(Averaging averaging = Averaging::kPooledFrames) : averaging_(averaging) {}
  void add(const SequenceMetrics& s);
  MethodMetrics result() const;
  int64_t sequences() const { return n_; }

 private:
  Averaging averaging_;
  int64_t n_ = 0, frames_ = 0, samples_ = 1;
  // Σ over sequences of either the frame sums (pooled) or the per-sequence means.
  double mve_ = 0, lve_ = 0, mee_ = 0, ce_ = 0;
  double fdd_ = 0, fdd_abs_ = 0, div_ = 0, div_all_ = 0;
  int64_t div_n_ = 0, div_all_n_ = 0;
};

/// Code accuracy: the share of positions where the code indices `predicted` equal `truth` (int64,
/// the same shape: [T*F] for one sequence, or [K, T*F] for K samples against the same truth
/// broadcast). NaN when empty. TORCH_CHECK on shapes that do not broadcast.
double code_accuracy(const torch::Tensor& predicted, const torch::Tensor& truth);

}  // namespace phonemenet
