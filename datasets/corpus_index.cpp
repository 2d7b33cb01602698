// Corpus indexing: the files of every utterance of the arkit/beat, meshes and vocaset layouts.
#include <algorithm>
#include <filesystem>
#include <map>
#include <set>

#include "datasets/corpus.h"
#include "datasets/corpus_files.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

namespace corpus_index_detail {

namespace fs = std::filesystem;
using corpus_detail::CorpusYaml;
using corpus_detail::has_ext;
using corpus_detail::is_mesh_file;
using corpus_detail::list_dir;
using corpus_detail::motion_exts;

void index_take_corpus(const DataConfig& data, CorpusIndex& idx) {
  const fs::path root(data.root);
  const fs::path sdir = fs::is_directory(root / "subjects") ? root / "subjects" : root;
  const std::string mext = motion_exts(data.format)[0];
  const std::set<std::string> wanted(data.subjects.begin(), data.subjects.end());
  std::set<std::string> seen;
  for (const fs::path& dir : list_dir(sdir, true)) {
    const std::string subject = dir.filename().string();
    if (!wanted.empty() && !wanted.count(subject)) continue;
    seen.insert(subject);
    std::map<std::string, std::map<std::string, std::string>> by_stem;  // stem -> ext -> path
    for (const fs::path& f : list_dir(dir, false)) {
      std::string ext = to_lower(f.extension().string());
      if (ext == mext || ext == ".textgrid" || ext == ".txt") by_stem[f.stem().string()][ext] = f.string();
    }
    int64_t count = 0;
    for (const auto& [stem, files] : by_stem) {
      auto get = [&](const std::string& e) {
        auto it = files.find(e);
        return it == files.end() ? std::string() : it->second;
      };
      const std::string motion = get(mext), tg = get(".textgrid"), txt = get(".txt");
      if (motion.empty() && tg.empty()) {
        idx.problems.push_back({txt, "transcript without a " + mext + " take and a .TextGrid"});
        continue;
      }
      if (motion.empty()) {
        idx.problems.push_back({tg, "TextGrid without a matching " + mext + " take"});
        continue;
      }
      if (tg.empty()) {
        idx.problems.push_back({motion, "missing TextGrid " + quote(stem + ".TextGrid") + " for this take"});
        continue;
      }
      UtteranceFiles u{subject + "/" + stem, subject, motion, tg, txt};
      idx.utterances.push_back(u);
      for (const auto& s : {motion, tg, txt})
        if (!s.empty()) idx.source_files.push_back(s);
      ++count;
    }
    if (count == 0)
      idx.problems.push_back({dir.string(), "subject " + quote(subject) + " has no utterances"});
  }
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
    if (tg == tgs.end()) {
      idx.problems.push_back(
          {m, "missing TextGrid " + quote(stem + ".TextGrid") + " for this mesh sequence"});
      continue;
    }
    auto txt = txts.find(stem);
    idx.utterances.push_back(
        {subject + "/" + stem, subject, m, tg->second, txt == txts.end() ? "" : txt->second});
    if (fs::is_directory(m)) {
      for (const auto& f : list_dir(m, false))
        if (is_mesh_file(f)) idx.source_files.push_back(f.string());
    } else {
      idx.source_files.push_back(m);
    }
    idx.source_files.push_back(tg->second);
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
      for (const char* e : {".obj", ".ply", ".off", ".npy"}) {
        const fs::path t = root / "templates" / (subject + e);
        if (fs::exists(t)) {
          idx.templates[subject] = t.string();
          idx.source_files.push_back(t.string());
          break;
        }
      }
    }
    if (!idx.templates.count(subject)) {
      idx.problems.push_back(
          {f.string(), "no template templates/" + subject + ".obj|.ply|.npy for subject " + quote(subject)});
      continue;
    }
    const fs::path tg = root / "textgrids" / (stem + ".TextGrid");
    const fs::path txt = root / "transcripts" / (stem + ".txt");
    UtteranceFiles u{subject + "/" + sentence, subject, f.string(), fs::exists(tg) ? tg.string() : "",
                     fs::exists(txt) ? txt.string() : ""};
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
    corpus_index_detail::index_take_corpus(data, idx);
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
