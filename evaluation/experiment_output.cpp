// The folders `evaluate` and `experiment run` write, and the record of a seed's evaluation inputs
// (experiment_output.h).
#include "evaluation/experiment_output.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <set>
#include <vector>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

namespace experiment_output_detail {

namespace fs = std::filesystem;

const char* command_name(ReportFolder kind) {
  return kind == ReportFolder::kEvaluation ? "phonemenet evaluate" : "phonemenet experiment run";
}

/// The names the command writes at the top of its folder (the ones a user's file is most likely to
/// share, named first in the refusal).
std::vector<std::string> written_names(ReportFolder kind) {
  if (kind == ReportFolder::kEvaluation)
    return {"table.md", "results.json",      "table.csv",      "plots.json",
            "view",     "lve_per_frame.png", "lip_opening.png"};
  return {"table.md", "results.json", "table.csv", "experiment.json", "figures", "corpus", "cache"};
}

nlohmann::json parse_json_file(const fs::path& p) {
  std::error_code ec;
  if (!fs::is_regular_file(p, ec)) return nlohmann::json();
  try {
    return nlohmann::json::parse(read_file_bytes(p.string()), nullptr, false);
  } catch (const Error&) {
    return nlohmann::json();
  }
}

/// An output of `kind` written before the markers existed: what only that command writes.
bool earlier_output(const fs::path& dir, ReportFolder kind) {
  if (kind == ReportFolder::kEvaluation) {
    const nlohmann::json r = parse_json_file(dir / "results.json");
    return r.is_object() && r.contains("methods") && r["methods"].is_object() && r.contains("protocol") &&
           r.contains("sequences") && r.contains("frames");
  }
  const nlohmann::json e = parse_json_file(dir / "experiment.json");
  return e.is_object() && e.contains("spec") && e.contains("scale") && e.contains("seeds") &&
         e.contains("jobs");
}

std::string marker_text(ReportFolder kind) {
  if (kind == ReportFolder::kEvaluation)
    return "written by phonemenet evaluate: its table.md, table.csv, results.json, plots and view/ are "
           "replaced by the next evaluate into this folder\n";
  return "written by phonemenet experiment run: its runs, per-seed evaluations, table.md, table.csv, "
         "results.json and figures/ are reused or replaced by the next experiment run into this folder\n";
}

}  // namespace experiment_output_detail

const char* report_folder_marker(ReportFolder kind) {
  return kind == ReportFolder::kEvaluation ? ".phonemenet-evaluate" : ".phonemenet-experiment";
}

void check_report_folder(const std::string& dir, ReportFolder kind, const std::string& what) {
  namespace fs = std::filesystem;
  namespace d = experiment_output_detail;
  if (dir.empty()) throw ConfigError(what + ": the output folder is empty");
  std::error_code ec;
  const fs::path p(dir);
  if (!fs::exists(p, ec)) return;
  if (!fs::is_directory(p, ec)) throw DataError(what + " " + dir + ": exists and is not a folder");
  const ReportFolder other =
      kind == ReportFolder::kEvaluation ? ReportFolder::kExperiment : ReportFolder::kEvaluation;
  if (fs::exists(p / report_folder_marker(kind), ec)) return;
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(p, ec)) names.push_back(e.path().filename().string());
  if (ec) throw DataError(what + " " + dir + ": cannot list the folder: " + ec.message());
  if (names.empty()) return;
  const std::string advice = "; choose an empty or new folder (nothing was written)";
  if (fs::exists(p / report_folder_marker(other), ec))
    throw DataError(what + " " + dir + ": the folder was written by " + d::command_name(other) + " (" +
                    report_folder_marker(other) + "), not by " + d::command_name(kind) +
                    ", whose table.md and results.json would replace its own" + advice);
  if (d::earlier_output(p, kind)) return;
  std::sort(names.begin(), names.end());
  std::string shown = names.front();
  for (const auto& n : d::written_names(kind))
    if (std::find(names.begin(), names.end(), n) != names.end()) {
      shown = n;
      break;
    }
  throw DataError(what + " " + dir + ": the folder holds " + quote((p / shown).string()) +
                  " and was not written by " + d::command_name(kind) + " (it has no " +
                  report_folder_marker(kind) + "), so its files may be yours; " + d::command_name(kind) +
                  " writes table.md, table.csv and results.json there" + advice);
}

void claim_report_folder(const std::string& dir, ReportFolder kind, const std::string& what) {
  check_report_folder(dir, kind, what);
  mark_report_folder(dir, kind);
}

void mark_report_folder(const std::string& dir, ReportFolder kind) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw DataError(dir + ": cannot create the output folder: " + ec.message());
  const std::string marker = (fs::path(dir) / report_folder_marker(kind)).string();
  if (!fs::exists(marker, ec))
    write_output(marker, experiment_output_detail::marker_text(kind), OutputLink::kReplace);
}

