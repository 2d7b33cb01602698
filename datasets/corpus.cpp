// Corpus loaders: indexing, resampling, alignments, chunking, splits, summaries.
#include "datasets/corpus.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/beat_json.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/text/phones.h"

namespace phonemenet {

namespace corpus_detail {

namespace fs = std::filesystem;

bool has_ext(const fs::path& p, const std::string& ext) {
  return to_lower(p.extension().string()) == ext;
}

bool is_mesh_file(const fs::path& p) {
  return has_ext(p, ".obj") || has_ext(p, ".ply") || has_ext(p, ".off");
}

/// Sorted regular files / folders of a directory (hidden entries skipped).
std::vector<fs::path> list_dir(const fs::path& dir, bool folders) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.empty() || name[0] == '.') continue;
    if (folders ? e.is_directory() : e.is_regular_file()) out.push_back(e.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

/// Natural order for frame files: by the number in the stem when both have one, else by name.
bool frame_less(const fs::path& a, const fs::path& b) {
  auto number = [](const std::string& s) -> long long {
    size_t e = s.find_last_of("0123456789");
    if (e == std::string::npos) return -1;
    size_t b = s.find_last_not_of("0123456789", e);
    b = b == std::string::npos ? 0 : b + 1;
    return std::stoll(s.substr(b, e - b + 1));
  };
  const long long na = number(a.stem().string()), nb = number(b.stem().string());
  if (na >= 0 && nb >= 0 && na != nb) return na < nb;
  return a.filename() < b.filename();
}

struct CorpusYaml {
  double fps = 0, timecode_fps = 0;
  std::string format, subject;
  std::string file;
};

CorpusYaml read_corpus_yaml(const fs::path& root) {
  CorpusYaml c;
  const fs::path p = root / "corpus.yaml";
  if (!fs::exists(p)) return c;
  c.file = p.string();
  YAML::Node n;
  try {
    n = YAML::LoadFile(c.file);
  } catch (const YAML::Exception& e) {
    throw FormatError(c.file, e.mark.line + 1, e.msg);
  }
  if (!n.IsMap()) return c;
  auto num = [&](const char* key, double& out) {
    if (!n[key]) return;
    try {
      out = n[key].as<double>();
    } catch (const YAML::Exception&) {
      throw FormatError(c.file, n[key].Mark().line + 1,
                        std::string(key) + ": expected a number, got " + quote(n[key].Scalar()));
    }
    if (!(out > 0 && out <= 1000))
      throw FormatError(c.file, n[key].Mark().line + 1, std::string(key) + ": expected a rate in (0, 1000]");
  };
  num("fps", c.fps);
  if (c.fps == 0) num("source_fps", c.fps);
  num("timecode_fps", c.timecode_fps);
  if (n["format"] && n["format"].IsScalar()) c.format = n["format"].Scalar();
  if (n["subject"] && n["subject"].IsScalar()) c.subject = n["subject"].Scalar();
  return c;
}

/// Snaps a time to the frame of the closest phone boundary.
int64_t snap_to_boundary(double t, const std::vector<double>& times, const std::vector<int64_t>& frames) {
  auto it = std::lower_bound(times.begin(), times.end(), t);
  size_t k = static_cast<size_t>(it - times.begin());
  if (k == times.size()) return frames.back();
  if (k > 0 && std::abs(times[k - 1] - t) <= std::abs(times[k] - t)) --k;
  return frames[k];
}

std::string join_words(const std::vector<WordSpan>& words) {
  std::string s;
  for (const auto& w : words) s += (s.empty() ? "" : " ") + w.text;
  return s;
}

/// Vertices [V, 3] of a template / neutral file (.obj/.ply/.off or .npy [V, 3] / [V*3]).
torch::Tensor read_vertices(const std::string& path) {
  if (has_ext(path, ".npy")) {
    torch::Tensor t = read_npy(path).to(torch::kFloat);
    if (t.dim() == 1 && t.size(0) % 3 == 0) t = t.view({-1, 3});
    if (t.dim() != 2 || t.size(1) != 3)
      throw DataError(path + ": expected a template of shape [V, 3] or [V*3], got " +
                      quote(c10::str(t.sizes())));
    return t.contiguous();
  }
  return read_mesh(path).vertices.to(torch::kFloat);
}

/// Frames [F, V, 3] from an .npy ([F, V, 3] or [F, V*3]) or a folder of mesh files.
torch::Tensor read_vertex_frames(const std::string& path) {
  if (fs::is_directory(path)) {
    std::vector<fs::path> files;
    for (const auto& f : list_dir(path, false))
      if (is_mesh_file(f)) files.push_back(f);
    std::sort(files.begin(), files.end(), frame_less);
    if (files.empty()) throw DataError(path + ": no .obj/.ply frames in the folder");
    std::vector<torch::Tensor> frames;
    frames.reserve(files.size());
    for (const auto& f : files) {
      torch::Tensor v = read_mesh(f.string()).vertices.to(torch::kFloat);
      if (!frames.empty() && v.size(0) != frames[0].size(0))
        throw DataError(f.string() + ": frame has " + std::to_string(v.size(0)) +
                        " vertices, the first frame " + std::to_string(frames[0].size(0)));
      frames.push_back(v);
    }
    return torch::stack(frames);
  }
  torch::Tensor t = read_npy(path).to(torch::kFloat);
  if (t.dim() == 2 && t.size(1) % 3 == 0) t = t.view({t.size(0), -1, 3});
  if (t.dim() != 3 || t.size(2) != 3)
    throw DataError(path + ": expected vertices of shape [F, V, 3] or [F, V*3], got " +
                    quote(c10::str(t.sizes())));
  return t.contiguous();
}

const std::vector<std::string>& motion_exts(const std::string& format) {
  static const std::vector<std::string> csv{".csv"}, json{".json"};
  return format == "beat" ? json : csv;
}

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

std::string sentence_key(const Sample& s) {
  if (!s.text.empty()) return s.text;
  return "sentence:" + s.utterance.substr(s.utterance.find('/') + 1);
}

}  // namespace corpus_detail

// ---------------------------------------------------------------------------------------------

const char* split_name(Split split) {
  switch (split) {
    case Split::kTrain:
      return "train";
    case Split::kVal:
      return "val";
    case Split::kTest:
      return "test";
  }
  return "?";
}

Split split_from_name(const std::string& name) {
  const std::string n = to_lower(trim(name));
  if (n == "train") return Split::kTrain;
  if (n == "val" || n == "validation" || n == "dev") return Split::kVal;
  if (n == "test") return Split::kTest;
  throw DataError("expected a split train|val|test, got " + quote(name));
}

int64_t resampled_frame_count(int64_t num_samples, double source_fps, int fps) {
  TORCH_CHECK(source_fps > 0 && fps > 0, "resampled_frame_count: rates must be positive");
  return static_cast<int64_t>(std::llround(static_cast<double>(num_samples) * fps / source_fps));
}

torch::Tensor resample_linear(const torch::Tensor& values, const std::vector<double>& source_times,
                              int64_t frames, int fps) {
  TORCH_CHECK(values.dim() == 2, "resample_linear: values must be [N, D], got ", values.sizes());
  const int64_t n = values.size(0);
  TORCH_CHECK(n > 0 && static_cast<int64_t>(source_times.size()) == n,
              "resample_linear: need one time per row (", n, " rows, ", source_times.size(), " times)");
  TORCH_CHECK(frames >= 0 && fps > 0, "resample_linear: bad frame count or fps");
  std::vector<int64_t> i0(frames), i1(frames);
  std::vector<float> alpha(frames);
  const double t0 = source_times[0];
  int64_t j = 0;
  for (int64_t t = 0; t < frames; ++t) {
    const double x = static_cast<double>(t) / fps;
    while (j + 1 < n && source_times[j + 1] - t0 <= x + 1e-9) ++j;
    const double a = source_times[j] - t0, b = j + 1 < n ? source_times[j + 1] - t0 : a;
    if (j + 1 >= n || x - a <= 1e-9) {
      i0[t] = i1[t] = j;
      alpha[t] = 0;
    } else {
      i0[t] = j;
      i1[t] = j + 1;
      alpha[t] = static_cast<float>(std::clamp((x - a) / (b - a), 0.0, 1.0));
    }
  }
  const torch::Tensor v = values.to(torch::kFloat).contiguous();
  const auto opts = torch::TensorOptions().dtype(torch::kLong);
  torch::Tensor lo = v.index_select(0, torch::tensor(i0, opts));
  torch::Tensor hi = v.index_select(0, torch::tensor(i1, opts));
  torch::Tensor a = torch::tensor(alpha).unsqueeze(1);
  return (lo + (hi - lo) * a).contiguous();
}

torch::Tensor resample_linear(const torch::Tensor& values, double source_fps, int64_t frames, int fps) {
  TORCH_CHECK(source_fps > 0, "resample_linear: source_fps must be positive");
  std::vector<double> times(values.size(0));
  for (size_t i = 0; i < times.size(); ++i) times[i] = static_cast<double>(i) / source_fps;
  return resample_linear(values, times, frames, fps);
}

std::string normalize_transcript(const std::string& text) {
  std::string out;
  bool space = false;
  for (unsigned char c : text) {
    const bool keep = std::isalnum(c) || c == '\'' || c >= 0x80;
    if (!keep) {
      space = !out.empty();
      continue;
    }
    if (space) out += ' ';
    space = false;
    out += static_cast<char>(c >= 'A' && c <= 'Z' ? c - 'A' + 'a' : c);
  }
  return out;
}

int64_t Alignment::num_frames() const {
  int64_t s = 0;
  for (int64_t d : durations) s += d;
  return s;
}

Alignment alignment_from_textgrid(const TextGrid& tg, int fps, const std::string& name) {
  const TextGridTier* ph = tg.find_tier("phones");
  const TextGridTier* wt = tg.find_tier("words");
  if (ph && !ph->is_interval) ph = nullptr;
  if (wt && !wt->is_interval) wt = nullptr;
  if (!ph && !wt) {
    std::string names;
    for (const auto& t : tg.tiers) names += (names.empty() ? "" : ", ") + quote(t.name);
    throw DataError(
        name + ": no 'words' or 'phones' interval tier (tiers: " + (names.empty() ? "none" : names) + ")");
  }
  struct Seg {
    std::string phone;
    double t0, t1;
  };
  std::vector<Seg> segs;
  auto push = [&](const std::string& phone, double t0, double t1) {
    if (phone == kSilence && !segs.empty() && segs.back().phone == kSilence) {
      segs.back().t1 = t1;
      return;
    }
    segs.push_back({phone, t0, t1});
  };
  Alignment al;
  if (ph) {
    bool arpabet = true;
    for (const auto& iv : ph->intervals) {
      const std::string l = trim(iv.text);
      if (!is_silence_label(l) && !is_arpabet(l)) arpabet = false;
    }
    for (size_t i = 0; i < ph->intervals.size(); ++i) {
      const auto& iv = ph->intervals[i];
      const std::string l = trim(iv.text);
      if (is_silence_label(l)) {
        push(kSilence, iv.xmin, iv.xmax);
        continue;
      }
      std::vector<std::string> phones =
          arpabet
              ? std::vector<std::string>{l}
              : ipa_to_arpabet(l, name + ": tier " + quote(ph->name) + " interval " + std::to_string(i + 1));
      for (size_t k = 0; k < phones.size(); ++k) {
        const double a = iv.xmin + (iv.xmax - iv.xmin) * static_cast<double>(k) / phones.size();
        const double b = iv.xmin + (iv.xmax - iv.xmin) * static_cast<double>(k + 1) / phones.size();
        push(is_silence_phone(phones[k]) ? kSilence : phones[k], a, b);
      }
    }
  } else {
    al.phones_from_words = true;
    for (size_t i = 0; i < wt->intervals.size(); ++i) {
      const auto& iv = wt->intervals[i];
      const std::string w = trim(iv.text);
      if (is_silence_label(w)) {
        push(kSilence, iv.xmin, iv.xmax);
        continue;
      }
      std::vector<std::string> phones;
      std::vector<double> rel;
      try {
        std::string letters;
        for (char c : w)
          if (std::isalpha(static_cast<unsigned char>(c)) || c == '\'' || c == '-' ||
              static_cast<unsigned char>(c) >= 0x80)
            letters += c;
        phones = word_to_phones(letters.empty() ? w : letters);
        rel = relative_phone_durations(phones);
      } catch (const Error& e) {
        throw DataError(name + ": word " + quote(w) + " (interval " + std::to_string(i + 1) +
                        "): " + describe_exception(e));
      }
      double total = 0;
      for (double r : rel) total += r;
      double acc = 0;
      for (size_t k = 0; k < phones.size(); ++k) {
        const double a =
            iv.xmin + (iv.xmax - iv.xmin) * (total > 0 ? acc / total : double(k) / phones.size());
        acc += rel[k];
        const double b =
            k + 1 == phones.size()
                ? iv.xmax
                : iv.xmin + (iv.xmax - iv.xmin) * (total > 0 ? acc / total : double(k + 1) / phones.size());
        push(phones[k], a, b);
      }
    }
  }
  // Cover [tg.xmin, tg.xmax] exactly.
  if (segs.empty()) throw DataError(name + ": the alignment has no intervals");
  if (segs.front().t0 > tg.xmin + 1e-6) segs.insert(segs.begin(), {kSilence, tg.xmin, segs.front().t0});
  if (segs.back().t1 < tg.xmax - 1e-6) push(kSilence, segs.back().t1, tg.xmax);
  std::vector<double> seconds;
  for (const auto& s : segs) {
    al.phones.push_back(s.phone);
    seconds.push_back(std::max(0.0, s.t1 - s.t0));
  }
  al.durations = durations_to_frames(seconds, fps);
  // Phone boundary times and frames, to snap word edges onto.
  std::vector<double> btimes{segs.front().t0};
  std::vector<int64_t> bframes{0};
  for (size_t k = 0; k < segs.size(); ++k) {
    btimes.push_back(segs[k].t1);
    bframes.push_back(bframes.back() + al.durations[k]);
  }
  if (wt) {
    for (const auto& iv : wt->intervals) {
      const std::string w = trim(iv.text);
      if (is_silence_label(w)) continue;
      WordSpan span{w, corpus_detail::snap_to_boundary(iv.xmin, btimes, bframes),
                    corpus_detail::snap_to_boundary(iv.xmax, btimes, bframes)};
      span.end = std::max(span.end, span.start);
      al.words.push_back(span);
    }
  }
  return al;
}

std::vector<Sample> chunk_sample(const Sample& sample, int64_t max_frames,
                                 std::vector<PhoneSplitWord>* phone_split) {
  TORCH_CHECK(max_frames > 0, "chunk_sample: max_frames must be positive");
  const int64_t T = sample.num_frames();
  if (T <= max_frames) {
    Sample s = sample;
    s.chunk = 0;
    return {s};
  }
  // Phone boundaries (frames).
  std::vector<int64_t> bounds{0};
  for (int64_t d : sample.durations) bounds.push_back(bounds.back() + d);
  TORCH_CHECK(sample.durations.empty() || bounds.back() == T, "chunk_sample: durations sum to ",
              bounds.back(), " but the sample has ", T, " frames");
  auto inside_word = [&](int64_t p) -> const WordSpan* {
    for (const auto& w : sample.words)
      if (w.start < p && p < w.end) return &w;
    return nullptr;
  };
  std::vector<int64_t> cuts;  // chunk ends
  int64_t s = 0;
  while (s < T) {
    int64_t c = -1;
    if (T - s <= max_frames) {
      c = T;
    } else if (!sample.durations.empty()) {
      for (int64_t b : bounds)
        if (b > s && b <= s + max_frames && !inside_word(b)) c = std::max(c, b);
      // The segment after the best whole-word cut must itself fit a chunk; when it does not (a word
      // longer than the limit follows), fill this chunk up to the limit at phone boundaries instead.
      int64_t next = T;
      for (int64_t b : bounds)
        if (b > c && !inside_word(b)) {
          next = b;
          break;
        }
      if (c < 0 || next - c > max_frames) {
        c = -1;
        for (int64_t b : bounds)
          if (b > s && b <= s + max_frames) c = std::max(c, b);
      }
    }
    if (c < 0) c = s + max_frames;
    if (const WordSpan* w = inside_word(c); w && phone_split)
      phone_split->push_back({sample.utterance, w->text, w->end - w->start});
    cuts.push_back(c);
    s = c;
  }
  std::vector<Sample> out;
  s = 0;
  for (size_t i = 0; i < cuts.size(); ++i) {
    const int64_t c = cuts[i];
    Sample ch;
    ch.subject = sample.subject;
    ch.utterance = sample.utterance;
    ch.chunk = static_cast<int64_t>(i);
    ch.text = sample.text;
    ch.phones_from_words = sample.phones_from_words;
    ch.fps = sample.fps;
    for (size_t k = 0; k < sample.durations.size(); ++k) {
      const int64_t a = bounds[k], b = bounds[k + 1];
      int64_t d = 0;
      bool take = false;
      if (b > a) {
        d = std::min(b, c) - std::max(a, s);
        take = d > 0;
      } else {
        take = (a >= s && a < c) || (a == T && c == T);
      }
      if (!take) continue;
      ch.phones.push_back(sample.phones[k]);
      if (k < sample.phone_ids.size()) ch.phone_ids.push_back(sample.phone_ids[k]);
      ch.durations.push_back(d);
    }
    for (const auto& w : sample.words) {
      const bool take = w.end > w.start ? (w.end > s && w.start < c) : (w.start >= s && w.start < c);
      if (take) ch.words.push_back({w.text, std::max(w.start, s) - s, std::min(w.end, c) - s});
    }
    if (sample.weights.defined()) ch.weights = sample.weights.narrow(0, s, c - s);
    if (sample.deltas.defined()) ch.deltas = sample.deltas.narrow(0, s, c - s);
    out.push_back(std::move(ch));
    s = c;
  }
  return out;
}

std::map<std::string, Split> assign_splits(const std::vector<std::string>& sentence_keys,
                                           const std::vector<double>& ratios, int64_t seed) {
  TORCH_CHECK(ratios.size() == 3, "assign_splits: need 3 ratios");
  std::set<std::string> unique(sentence_keys.begin(), sentence_keys.end());
  std::vector<std::pair<uint64_t, std::string>> order;
  const uint64_t salt = splitmix64(static_cast<uint64_t>(seed));
  for (const auto& k : unique) order.push_back({splitmix64(fnv1a_64(k) ^ salt), k});
  std::sort(order.begin(), order.end());
  const int64_t n = static_cast<int64_t>(order.size());
  int64_t n_val = std::llround(n * ratios[1]), n_test = std::llround(n * ratios[2]);
  if (n >= 3) {
    if (ratios[1] > 0 && n_val == 0) n_val = 1;
    if (ratios[2] > 0 && n_test == 0) n_test = 1;
  }
  while (n_val + n_test > n || (ratios[0] > 0 && n - n_val - n_test < 1 && n_val + n_test > 0)) {
    if (n_test >= n_val && n_test > 0)
      --n_test;
    else
      --n_val;
  }
  const int64_t n_train = n - n_val - n_test;
  std::map<std::string, Split> out;
  for (int64_t i = 0; i < n; ++i)
    out[order[i].second] = i < n_train ? Split::kTrain : (i < n_train + n_val ? Split::kVal : Split::kTest);
  return out;
}

std::map<std::string, Split> parse_split_file(const std::string& bytes, const std::string& name) {
  std::map<std::string, Split> out;
  auto add = [&](const std::string& key, Split s, int64_t line) {
    auto [it, fresh] = out.emplace(key, s);
    if (!fresh && it->second != s)
      throw FormatError(
          name, line, quote(key) + " is listed in both " + split_name(it->second) + " and " + split_name(s));
  };
  const std::string ext = to_lower(std::filesystem::path(name).extension().string());
  if (ext == ".yaml" || ext == ".yml") {
    YAML::Node n;
    try {
      n = YAML::Load(bytes);
    } catch (const YAML::Exception& e) {
      throw FormatError(name, e.mark.line + 1, e.msg);
    }
    if (!n.IsMap()) throw FormatError(name, 1, "expected a map train/val/test -> list of keys");
    for (const auto& kv : n) {
      const int64_t line = kv.first.Mark().line + 1;
      Split s;
      try {
        s = split_from_name(kv.first.Scalar());
      } catch (const DataError&) {
        throw FormatError(name, line,
                          "unknown split " + quote(kv.first.Scalar()) + "; expected train|val|test");
      }
      if (!kv.second.IsSequence())
        throw FormatError(name, line, "expected a list of utterances or sentences");
      for (const auto& item : kv.second) {
        if (!item.IsScalar()) throw FormatError(name, item.Mark().line + 1, "expected a string");
        add(item.Scalar(), s, item.Mark().line + 1);
      }
    }
    return out;
  }
  std::istringstream in(bytes);
  std::string line;
  int64_t no = 0;
  while (std::getline(in, line)) {
    ++no;
    const std::string t = trim(line);
    if (t.empty() || t[0] == '#') continue;
    const size_t sp = t.find_first_of(" \t");
    if (sp == std::string::npos)
      throw FormatError(name, no, "expected 'train|val|test KEY', got " + quote(t));
    Split s;
    try {
      s = split_from_name(t.substr(0, sp));
    } catch (const DataError&) {
      throw FormatError(name, no, "unknown split " + quote(t.substr(0, sp)) + "; expected train|val|test");
    }
    add(trim(t.substr(sp)), s, no);
  }
  return out;
}

std::map<std::string, Split> read_split_file(const std::string& path) {
  return parse_split_file(read_file_bytes(path), path);
}

// ---------------------------------------------------------------------------------------------

CorpusIndex index_corpus(const DataConfig& data) {
  namespace fs = std::filesystem;
  CorpusIndex idx;
  idx.root = data.root;
  idx.format = data.format;
  if (data.root.empty() || !fs::is_directory(data.root))
    throw DataError("data.root " + quote(data.root) + " is not a directory");
  const corpus_detail::CorpusYaml yaml = corpus_detail::read_corpus_yaml(data.root);
  if (!yaml.file.empty()) idx.source_files.push_back(yaml.file);
  static const std::set<std::string> known{"arkit", "beat", "meshes", "vocaset"};
  if (known.count(yaml.format) && yaml.format != data.format)
    throw DataError(yaml.file + ": corpus format " + quote(yaml.format) + " but data.format is " +
                    quote(data.format));
  if (data.format == "arkit" || data.format == "beat") {
    corpus_detail::index_take_corpus(data, idx);
    idx.source_fps = data.format == "beat" ? (data.source_fps > 0 ? data.source_fps
                                              : yaml.fps > 0      ? yaml.fps
                                                                  : 60)
                                           : 0;
  } else if (data.format == "meshes") {
    corpus_detail::index_mesh_corpus(data, yaml, idx);
    idx.source_fps = data.source_fps > 0 ? data.source_fps : yaml.fps;
  } else if (data.format == "vocaset") {
    corpus_detail::index_vocaset(data, idx);
    idx.source_fps = data.source_fps > 0 ? data.source_fps : yaml.fps > 0 ? yaml.fps : 60;
  } else {
    throw DataError("data.format: unknown corpus format " + quote(data.format));
  }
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

Sample load_utterance(const CorpusIndex& index, const UtteranceFiles& files, const DataConfig& data,
                      const VertexLayout& layout) {
  Sample s;
  s.utterance = files.id;
  s.fps = data.fps;
  bool aligned = false;
  Alignment al;
  if (!files.textgrid.empty()) {
    al = alignment_from_textgrid(read_textgrid(files.textgrid), data.fps, files.textgrid);
    aligned = true;
  }
  // Transcript.
  const std::string words = normalize_transcript(corpus_detail::join_words(al.words));
  if (!files.transcript.empty()) {
    s.text = normalize_transcript(read_file_bytes(files.transcript));
    if (aligned && !al.words.empty() && s.text != words)
      throw DataError(files.transcript + ": transcript " + quote(s.text) +
                      " disagrees with the TextGrid words " + quote(words) + " of " + files.textgrid);
  } else {
    s.text = words;
  }
  // Motion at the source rate.
  torch::Tensor values;  // [N, D]
  double src_fps = index.source_fps;
  bool is_weights = false;
  if (index.format == "arkit") {
    LlfReadOptions o;
    o.timecode_fps = data.timecode_fps;
    o.swap_jaw_mouth_lr = data.swap_jaw_mouth_lr;
    LlfTake take = read_llf_csv(files.motion, o);
    values = take.weights;
    src_fps = take.fps;  // rows are uniform at the inferred rate (the reader rejects dropped frames)
    is_weights = true;
  } else if (index.format == "beat") {
    BeatTake take = read_beat_json(files.motion, src_fps);
    values = take.weights;
    src_fps = take.fps;
    is_weights = true;
  } else {
    if (!(src_fps > 0))
      throw DataError(files.motion + ": the source frame rate is unknown; set data.source_fps or fps in " +
                      (std::filesystem::path(index.root) / "corpus.yaml").string());
    const std::string tpl_file = index.format == "meshes" ? index.neutral : index.templates.at(files.subject);
    const torch::Tensor tpl = corpus_detail::read_vertices(tpl_file);
    const torch::Tensor frames = corpus_detail::read_vertex_frames(files.motion);
    const int64_t V = tpl.size(0);
    if (frames.size(1) != V)
      throw DataError(files.motion + ": " + std::to_string(frames.size(1)) +
                      " vertices per frame but the template " + tpl_file + " has " + std::to_string(V));
    if (layout.num_vertices >= 0 && layout.num_vertices != V)
      throw DataError(files.motion + ": " + std::to_string(V) + " vertices but the rig (data.rig = " +
                      quote(data.rig) + ") has " + std::to_string(layout.num_vertices));
    torch::Tensor d = frames - tpl.unsqueeze(0);
    if (layout.mask.defined()) d = d.index_select(1, layout.mask);
    values = d.reshape({d.size(0), -1});
  }
  const int64_t n = values.size(0);
  if (n == 0) throw DataError(files.motion + ": no frames");
  const int64_t t_motion = resampled_frame_count(n, src_fps, data.fps);
  int64_t T = t_motion;
  if (aligned) {
    T = al.num_frames();
    if (std::abs(t_motion - T) > data.frame_tolerance) {
      std::ostringstream m;
      m << files.motion << ": " << n << " frames at " << src_fps << " fps give " << t_motion << " frames at "
        << data.fps << " fps but the alignment " << files.textgrid << " covers " << T
        << " (more than data.frame_tolerance = " << data.frame_tolerance << " apart)";
      throw DataError(m.str());
    }
    s.words = std::move(al.words);
    s.phones = std::move(al.phones);
    s.durations = std::move(al.durations);
    s.phones_from_words = al.phones_from_words;
  }
  if (T <= 0) throw DataError(files.motion + ": the utterance is shorter than one frame");
  torch::Tensor out = resample_linear(values, src_fps, T, data.fps);
  if (is_weights)
    s.weights = out;
  else
    s.deltas = out;
  return s;
}

std::vector<int64_t> PreparedCorpus::indices(Split split) const {
  std::vector<int64_t> out;
  for (size_t i = 0; i < splits.size(); ++i)
    if (splits[i] == split) out.push_back(static_cast<int64_t>(i));
  return out;
}

PreparedCorpus build_corpus(const DataConfig& data, const VertexLayout& layout) {
  const CorpusIndex idx = index_corpus(data);
  std::vector<CorpusProblem> problems = idx.problems;
  std::vector<Sample> full;
  std::vector<std::string> subject_of;
  for (const auto& u : idx.utterances) {
    try {
      full.push_back(load_utterance(idx, u, data, layout));
      subject_of.push_back(u.subject);
    } catch (const std::exception& e) {
      problems.push_back({u.motion, describe_exception(e)});
    }
  }
  PreparedCorpus pc;
  pc.format = data.format;
  pc.motion_kind = data.format == "arkit" || data.format == "beat" ? "weights" : "deltas";
  pc.fps = data.fps;
  if (!problems.empty() && !data.skip_invalid) {
    std::string m = std::to_string(problems.size()) + " bad utterance(s) or subject(s) in " + data.root +
                    " (set data.skip_invalid: true to skip them):";
    for (const auto& p : problems) m += "\n  " + p.file + ": " + p.reason;
    throw DataError(m);
  }
  pc.skipped = problems;
  if (full.empty()) throw DataError(data.root + ": no valid utterances");
  std::set<std::string> subj(subject_of.begin(), subject_of.end());
  pc.subjects.assign(subj.begin(), subj.end());
  // Splits per utterance.
  std::vector<Split> utt_split(full.size());
  if (!data.split_file.empty()) {
    const auto table = read_split_file(data.split_file);
    std::map<std::string, Split> norm;
    for (const auto& [k, v] : table) norm.emplace(normalize_transcript(k), v);
    std::vector<std::string> missing;
    for (size_t i = 0; i < full.size(); ++i) {
      const std::string& id = full[i].utterance;
      const std::string stem = id.substr(id.find('/') + 1);
      const std::string key = corpus_detail::sentence_key(full[i]);
      auto it = table.find(id);
      if (it == table.end()) it = table.find(stem);
      if (it == table.end()) it = table.find(key);
      if (it == table.end()) {
        auto jt = norm.find(full[i].text);
        if (jt == norm.end() || full[i].text.empty()) {
          missing.push_back(id);
          continue;
        }
        utt_split[i] = jt->second;
      } else {
        utt_split[i] = it->second;
      }
    }
    if (!missing.empty()) {
      std::string m = data.split_file + ": " + std::to_string(missing.size()) + " utterance(s) not listed:";
      for (const auto& id : missing) m += " " + quote(id);
      throw DataError(m);
    }
    std::map<std::string, std::pair<Split, std::string>> seen;
    for (size_t i = 0; i < full.size(); ++i) {
      const std::string key = corpus_detail::sentence_key(full[i]);
      auto [it, fresh] = seen.emplace(key, std::make_pair(utt_split[i], full[i].utterance));
      if (!fresh && it->second.first != utt_split[i])
        throw DataError(data.split_file + ": sentence " + quote(key) + " is in " +
                        split_name(it->second.first) + " (" + it->second.second + ") and in " +
                        split_name(utt_split[i]) + " (" + full[i].utterance +
                        "); splits must be disjoint in sentences");
    }
  } else {
    std::vector<std::string> keys;
    for (const auto& s : full) keys.push_back(corpus_detail::sentence_key(s));
    const auto table = assign_splits(keys, data.split_ratios, data.split_seed);
    for (size_t i = 0; i < full.size(); ++i) utt_split[i] = table.at(keys[i]);
  }
  for (size_t i = 0; i < full.size(); ++i) {
    Sample& s = full[i];
    s.subject = std::lower_bound(pc.subjects.begin(), pc.subjects.end(), subject_of[i]) - pc.subjects.begin();
    pc.source_frames += s.num_frames();
    pc.phones_from_words += s.phones_from_words ? 1 : 0;
    for (Sample& c : chunk_sample(s, data.max_frames, &pc.phone_split_words)) {
      pc.samples.push_back(std::move(c));
      pc.splits.push_back(utt_split[i]);
    }
  }
  pc.utterances = static_cast<int64_t>(full.size());
  return pc;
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
  for (const auto& p : c.skipped) o << "  skipped " << p.file << ": " << p.reason << "\n";
  return o.str();
}

nlohmann::json inspect_corpus_json(const std::string& dir) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(dir)) throw DataError(quote(dir) + " is not a corpus directory");
  const corpus_detail::CorpusYaml yaml = corpus_detail::read_corpus_yaml(dir);
  DataConfig data;
  data.root = dir;
  static const std::set<std::string> known{"arkit", "beat", "meshes", "vocaset"};
  if (known.count(yaml.format)) {
    data.format = yaml.format;
  } else if (fs::is_directory(fs::path(dir) / "vertices_npy")) {
    data.format = "vocaset";
  } else if (fs::exists(fs::path(dir) / "neutral.obj") || fs::exists(fs::path(dir) / "neutral.ply") ||
             fs::exists(fs::path(dir) / "neutral.npy")) {
    data.format = "meshes";
  } else {
    const fs::path sdir =
        fs::is_directory(fs::path(dir) / "subjects") ? fs::path(dir) / "subjects" : fs::path(dir);
    int64_t csv = 0, json = 0;
    for (const auto& d : corpus_detail::list_dir(sdir, true))
      for (const auto& f : corpus_detail::list_dir(d, false)) {
        csv += corpus_detail::has_ext(f, ".csv");
        json += corpus_detail::has_ext(f, ".json");
      }
    if (csv == 0 && json == 0)
      throw DataError(quote(dir) + ": no corpus layout recognised (see datasets/README.md)");
    data.format = json > csv ? "beat" : "arkit";
  }
  const CorpusIndex idx = index_corpus(data);
  nlohmann::json j;
  j["path"] = dir;
  j["kind"] = "corpus";
  j["format"] = data.format;
  nlohmann::json subjects = nlohmann::json::object();
  for (const auto& u : idx.utterances) subjects[u.subject] = subjects.value(u.subject, 0) + 1;
  j["subjects"] = subjects;
  j["utterances"] = idx.utterances.size();
  j["source_files"] = idx.source_files.size();
  if (idx.source_fps > 0) j["source_fps"] = idx.source_fps;
  nlohmann::json problems = nlohmann::json::array();
  for (const auto& p : idx.problems) problems.push_back({{"file", p.file}, {"reason", p.reason}});
  // Frames at the model rate (30 fps), per subject: every utterance is loaded (motion + alignment);
  // one that fails to load is listed under problems instead of stopping the inspection.
  int64_t frames = 0;
  nlohmann::json subject_frames = nlohmann::json::object();
  for (const auto& u : idx.utterances) {
    try {
      const Sample s = load_utterance(idx, u, data);
      frames += s.num_frames();
      subject_frames[u.subject] = subject_frames.value(u.subject, int64_t{0}) + s.num_frames();
    } catch (const std::exception& e) {
      problems.push_back({{"file", u.motion}, {"reason", e.what()}});
    }
  }
  j["fps"] = data.fps;
  j["frames"] = frames;
  j["subject_frames"] = subject_frames;
  j["problems"] = problems;
  return j;
}

}  // namespace phonemenet
