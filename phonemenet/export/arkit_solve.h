#pragma once
/// ARKit weights from vertex deltas: the inverse of BlendshapeRig::deltas().
///
/// Per frame t, solves the box-constrained least-squares problem
///   min_w  ||w_t B - d_t||^2  +  lambda * sum_t ||w_t - w_{t-1}||^2     subject to 0 <= w <= 1
/// where B is the rig basis [52, Vm*3] and d_t a row of the deltas [T, Vm*3]. Only the 52x52 Gram
/// matrix G = B B^T and the projections B d_t^T are needed, so the cost is one GEMM plus a small
/// coordinate descent: each sweep updates one shape at a time, in closed form (clamped to [0, 1]),
/// for the even frames and then the odd frames (frames of the same parity do not interact through
/// the smoothing term, so every update is an exact coordinate minimisation and the objective never
/// increases). lambda = smoothing * mean(diag G), so `smoothing` is unitless (0 = no smoothing,
/// 0.1 = mild). Shapes the rig lacks (zero basis rows) get weight 0.
#include <torch/types.h>

#include <cstdint>

namespace phonemenet {

class BlendshapeRig;

struct ArkitSolveOptions {
  /// Temporal smoothing strength relative to the mean squared shape magnitude (>= 0).
  double smoothing = 0.0;
  /// Coordinate-descent sweeps over the 52 shapes (>= 1).
  int64_t sweeps = 200;
  /// Stop early when no weight moves by more than this in a sweep.
  double tolerance = 1e-6;
};

struct ArkitSolveResult {
  /// weights [T, 52] float32 in [0, 1], canonical ARKit order.
  torch::Tensor weights;
  /// Root mean square over frames and masked vertices of the per-vertex fit error
  /// ||(w B - d)_v|| (rig units, centimetres for ICT-FaceKit and the procedural head).
  double rms_error = 0;
  /// Largest per-vertex fit error over all frames (rig units).
  double max_error = 0;
  /// rms_error divided by the RMS per-vertex magnitude of the deltas (0 when the deltas are zero).
  double relative_error = 0;
  /// Sweeps run.
  int64_t sweeps = 0;
};

/// Solves for weights with the rig's basis. deltas [T, Vm*3] float (masked vertices, as the models
/// predict them). Throws DataError when the width is not Vm*3 or the options are invalid.
ArkitSolveResult solve_arkit_weights(const torch::Tensor& deltas, const BlendshapeRig& rig,
                                     const ArkitSolveOptions& options = {});

/// The same with an explicit basis [52, D] and deltas [T, D].
ArkitSolveResult solve_arkit_weights(const torch::Tensor& deltas, const torch::Tensor& basis,
                                     const ArkitSolveOptions& options = {});

/// The solve with its basis prepared once (float64 copy and the Gram matrix B Bᵀ), for callers that
/// solve many short pieces with one rig: `stream` solves every frame on its own, and re-deriving the
/// Gram matrix of a [52, 28,227] basis per frame cost more than the frame's generation. solve() gives
/// the same result as solve_arkit_weights. Throws DataError as it does.
class ArkitSolver {
 public:
  explicit ArkitSolver(const torch::Tensor& basis, ArkitSolveOptions options = {});
  ArkitSolver(const BlendshapeRig& rig, ArkitSolveOptions options = {});
  /// deltas [T, D] float (any device; solved on the CPU in float64). vertex_errors false: rms_error
  /// and relative_error from the Gram matrix (||wB − d||² = wGwᵀ − 2 w·dBᵀ + ||d||², no [T, D]
  /// product), max_error NaN; the per-frame solve of `stream` takes that path.
  ArkitSolveResult solve(const torch::Tensor& deltas, bool vertex_errors = true) const;
  int64_t width() const { return basis_.size(1); }

 private:
  torch::Tensor basis_, gram_;  ///< float64 [K, D] and [K, K]
  ArkitSolveOptions options_;
  double mean_diag_ = 0;
};

}  // namespace phonemenet
