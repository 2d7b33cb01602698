#include "phonemenet/export/arkit_solve.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "datasets/rig.h"
#include "phonemenet/core/errors.h"

namespace phonemenet {

ArkitSolveResult solve_arkit_weights(const torch::Tensor& deltas, const BlendshapeRig& rig,
                                     const ArkitSolveOptions& options) {
  if (deltas.dim() != 2 || deltas.size(1) != rig.basis().size(1)) {
    throw DataError("arkit solve: deltas must be [T, " + std::to_string(rig.basis().size(1)) + "] for rig '" +
                    rig.name() + "', got " + std::to_string(deltas.dim()) + "-d with width " +
                    (deltas.dim() == 2 ? std::to_string(deltas.size(1)) : std::string("?")));
  }
  return solve_arkit_weights(deltas, rig.basis(), options);
}

ArkitSolveResult solve_arkit_weights(const torch::Tensor& deltas, const torch::Tensor& basis,
                                     const ArkitSolveOptions& options) {
  return ArkitSolver(basis, options).solve(deltas);
}

ArkitSolver::ArkitSolver(const BlendshapeRig& rig, ArkitSolveOptions options)
    : ArkitSolver(rig.basis(), options) {}

ArkitSolver::ArkitSolver(const torch::Tensor& basis, ArkitSolveOptions options) : options_(options) {
  if (basis.dim() != 2) throw DataError("arkit solve: the basis must be [K, D]");
  if (!(options.smoothing >= 0) || options.sweeps < 1 || !(options.tolerance >= 0)) {
    throw DataError("arkit solve: smoothing and tolerance must be >= 0 and sweeps >= 1");
  }
  basis_ = basis.to(torch::kCPU, torch::kFloat64).contiguous();
  gram_ = torch::mm(basis_, basis_.t()).contiguous();  // [K, K]
  const int64_t K = basis_.size(0);
  const double* G = gram_.data_ptr<double>();
  for (int64_t i = 0; i < K; ++i) mean_diag_ += G[i * K + i];
  mean_diag_ /= static_cast<double>(std::max<int64_t>(K, 1));
}

ArkitSolveResult ArkitSolver::solve(const torch::Tensor& deltas, bool vertex_errors) const {
  if (deltas.dim() != 2 || deltas.size(1) != basis_.size(1)) {
    throw DataError("arkit solve: deltas [T, D] and basis [K, D] must share D");
  }
  if (!torch::isfinite(deltas).all().item<bool>()) throw DataError("arkit solve: deltas contain NaN or Inf");
  const int64_t T = deltas.size(0), K = basis_.size(0);
  const torch::Tensor& b = basis_;
  torch::Tensor d = deltas.to(torch::kCPU, torch::kFloat64).contiguous();
  torch::Tensor proj = torch::mm(d, b.t()).contiguous();  // [T, K]
  const double* G = gram_.data_ptr<double>();
  const double* H = proj.data_ptr<double>();
  const double lambda = options_.smoothing * mean_diag_;

  std::vector<double> w(static_cast<size_t>(T * K), 0.0), gw(static_cast<size_t>(T * K), 0.0);
  ArkitSolveResult result;
  for (int64_t sweep = 0; sweep < options_.sweeps; ++sweep) {
    double moved = 0;
    for (int64_t i = 0; i < K; ++i) {
      const double gii = G[i * K + i];
      if (gii <= 0) continue;  // absent shape: stays 0
      for (int64_t parity = 0; parity < 2; ++parity) {
        for (int64_t t = parity; t < T; t += 2) {
          double* wt = &w[static_cast<size_t>(t * K)];
          double* gt = &gw[static_cast<size_t>(t * K)];
          double num = H[t * K + i] - gt[i] + gii * wt[i];
          double den = gii;
          if (lambda > 0) {
            if (t > 0) num += lambda * w[static_cast<size_t>((t - 1) * K + i)], den += lambda;
            if (t + 1 < T) num += lambda * w[static_cast<size_t>((t + 1) * K + i)], den += lambda;
          }
          const double next = std::clamp(num / den, 0.0, 1.0);
          const double delta = next - wt[i];
          if (delta == 0) continue;
          wt[i] = next;
          for (int64_t j = 0; j < K; ++j) gt[j] += delta * G[j * K + i];
          moved = std::max(moved, std::abs(delta));
        }
      }
    }
    result.sweeps = sweep + 1;
    if (moved <= options_.tolerance) break;
  }
  torch::Tensor weights = torch::from_blob(w.data(), {T, K}, torch::kFloat64).clone();
  result.weights = weights.to(torch::kFloat32);
  if (T > 0 && d.size(1) % 3 == 0 && !vertex_errors) {
    const double n = static_cast<double>(T) * static_cast<double>(d.size(1) / 3);  // frames × vertices
    const double dd = d.pow(2).sum().item<double>();
    const double wgw = (torch::mm(weights, gram_) * weights).sum().item<double>();
    const double wh = (weights * proj).sum().item<double>();
    result.rms_error = std::sqrt(std::max(0.0, wgw - 2 * wh + dd) / n);
    result.max_error = std::numeric_limits<double>::quiet_NaN();
    const double rms_mag = std::sqrt(dd / n);
    result.relative_error = rms_mag > 0 ? result.rms_error / rms_mag : 0.0;
  } else if (T > 0 && d.size(1) % 3 == 0) {
    torch::Tensor err = (torch::mm(weights, b) - d).view({T, -1, 3}).norm(2, -1);  // [T, Vm]
    torch::Tensor mag = d.view({T, -1, 3}).norm(2, -1);
    result.rms_error = err.pow(2).mean().sqrt().item<double>();
    result.max_error = err.numel() ? err.max().item<double>() : 0.0;
    const double rms_mag = mag.pow(2).mean().sqrt().item<double>();
    result.relative_error = rms_mag > 0 ? result.rms_error / rms_mag : 0.0;
  }
  return result;
}

}  // namespace phonemenet
