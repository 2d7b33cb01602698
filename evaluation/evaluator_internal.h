#pragma once
/// What evaluator.cpp (the scoring loop), evaluation_report.cpp (table.md, table.csv, results.json,
/// plots, the CLI summary) and evaluation_view.cpp (OUT/view/) share. Not installed
/// (cmake/PhonemenetInstall.cmake leaves *_internal.h out); the library's interface is evaluator.h.
#include <nlohmann/json.hpp>

#include <string>
#include <utility>
#include <vector>

#include "evaluation/evaluator.h"

namespace phonemenet {
namespace evaluator_detail {

/// "N/A" for NaN, else %.4g.
std::string format_value(double v);

/// Renders the plot data (per-frame lip error and lip opening of the plotted utterances) with
/// matplotlib into options.out; the PNG paths, or none and `warning` when it fails.
std::vector<std::string> render_plots(const EvaluationResult& result, const EvaluateOptions& options,
                                      const nlohmann::json& plot_seqs, double fps,
                                      const std::string& length_unit, bool lipsync, std::string& warning);

/// What the CLI prints: paths, warnings and the key numbers (kMetricSummary) of every method.
nlohmann::json summary_json(const EvaluationResult& result, const EvaluateOptions& options,
                            const nlohmann::json& results, const std::vector<std::string>& plots,
                            const std::vector<std::string>& warnings, bool lipsync);

/// The first test utterance as every method made it, for `phonemenet view EVAL_DIR` (write_view).
struct ViewTake {
  bool active = false;
  TestSequence seq;
  torch::Tensor gt;                                          ///< [T, V*3]
  std::vector<std::pair<std::string, torch::Tensor>> preds;  ///< sample 0 of each method [T, V*3]
  std::vector<nlohmann::json> metrics;                       ///< kMetricView numbers of each, as reported
};

/// OUT/view/: the rig as a .glb (its neutral and 52 ARKit targets), each method's and GT's weights
/// (the rig's ARKit solve of the deltas, JSON [T][52]), the utterance's phones (TextGrid) and flite
/// speech with that timing, and view.json naming the panels with their numbers. "" or a warning.
std::string write_view(const std::string& dir, const EvalSpace& space, const ViewTake& v, int fps);

}  // namespace evaluator_detail
}  // namespace phonemenet
