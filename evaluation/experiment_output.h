#pragma once
/// The folders `evaluate --out` and `experiment run --out` fill. Each carries a marker file naming
/// the command that wrote it (`.phonemenet-evaluate`, `.phonemenet-experiment`, as exports carry
/// `.phonemenet-export`); an existing folder is written into only when it is empty or carries that
/// command's marker, so a table.md or results.json of the user's is never replaced:
///
///   check_report_folder(out, ReportFolder::kEvaluation, "evaluate --out");  // before any work
///   ...                                                                    // the evaluation
///   claim_report_folder(out, ReportFolder::kEvaluation, "evaluate --out");  // folder + marker
///   write_output(out + "/table.md", md, OutputLink::kReplace);
///
/// A folder written before the markers existed is recognised by what only that command writes (an
/// evaluation's results.json with its protocol, an experiment's experiment.json with its plan) and
/// claimed. The files that carry a result and a record of its inputs (evaluation_fingerprint) live
/// here too: experiment run re-evaluates a seed when they differ from what it would evaluate now.
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace phonemenet {

enum class ReportFolder {
  kEvaluation,  ///< `phonemenet evaluate` (also each seed_S/eval of an experiment)
  kExperiment,  ///< `phonemenet experiment run`
};

/// The marker's file name for `kind` (".phonemenet-evaluate" | ".phonemenet-experiment").
const char* report_folder_marker(ReportFolder kind);

/// DataError naming `what` ("evaluate --out"), the folder and a file in it when `dir` may not be
/// written by `kind`: it exists and is not a folder, or it is a folder that is not empty and neither
/// carries kind's marker nor is an earlier output of kind's from before the markers (another
/// command's marker is named). Nothing is written.
void check_report_folder(const std::string& dir, ReportFolder kind, const std::string& what);

/// check_report_folder, then creates `dir` and writes kind's marker when it has none.
void claim_report_folder(const std::string& dir, ReportFolder kind, const std::string& what);

/// Creates `dir` and writes kind's marker when it has none, without check_report_folder: for a folder
/// inside one already claimed (experiment run's seed_S/eval, which is its own).
void mark_report_folder(const std::string& dir, ReportFolder kind);

/// Content checksum of a file: "<bytes>:<fnv1a_64 hex>" (read in blocks; DataError naming the file
/// when it cannot be read).
std::string file_checksum(const std::string& path);

/// Why a seed's evaluation in `results_path` must be redone for the inputs `want` (an object whose
/// "fingerprint" hashes the rest; see experiment_runner.cpp), "" when it is up to date. `have` gets
/// the parsed results.json. Reasons name what changed ("the spec's evaluate section changed
/// (samples 2 -> 4)", "method b was removed", "checkpoint seed_0/a/... changed"), or that the file
/// is missing, does not parse, or lacks its record of inputs or one of `rows` in "methods" (damaged).
std::string evaluation_staleness(const std::string& results_path, const nlohmann::json& want,
                                 const std::vector<std::string>& rows, nlohmann::json& have);

}  // namespace phonemenet
