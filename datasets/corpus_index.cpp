// Corpus indexing: the files of every utterance of the arkit/beat, meshes and vocaset layouts.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <filesystem>
#include <map>
#include <set>

#include "datasets/corpus.h"
#include "datasets/corpus_files.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

namespace corpus_index_detail {

namespace fs = std::filesystem;
using corpus_detail::CorpusYaml;
using corpus_detail::has_ext;
using corpus_detail::is_mesh_file;
using corpus_detail::is_take_folder;
using corpus_detail::list_dir;
using corpus_detail::motion_exts;

bool ends_with_ci(const std::string& s, const std::string& suffix) {
  const std::string l = to_lower(s);
  return l.size() >= suffix.size() && l.compare(l.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::string names(const std::vector<fs::path>& files) {
  std::vector<std::string> n;
  for (const auto& f : files) n.push_back(f.filename().string());
  return join(n, ", ");
}

// One take folder as the app exports it (datasets/README.md, "Live Link Face export folders"). Returns
// true when it became an utterance.
bool index_take_folder(const fs::path& dir, const std::string& subject, const DataConfig& data,
                       CorpusIndex& idx) {
  std::vector<fs::path> plain, cal, raw, movies, wavs, txts, tgs;
  fs::path take_json;
  for (const fs::path& f : list_dir(dir, false)) {
    const std::string name = to_lower(f.filename().string());
    const std::string stem = f.stem().string();
    if (name == "take.json") take_json = f;
    if (has_ext(f, ".csv")) {
      if (name == "frame_log.csv" || ends_with_ci(stem, "_neutral")) continue;  // not the performance
      (ends_with_ci(stem, "_cal") ? cal : ends_with_ci(stem, "_raw") ? raw : plain).push_back(f);
    }
    if (has_ext(f, ".mov") || has_ext(f, ".mp4")) movies.push_back(f);
    if (has_ext(f, ".wav") || has_ext(f, ".flac")) wavs.push_back(f);
    if (has_ext(f, ".txt")) txts.push_back(f);
    if (has_ext(f, ".textgrid")) tgs.push_back(f);
  }
  const std::string id = subject + "/" + dir.filename().string();
  if (!take_json.empty()) {
    idx.source_files.push_back(take_json.string());
    try {
      const nlohmann::json j = nlohmann::json::parse(read_file_bytes(take_json.string()));
      if (!j.is_object()) throw DataError("expected a JSON object");
    } catch (const std::exception& e) {
      idx.problems.push_back({take_json.string(), "unreadable take metadata: " + describe_exception(e)});
      return false;
    }
  }
  const std::vector<fs::path>& csvs = !plain.empty() ? plain : !cal.empty() ? cal : raw;
  if (csvs.empty()) {
    idx.skipped.push_back(
        {dir.string(), "take " + id + " has no blendshape CSV (a MetaHuman Animator take?)"});
    return false;
  }
  if (csvs.size() > 1) {
    idx.problems.push_back(
        {dir.string(), "several blendshape CSVs, cannot tell which is the take: " + names(csvs)});
    return false;
  }
  const fs::path csv = csvs.front();
  // Partners: the one with the CSV's stem, else the only one of its kind.
  auto partner = [&](const std::vector<fs::path>& found, const char* what, fs::path* out) {
    for (const auto& f : found)
      if (f.stem() == csv.stem()) return *out = f, true;
    if (found.size() > 1) {
      idx.problems.push_back({dir.string(), std::string("several ") + what + ", none named after " +
                                                csv.filename().string() + ": " + names(found)});
      return false;
    }
    if (found.size() == 1) *out = found.front();
    return true;
  };
  fs::path tg, txt, wav, movie;
  if (!partner(tgs, "TextGrids", &tg) || !partner(txts, "transcripts (.txt)", &txt) ||
      !partner(wavs, "audio files", &wav) || !partner(movies, "videos", &movie))
    return false;
  const fs::path audio = !wav.empty() ? wav : movie;
  if (tg.empty()) {
    if (txt.empty()) {
      idx.skipped.push_back({dir.string(), "take " + id + " has no transcript (.txt) and no TextGrid"});
      return false;
    }
    if (audio.empty()) {
      idx.skipped.push_back(
          {dir.string(), "take " + id + " has a transcript but no audio (.mov or .wav) to align it to"});
      return false;
    }
    if (data.alignments != "auto") {
      idx.problems.push_back(
          {csv.string(), "no TextGrid for take " + id + " (set data.alignments: auto to align " +
                             txt.filename().string() + " to " + audio.filename().string() + ")"});
      return false;
    }
  }
  UtteranceFiles u{id, subject, csv.string(), tg.string(), txt.string(), audio.string()};
  idx.utterances.push_back(u);
  for (const auto& s : {u.motion, u.textgrid, u.transcript, u.audio})
    if (!s.empty()) idx.source_files.push_back(s);
  return true;
}

void index_take_corpus(const DataConfig& data, const CorpusYaml& yaml, CorpusIndex& idx) {
  const fs::path root(data.root);
  const fs::path sdir = fs::is_directory(root / "subjects") ? root / "subjects" : root;
  const std::string mext = motion_exts(data.format)[0];
  const std::set<std::string> wanted(data.subjects.begin(), data.subjects.end());
  const bool llf = data.format == "arkit";
  std::set<std::string> seen;
  // Take folders directly under the root: one subject, named by corpus.yaml or the root folder.
  std::string root_subject =
      yaml.subject.empty() ? fs::absolute(root).lexically_normal().filename().string() : yaml.subject;
  if (root_subject.empty()) root_subject = "subject";
  const bool root_wanted = wanted.empty() || wanted.count(root_subject);
  bool root_folders = false;  // take folders of the root subject were found
  int64_t root_takes = 0;
  for (const fs::path& dir : list_dir(sdir, true)) {
    if (llf && is_take_folder(dir)) {
      if (!root_wanted) continue;
      root_folders = true;
      seen.insert(root_subject);
      root_takes += index_take_folder(dir, root_subject, data, idx) ? 1 : 0;
      continue;
    }
    const std::string subject = dir.filename().string();
    if (!wanted.empty() && !wanted.count(subject)) continue;
    seen.insert(subject);
    int64_t count = 0;
    if (llf)
      for (const fs::path& take : list_dir(dir, true))
        if (is_take_folder(take)) count += index_take_folder(take, subject, data, idx) ? 1 : 0;
    std::map<std::string, std::map<std::string, std::string>> by_stem;  // stem -> ext -> path
    for (const fs::path& f : list_dir(dir, false)) {
      std::string ext = to_lower(f.extension().string());
      if (ext == mext || ext == ".textgrid" || ext == ".txt" || ext == ".wav" || ext == ".flac")
        by_stem[f.stem().string()][ext] = f.string();
    }
    for (const auto& [stem, files] : by_stem) {
      auto get = [&](const std::string& e) {
        auto it = files.find(e);
        return it == files.end() ? std::string() : it->second;
      };
      const std::string motion = get(mext), tg = get(".textgrid"), txt = get(".txt");
      const std::string audio = !get(".wav").empty() ? get(".wav") : get(".flac");
      if (motion.empty() && tg.empty()) {
        if (!txt.empty())
          idx.problems.push_back({txt, "transcript without a " + mext + " take and a .TextGrid"});
        continue;
      }
      if (motion.empty()) {
        idx.problems.push_back({tg, "TextGrid without a matching " + mext + " take"});
        continue;
      }
      std::string used_audio;
      if (tg.empty()) {
        if (data.alignments != "auto") {
          idx.problems.push_back(
              {motion, "missing TextGrid " + quote(stem + ".TextGrid") + " for this take" +
                           (!txt.empty() && !audio.empty() ? " (or set data.alignments: auto)" : "")});
          continue;
        }
        if (txt.empty() || audio.empty()) {
          idx.problems.push_back({motion, "missing TextGrid " + quote(stem + ".TextGrid") + ", and no " +
                                              (txt.empty() ? "transcript " + quote(stem + ".txt")
                                                           : "audio " + quote(stem + ".wav")) +
                                              " to align (data.alignments: auto)"});
          continue;
        }
        used_audio = audio;
      }
      UtteranceFiles u{subject + "/" + stem, subject, motion, tg, txt, used_audio};
      idx.utterances.push_back(u);
      for (const auto& s : {motion, tg, txt, used_audio})
        if (!s.empty()) idx.source_files.push_back(s);
      ++count;
    }
    if (count == 0)
      idx.problems.push_back({dir.string(), "subject " + quote(subject) + " has no utterances"});
  }
  if (root_folders && root_takes == 0)
    idx.problems.push_back({sdir.string(), "subject " + quote(root_subject) + " has no usable take folder"});
  for (const auto& s : wanted)
    if (!seen.count(s))
      idx.problems.push_back(
          {(sdir / s).string(), "subject " + quote(s) + " listed in data.subjects not found"});
}

void index_mesh_corpus(const DataConfig& data, const CorpusYaml& yaml, CorpusIndex& idx) {
  const fs::path root(data.root);
  for (const char* n : {"neutral.obj", "neutral.ply", "neutral.off", "neutral.npy"})
    if (fs::exists(root / n)) {
      idx.neutral = (root / n).string();
      break;
    }
  if (idx.neutral.empty())
    throw DataError(root.string() + ": meshes corpus without neutral.obj (or .ply/.npy)");
  idx.source_files.push_back(idx.neutral);
  std::string subject =
      yaml.subject.empty() ? fs::absolute(root).lexically_normal().filename().string() : yaml.subject;
  if (subject.empty()) subject = "subject";
  if (!data.subjects.empty() &&
      std::find(data.subjects.begin(), data.subjects.end(), subject) == data.subjects.end())
    throw DataError(root.string() + ": data.subjects does not list the corpus' only subject " +
                    quote(subject));
  std::map<std::string, std::string> motions, tgs, txts;
  for (const fs::path& d : list_dir(root, true)) {
    bool frames = false;
    for (const auto& f : list_dir(d, false)) frames = frames || is_mesh_file(f);
    if (frames) motions[d.filename().string()] = d.string();
  }
  for (const fs::path& f : list_dir(root, false)) {
    const std::string stem = f.stem().string();
    if (has_ext(f, ".npy") && stem != "neutral") motions[stem] = f.string();
    if (has_ext(f, ".textgrid")) tgs[stem] = f.string();
    if (has_ext(f, ".txt")) txts[stem] = f.string();
  }
  for (const auto& [stem, tg] : tgs)
    if (!motions.count(stem)) idx.problems.push_back({tg, "TextGrid without a matching mesh sequence"});
  for (const auto& [stem, m] : motions) {
    auto tg = tgs.find(stem);
    auto txt = txts.find(stem);
    std::string audio;
    for (const char* e : {".wav", ".flac"})
      if (audio.empty() && fs::is_regular_file(root / (stem + e))) audio = (root / (stem + e)).string();
    if (tg == tgs.end() && !(data.alignments == "auto" && txt != txts.end() && !audio.empty())) {
      idx.problems.push_back(
          {m, "missing TextGrid " + quote(stem + ".TextGrid") + " for this mesh sequence" +
                  (data.alignments == "auto" ? " (and no transcript and audio to align)" : "")});
      continue;
    }
    const std::string tg_file = tg == tgs.end() ? "" : tg->second;
    idx.utterances.push_back({subject + "/" + stem, subject, m, tg_file, txt == txts.end() ? "" : txt->second,
                              tg_file.empty() ? audio : ""});
    if (tg_file.empty()) idx.source_files.push_back(audio);
    if (fs::is_directory(m)) {
      for (const auto& f : list_dir(m, false))
        if (is_mesh_file(f)) idx.source_files.push_back(f.string());
    } else {
      idx.source_files.push_back(m);
    }
    if (!tg_file.empty()) idx.source_files.push_back(tg_file);
    if (txt != txts.end()) idx.source_files.push_back(txt->second);
  }
  if (idx.utterances.empty())
    idx.problems.push_back({root.string(), "subject " + quote(subject) + " has no utterances"});
}

void index_vocaset(const DataConfig& data, CorpusIndex& idx) {
  const fs::path root(data.root);
  const fs::path vdir = root / "vertices_npy";
  if (!fs::is_directory(vdir))
    throw DataError(root.string() + ": vocaset corpus without a vertices_npy/ folder");
  const std::set<std::string> wanted(data.subjects.begin(), data.subjects.end());
  std::set<std::string> seen;
  std::map<std::string, int64_t> per_subject;
  for (const fs::path& f : list_dir(vdir, false)) {
    if (!has_ext(f, ".npy")) continue;
    const std::string stem = f.stem().string();
    const size_t us = stem.rfind('_');
    if (us == std::string::npos || us == 0 || us + 1 == stem.size()) {
      idx.problems.push_back({f.string(), "file name is not <subject>_<sentence>.npy"});
      continue;
    }
    const std::string subject = stem.substr(0, us), sentence = stem.substr(us + 1);
    if (!wanted.empty() && !wanted.count(subject)) continue;
    seen.insert(subject);
    if (!idx.templates.count(subject)) {
      const std::string t = vocaset_template_file(data.root, subject);
      if (!t.empty()) {
        idx.templates[subject] = t;
        idx.source_files.push_back(t);
      }
    }
    if (!idx.templates.count(subject)) {
      idx.problems.push_back(
          {f.string(), "no template templates/" + subject + ".obj|.ply|.npy for subject " + quote(subject)});
      continue;
    }
    const fs::path tg = root / "textgrids" / (stem + ".TextGrid");
    const fs::path txt = root / "transcripts" / (stem + ".txt");
    UtteranceFiles u{subject + "/" + sentence,
                     subject,
                     f.string(),
                     fs::exists(tg) ? tg.string() : "",
                     fs::exists(txt) ? txt.string() : "",
                     ""};
    const fs::path wav = root / "wav" / (stem + ".wav");
    if (u.textgrid.empty() && !u.transcript.empty() && data.alignments == "auto" && fs::exists(wav))
      idx.source_files.push_back(wav.string());  // aligned from it
    idx.utterances.push_back(u);
    for (const auto& s : {u.motion, u.textgrid, u.transcript})
      if (!s.empty()) idx.source_files.push_back(s);
    ++per_subject[subject];
  }
  for (const auto& s : wanted)
    if (!seen.count(s))
      idx.problems.push_back(
          {(vdir / (s + "_*.npy")).string(), "subject " + quote(s) + " listed in data.subjects not found"});
}

}  // namespace corpus_index_detail

std::string vocaset_template_file(const std::string& root, const std::string& subject) {
  namespace fs = std::filesystem;
  for (const char* e : {".obj", ".ply", ".off", ".npy"}) {
    const fs::path t = fs::path(root) / "templates" / (subject + e);
    if (fs::exists(t)) return t.string();
  }
  return "";
}

CorpusIndex index_corpus(const DataConfig& data) {
  namespace fs = std::filesystem;
  CorpusIndex idx;
  idx.root = data.root;
  idx.format = data.format;
  if (data.root.empty() || !fs::is_directory(data.root))
    throw DataError("data.root " + quote(data.root) + " is not a directory");
  const corpus_detail::CorpusYaml yaml = corpus_detail::read_corpus_yaml(data.root);
  if (!yaml.file.empty()) idx.source_files.push_back(yaml.file);
  if (yaml.incomplete)
    throw DataError(
        yaml.file + ":" + std::to_string(yaml.complete_line) +
        ": complete: false: the corpus was not finished (a `data synth` stopped before the end?); "
        "write it again (data synth --force) or set complete: true if the files are all there");
  static const std::set<std::string> known{"arkit", "beat", "meshes", "vocaset"};
  if (known.count(yaml.format) && yaml.format != data.format)
    throw DataError(yaml.file + ": corpus format " + quote(yaml.format) + " but data.format is " +
                    quote(data.format));
  if (data.format == "arkit" || data.format == "beat") {
    corpus_index_detail::index_take_corpus(data, yaml, idx);
    idx.source_fps = data.format == "beat" ? (data.source_fps > 0 ? data.source_fps
                                              : yaml.fps > 0      ? yaml.fps
                                                                  : 60)
                                           : 0;
  } else if (data.format == "meshes") {
    corpus_index_detail::index_mesh_corpus(data, yaml, idx);
    idx.source_fps = data.source_fps > 0 ? data.source_fps : yaml.fps;
  } else if (data.format == "vocaset") {
    corpus_index_detail::index_vocaset(data, idx);
    idx.source_fps = data.source_fps > 0 ? data.source_fps : yaml.fps > 0 ? yaml.fps : 60;
  } else {
    throw DataError("data.format: unknown corpus format " + quote(data.format));
  }
  idx.timecode_fps = data.timecode_fps > 0   ? data.timecode_fps
                     : yaml.timecode_fps > 0 ? yaml.timecode_fps
                                             : 60;
  idx.split_file = resolve_split_file(data);
  std::set<std::string> subjects;
  for (const auto& u : idx.utterances) subjects.insert(u.subject);
  idx.subjects.assign(subjects.begin(), subjects.end());
  std::sort(idx.utterances.begin(), idx.utterances.end(),
            [](const UtteranceFiles& a, const UtteranceFiles& b) { return a.id < b.id; });
  std::sort(idx.source_files.begin(), idx.source_files.end());
  if (idx.utterances.empty() && idx.problems.empty())
    throw DataError(data.root + ": no utterances found for format " + quote(data.format));
  return idx;
}

}  // namespace phonemenet