std::string file_checksum(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DataError(path + ": cannot open for reading (its checksum)");
  std::vector<char> block(1 << 20);
  uint64_t h = fnv1a_64(std::string());
  uint64_t size = 0;
  while (in) {
    in.read(block.data(), static_cast<std::streamsize>(block.size()));
    const std::streamsize n = in.gcount();
    if (n <= 0) break;
    h = fnv1a_64(block.data(), static_cast<size_t>(n), h);
    size += static_cast<uint64_t>(n);
  }
  if (in.bad()) throw DataError(path + ": read failed (its checksum)");
  return std::to_string(size) + ":" + hex64(h);
}

namespace experiment_output_detail {

std::string scalar_text(const nlohmann::json& v) {
  return v.is_null() ? "none" : v.dump();
}

/// What differs between the recorded inputs `have` and `want` (experiment_runner.cpp's layout).
std::vector<std::string> input_changes(const nlohmann::json& have, const nlohmann::json& want) {
  std::vector<std::string> why;
  auto section = [](const nlohmann::json& j, const char* key) {
    return j.contains(key) && j[key].is_object() ? j[key] : nlohmann::json::object();
  };
  {
    const nlohmann::json h = section(have, "evaluate"), w = section(want, "evaluate");
    std::vector<std::string> keys;
    for (const auto& [k, v] : w.items())
      if (!h.contains(k) || h[k] != v)
        keys.push_back(k + " " + scalar_text(h.value(k, nlohmann::json())) + " -> " + v.dump());
    for (const auto& [k, v] : h.items())
      if (!w.contains(k)) keys.push_back(k + " " + v.dump() + " -> none");
    if (!keys.empty()) why.push_back("the spec's evaluate section changed (" + join(keys, ", ") + ")");
  }
  if (have.value("config", std::string()) != want.value("config", std::string()))
    why.push_back("the evaluation config changed (the scale's config or a --set)");
  bool methods_changed = false;
  {
    const nlohmann::json h = section(have, "methods"), w = section(want, "methods");
    for (const auto& [name, m] : h.items())
      if (!w.contains(name)) {
        why.push_back("method " + name + " was removed");
        methods_changed = true;
      }
    for (const auto& [name, m] : w.items()) {
      if (!h.contains(name)) {
        why.push_back("method " + name + " was added");
        methods_changed = true;
        continue;
      }
      for (const auto& [k, v] : m.items())
        if (!h[name].contains(k) || h[name][k] != v) {
          why.push_back("method " + name + "'s " + k + " changed");
          methods_changed = true;
        }
    }
  }
  {
    const nlohmann::json h = section(have, "checkpoints"), w = section(want, "checkpoints");
    for (const auto& [file, sum] : w.items())
      if (h.contains(file) && h[file] != sum) why.push_back("checkpoint " + file + " changed");
    if (!methods_changed) {  // a method's own checkpoints come and go with it
      for (const auto& [file, sum] : w.items())
        if (!h.contains(file)) why.push_back("checkpoint " + file + " is new");
      for (const auto& [file, sum] : h.items())
        if (!w.contains(file)) why.push_back("checkpoint " + file + " is gone");
    }
  }
  return why;
}

}  // namespace experiment_output_detail

std::string evaluation_staleness(const std::string& results_path, const nlohmann::json& want,
                                 const std::vector<std::string>& rows, nlohmann::json& have) {
  namespace fs = std::filesystem;
  have = nlohmann::json();
  std::error_code ec;
  if (!fs::exists(results_path, ec)) return "it has no results.json yet";
  try {
    have = nlohmann::json::parse(read_file_bytes(results_path), nullptr, false);
  } catch (const Error& e) {
    return results_path + " cannot be read (" + e.what() + ")";
  }
  if (have.is_discarded() || !have.is_object()) {
    have = nlohmann::json();
    return results_path + " is damaged (not a JSON object: cut short?)";
  }
  if (!have.contains("methods") || !have["methods"].is_object())
    return results_path + " is damaged (no \"methods\")";
  if (!have.contains("inputs") || !have["inputs"].is_object() || !have["inputs"].contains("fingerprint"))
    return results_path + " has no record of its inputs (written by an earlier version, or interrupted)";
  const nlohmann::json& recorded = have["inputs"];
  if (recorded["fingerprint"] != want.at("fingerprint")) {
    const std::vector<std::string> why = experiment_output_detail::input_changes(recorded, want);
    return why.empty() ? "its inputs changed" : join(why, "; ");
  }
  for (const auto& r : rows)
    if (!have["methods"].contains(r) || !have["methods"][r].is_object() ||
        !have["methods"][r].contains("per_sequence"))
      return results_path + " is damaged (no row " + quote(r) + " in \"methods\")";
  return "";
}

}  // namespace phonemenet
