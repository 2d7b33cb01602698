// Summaries of a prepared corpus (JSON for `data prepare`, text for the log).
#include <algorithm>
#include <filesystem>
#include <set>
#include <sstream>

#include "datasets/corpus.h"
#include "datasets/corpus_files.h"

namespace phonemenet {

nlohmann::json repairs_summary_json(const std::vector<nlohmann::json>& takes) {
  using nlohmann::json;
  json clamped = json::object();
  int64_t clamped_total = 0, loss = 0, dup = 0, dropped = 0, gaps = 0, filled = 0, invalid = 0, split = 0,
          masked_gaps = 0, masked_frames = 0, takes_split = 0, repaired = 0;
  json list = json::array();
  for (const json& t : takes) {
    if (t.is_null()) continue;
    ++repaired;
    const json take_clamped = t.value("clamped", json::object());
    for (const auto& [shape, n] : take_clamped.items())
      clamped[shape] = clamped.value(shape, int64_t{0}) + n.get<int64_t>();
    clamped_total += t.value("clamped_total", int64_t{0});
    loss += t.value("tracking_loss_rows", int64_t{0});
    dup += t.value("duplicate_rows", int64_t{0});
    dropped += t.value("dropped_frames", int64_t{0});
    filled += t.value("filled_frames", int64_t{0});
    invalid += t.value("invalid_frames", int64_t{0});
    masked_frames += t.value("masked_frames", int64_t{0});
    const json take_gaps = t.value("gaps", json::array());
    for (const json& g : take_gaps) {
      ++gaps;
      const std::string a = g.value("action", "");
      split += a == "split";
      masked_gaps += a == "masked";
    }
    takes_split += t.value("segments", int64_t{1}) > 1 ? 1 : 0;
    list.push_back(t);
  }
  return {{"takes_repaired", repaired},
          {"clamped", clamped},
          {"clamped_total", clamped_total},
          {"tracking_loss_rows", loss},
          {"duplicate_rows", dup},
          {"rows_removed", loss + dup},
          {"dropped_frames", dropped},
          {"gaps", gaps},
          {"filled_frames", filled},
          {"invalid_frames", invalid},
          {"gaps_split", split},
          {"gaps_masked", masked_gaps},
          {"masked_frames", masked_frames},
          {"takes_split", takes_split},
          {"takes", list}};
}

nlohmann::json corpus_summary_json(const PreparedCorpus& c) {
  using nlohmann::json;
  json j;
  j["format"] = c.format;
  j["motion"] = c.motion_kind;
  j["fps"] = c.fps;
  j["subjects"] = c.subjects.size();
  j["utterances"] = c.utterances;
  j["chunks"] = c.samples.size();
  int64_t frames = 0;
  for (const auto& s : c.samples) frames += s.num_frames();
  j["frames"] = frames;
  j["source_frames"] = c.source_frames;
  json splits = json::object();
  json per_subject = json::object();
  for (const auto& name : c.subjects) per_subject[name] = {{"train", 0}, {"val", 0}, {"test", 0}};
  for (Split sp : {Split::kTrain, Split::kVal, Split::kTest}) {
    std::set<std::string> utts, sentences;
    int64_t chunks = 0, fr = 0;
    for (size_t i = 0; i < c.samples.size(); ++i) {
      if (c.splits[i] != sp) continue;
      const Sample& s = c.samples[i];
      ++chunks;
      fr += s.num_frames();
      utts.insert(s.utterance);
      sentences.insert(corpus_detail::sentence_key(s));
      auto& cell = per_subject[c.subjects[s.subject]][split_name(sp)];
      cell = cell.get<int64_t>() + 1;
    }
    splits[split_name(sp)] = {
        {"utterances", utts.size()}, {"chunks", chunks}, {"frames", fr}, {"sentences", sentences.size()}};
  }
  j["splits"] = splits;
  j["per_subject"] = per_subject;
  j["skipped"] = c.skipped.size();
  json problems = json::array();
  for (const auto& p : c.skipped) problems.push_back({{"file", p.file}, {"reason", p.reason}});
  j["skipped_list"] = problems;
  json words = json::array();
  for (const auto& w : c.phone_split_words)
    words.push_back({{"utterance", w.utterance}, {"word", w.word}, {"frames", w.frames}});
  j["phone_split_words"] = words;
  j["phones_from_words"] = c.phones_from_words;
  j["repairs"] =
      c.repairs.is_object() && c.repairs.contains("takes_repaired") ? c.repairs : repairs_summary_json({});
  j["alignments"] = c.alignments.is_object() && c.alignments.contains("derived")
                        ? c.alignments
                        : json{{"derived", 0}, {"takes", json::array()}};
  return j;
}

std::string corpus_summary_text(const PreparedCorpus& c) {
  const nlohmann::json j = corpus_summary_json(c);
  std::ostringstream o;
  o << c.format << " corpus: " << j["subjects"] << " subjects, " << j["utterances"] << " utterances, "
    << j["chunks"] << " chunks, " << j["frames"] << " frames at " << c.fps << " fps; skipped " << j["skipped"]
    << "; " << c.phone_split_words.size() << " word(s) split at phone boundaries\n";
  for (const char* sp : {"train", "val", "test"})
    o << "  " << sp << ": " << j["splits"][sp]["utterances"] << " utterances, " << j["splits"][sp]["chunks"]
      << " chunks, " << j["splits"][sp]["sentences"] << " sentences\n";
  for (const auto& [name, v] : j["per_subject"].items())
    o << "  " << name << ": train " << v["train"] << ", val " << v["val"] << ", test " << v["test"]
      << " chunks\n";
  const nlohmann::json& r = j["repairs"];
  if (r.value("takes_repaired", 0) > 0)
    o << "  repairs in " << r["takes_repaired"] << " take(s): " << r["clamped_total"] << " values clamped, "
      << r["rows_removed"] << " rows removed (" << r["tracking_loss_rows"] << " tracking loss, "
      << r["duplicate_rows"] << " duplicates), " << r["gaps"] << " gaps (" << r["filled_frames"]
      << " frames interpolated, " << r["gaps_split"] << " split, " << r["gaps_masked"] << " masked)\n";
  const nlohmann::json& al = j["alignments"];
  if (al.value("derived", 0) > 0) {
    double worst = 0;
    for (const auto& t : al["takes"]) worst = std::max(worst, t.value("cost", 0.0));
    o << "  " << al["derived"] << " alignment(s) derived from audio and transcript (data.alignments: auto; "
      << "highest cost " << worst << ")";
    if (!al["takes"].empty() && !al["takes"][0].value("textgrid", std::string()).empty())
      o << ", TextGrids in "
        << std::filesystem::path(al["takes"][0]["textgrid"].get<std::string>())
               .parent_path()
               .parent_path()
               .string();
    o << "\n";
  }
  for (const auto& p : c.skipped) o << "  skipped " << p.file << ": " << p.reason << "\n";
  return o.str();
}

}  // namespace phonemenet
