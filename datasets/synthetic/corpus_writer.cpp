#include "datasets/synthetic/corpus_writer.h"

#include <spdlog/spdlog.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <set>
#include <sstream>

#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/core/resources.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/text/phones.h"
#include "phonemenet/text/speech.h"

namespace phonemenet::synth {

namespace corpus_writer_detail {

namespace fs = std::filesystem;

const char kGeneratorName[] = "phonemenet data synth";

/// Slot names of a template ("{name} saw {noun}" -> name, noun). Throws on an unclosed brace.
std::vector<std::string> template_slots(const std::string& tpl, const std::string& name, int64_t line) {
  std::vector<std::string> slots;
  size_t pos = 0;
  while ((pos = tpl.find('{', pos)) != std::string::npos) {
    size_t close = tpl.find('}', pos);
    if (close == std::string::npos) throw FormatError(name, line, "unclosed '{' in template " + quote(tpl));
    slots.push_back(tpl.substr(pos + 1, close - pos - 1));
    pos = close + 1;
  }
  return slots;
}

std::string number_id(const std::string& prefix, int64_t i, int width) {
  std::string digits = std::to_string(i);
  if (static_cast<int>(digits.size()) < width) digits = std::string(width - digits.size(), '0') + digits;
  return prefix + digits;
}

bool is_bilabial(const std::string& phone) {
  return phone == "P" || phone == "B" || phone == "M";
}

/// Names a previous synth output may hold at its top level.
bool is_synth_entry(const std::string& name) {
  static const std::set<std::string> fixed = {"corpus.yaml", "subjects.yaml", "splits.yaml",
                                              "subjects",    "neutral.obj",   "regions.txt"};
  return fixed.count(name) > 0 || name.rfind("sent_", 0) == 0;
}

bool is_synth_output(const fs::path& dir) {
  fs::path yaml = dir / "corpus.yaml";
  if (!fs::is_regular_file(yaml)) return false;
  try {
    YAML::Node n = YAML::LoadFile(yaml.string());
    return n.IsMap() && n["generator"] && n["generator"].as<std::string>() == kGeneratorName;
  } catch (const std::exception&) {
    return false;
  }
}

/// Makes `dir` ready for writing (see synthesize_corpus).
void prepare_output_dir(const fs::path& dir, bool force) {
  if (fs::exists(dir) && !fs::is_directory(dir)) {
    throw DataError("synth: --out " + quote(dir.string()) + " exists and is not a directory");
  }
  if (!fs::exists(dir)) {
    fs::create_directories(dir);
    return;
  }
  std::vector<fs::path> entries;
  for (const auto& e : fs::directory_iterator(dir)) entries.push_back(e.path());
  std::sort(entries.begin(), entries.end());
  if (entries.empty()) return;
  bool previous = is_synth_output(dir);
  if (!previous && !force) {
    throw DataError("synth: --out " + quote(dir.string()) +
                    " is not empty and is not a previous synth output (no corpus.yaml written by '" +
                    kGeneratorName + "'); choose another folder or pass --force");
  }
  // Check everything first, so that a refusal deletes nothing.
  for (const fs::path& p : entries) {
    std::string name = p.filename().string();
    if (!is_synth_entry(name) && !force) {
      throw DataError(
          "synth: --out " + quote(dir.string()) + " holds " + quote(name) +
          ", which synth does not write; refusing to mix it with a new corpus (move it or pass --force)");
    }
  }
  if (!previous) return;
  for (const fs::path& p : entries) {
    if (is_synth_entry(p.filename().string())) fs::remove_all(p);
  }
}

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary);
  f << text;
  f.close();
  if (!f) throw DataError("synth: cannot write " + quote(path.string()));
}

double round3(double x) {
  return std::round(x * 1e3) / 1e3;
}

void emit_style(YAML::Emitter& y, const SubjectStyle& s) {
  y << YAML::BeginMap;
  y << YAML::Key << "speaking_rate" << YAML::Value << s.speaking_rate;
  y << YAML::Key << "vowel_length" << YAML::Value << s.vowel_length;
  y << YAML::Key << "consonant_length" << YAML::Value << s.consonant_length;
  y << YAML::Key << "phone_jitter" << YAML::Value << s.phone_jitter;
  y << YAML::Key << "pause_scale" << YAML::Value << s.pause_scale;
  y << YAML::Key << "articulation_gain" << YAML::Value << s.articulation_gain;
  y << YAML::Key << "jaw_gain" << YAML::Value << s.jaw_gain;
  y << YAML::Key << "rounding_gain" << YAML::Value << s.rounding_gain;
  y << YAML::Key << "spread_gain" << YAML::Value << s.spread_gain;
  y << YAML::Key << "smile" << YAML::Value << s.smile;
  y << YAML::Key << "asymmetry" << YAML::Value << s.asymmetry;
  y << YAML::Key << "brow_activity" << YAML::Value << s.brow_activity;
  y << YAML::Key << "blink_rate" << YAML::Value << s.blink_rate;
  y << YAML::Key << "tension" << YAML::Value << s.tension;
  y << YAML::Key << "anticipation" << YAML::Value << s.anticipation;
  y << YAML::Key << "lips_parted" << YAML::Value << s.lips_parted;
  y << YAML::Key << "brow_rest" << YAML::Value << s.brow_rest;
  y << YAML::Key << "eye_rest" << YAML::Value << s.eye_rest;
  y << YAML::Key << "mouth_shift" << YAML::Value << s.mouth_shift;
  y << YAML::Key << "idiosyncrasy" << YAML::Value << s.idiosyncrasy;
  y << YAML::Key << "viseme_seed" << YAML::Value << s.viseme_seed;
  y << YAML::Key << "gaze_range" << YAML::Value << s.gaze_range;
  y << YAML::Key << "lead_silence" << YAML::Value << s.lead_silence;
  y << YAML::Key << "noise" << YAML::Value << s.noise;
  y << YAML::Key << "brow_rate" << YAML::Value << s.brow_rate;
  y << YAML::Key << "mouth_close_ratio" << YAML::Value << s.mouth_close_ratio;
  y << YAML::Key << "idle_motion" << YAML::Value << s.idle_motion;
  y << YAML::Key << "fixation" << YAML::Value << s.fixation;
  y << YAML::EndMap;
}

struct CorpusPlan {
  const SynthOptions* options = nullptr;
  const SynthPlan* plan = nullptr;
  std::string kind, format, rig_name;
  int64_t rig_vertices = 0;
};

std::string corpus_yaml(const CorpusPlan& cp, bool complete, const SynthSummary* counts) {
  const SynthOptions& o = *cp.options;
  const SynthPlan& plan = *cp.plan;
  YAML::Emitter y;
  y.SetDoublePrecision(10);
  y << YAML::BeginMap;
  y << YAML::Key << "generator" << YAML::Value << kGeneratorName;
  y << YAML::Key << "generator_version" << YAML::Value << kGeneratorVersion;
  y << YAML::Key << "seed" << YAML::Value << o.seed;
  y << YAML::Key << "complete" << YAML::Value << complete;
  y << YAML::Key << "kind" << YAML::Value << cp.kind;
  y << YAML::Key << "format" << YAML::Value << cp.format;
  y << YAML::Key << "layout" << YAML::Value
    << (o.kind == CorpusKind::kMulti
            ? "subjects/<subject>/<utt>.{csv,TextGrid,txt,wav}"
            : (o.mesh_format == "npy"
                   ? "<utt>.npy [frames, vertices, 3], <utt>.{TextGrid,txt,wav}, neutral.obj, regions.txt"
                   : "<utt>/frame_NNNNN." + o.mesh_format +
                         ", <utt>.{TextGrid,txt,wav}, neutral.obj, regions.txt"));
  if (o.kind == CorpusKind::kSingle) y << YAML::Key << "mesh_format" << YAML::Value << o.mesh_format;
  y << YAML::Key << "defects" << YAML::Value << o.defects;
  // Written only when the takes vary, so a corpus without variation stays byte-identical to one
  // written before the option existed (readers take a missing key as 0).
  const bool varied = plan.take_variation > 0;
  if (varied) {
    y << YAML::Key << "take_variation" << YAML::Value << plan.take_variation;
    std::vector<std::string> names;
    for (const TakeStyleField& f : take_style_fields()) names.emplace_back(f.name);
    y << YAML::Key << "take_style_fields" << YAML::Value << YAML::Flow << names;
    y << YAML::Key << "take_style_clamped" << YAML::Value << plan.take_style_clamped();
  }
  y << YAML::Key << "fps" << YAML::Value << o.fps;
  y << YAML::Key << "source_fps" << YAML::Value << o.fps;
  y << YAML::Key << "timecode_fps" << YAML::Value << 60;
  y << YAML::Key << "rig" << YAML::Value << YAML::BeginMap;
  y << YAML::Key << "spec" << YAML::Value << o.rig;
  y << YAML::Key << "name" << YAML::Value << cp.rig_name;
  y << YAML::Key << "vertices" << YAML::Value << cp.rig_vertices;
  y << YAML::EndMap;
  y << YAML::Key << "audio" << YAML::Value << YAML::BeginMap;
  y << YAML::Key << "written" << YAML::Value << o.audio;
  y << YAML::Key << "sample_rate" << YAML::Value << 16000;
  y << YAML::Key << "voice" << YAML::Value << "flite cmu_us_kal, following the alignment";
  y << YAML::EndMap;
  y << YAML::Key << "held_out_fraction" << YAML::Value << o.held_out_fraction;
  y << YAML::Key << "subjects" << YAML::Value << YAML::Flow << plan.subject_ids;
  y << YAML::Key << "sentences" << YAML::Value << YAML::BeginSeq;
  for (size_t i = 0; i < plan.sentences.size(); ++i) {
    y << YAML::Flow << YAML::BeginMap;
    y << YAML::Key << "id" << YAML::Value << plan.sentence_ids[i];
    y << YAML::Key << "split" << YAML::Value << plan.splits[i];
    y << YAML::Key << "text" << YAML::Value << YAML::DoubleQuoted << plan.sentences[i];
    y << YAML::EndMap;
  }
  y << YAML::EndSeq;
  std::vector<std::string> held;
  for (size_t i = 0; i < plan.sentences.size(); ++i) {
    if (plan.splits[i] != "train") held.push_back(plan.sentence_ids[i]);
  }
  y << YAML::Key << "held_out" << YAML::Value << YAML::Flow << held;
  if (varied) {
    y << YAML::Key << "takes" << YAML::Value << YAML::BeginMap;
    for (size_t i = 0; i < plan.subject_ids.size(); ++i) {
      y << YAML::Key << plan.subject_ids[i] << YAML::Value << YAML::BeginMap;
      for (size_t j = 0; j < plan.sentence_ids.size(); ++j) {
        const TakeStyle& t = plan.take_styles[i][j];
        y << YAML::Key << plan.sentence_ids[j] << YAML::Value << YAML::Flow << YAML::BeginMap;
        for (const TakeStyleField& f : take_style_fields())
          y << YAML::Key << f.name << YAML::Value << t.style.*f.member;
        if (!t.clamped.empty()) y << YAML::Key << "clamped" << YAML::Value << YAML::Flow << t.clamped;
        y << YAML::EndMap;
      }
      y << YAML::EndMap;
    }
    y << YAML::EndMap;
  }
  if (counts != nullptr) {
    y << YAML::Key << "counts" << YAML::Value << YAML::BeginMap;
    y << YAML::Key << "subjects" << YAML::Value << counts->subjects;
    y << YAML::Key << "sentences" << YAML::Value << counts->sentences;
    y << YAML::Key << "train_sentences" << YAML::Value << counts->train_sentences;
    y << YAML::Key << "val_sentences" << YAML::Value << counts->val_sentences;
    y << YAML::Key << "test_sentences" << YAML::Value << counts->test_sentences;
    y << YAML::Key << "utterances" << YAML::Value << counts->utterances;
    y << YAML::Key << "frames" << YAML::Value << counts->frames;
    y << YAML::Key << "seconds" << YAML::Value << round3(counts->speech_seconds);
    y << YAML::Key << "phone_coverage" << YAML::Value << counts->phone_coverage;
    y << YAML::EndMap;
  }
  y << YAML::EndMap;
  return std::string(y.c_str()) + "\n";
}

std::string subjects_yaml(const SynthPlan& plan) {
  YAML::Emitter y;
  y.SetDoublePrecision(10);
  y << YAML::BeginMap;
  y << YAML::Key << "generator" << YAML::Value << kGeneratorName;
  y << YAML::Key << "generator_version" << YAML::Value << kGeneratorVersion;
  y << YAML::Key << "subjects" << YAML::Value << YAML::BeginMap;
  for (const SubjectStyle& s : plan.styles) {
    y << YAML::Key << s.id << YAML::Value;
    emit_style(y, s);
  }
  y << YAML::EndMap << YAML::EndMap;
  return std::string(y.c_str()) + "\n";
}

std::string splits_yaml(const SynthPlan& plan) {
  YAML::Emitter y;
  y << YAML::BeginMap;
  for (const char* split : {"train", "val", "test"}) {
    std::vector<std::string> ids;
    for (size_t i = 0; i < plan.sentences.size(); ++i) {
      if (plan.splits[i] == split) ids.push_back(plan.sentence_ids[i]);
    }
    y << YAML::Key << split << YAML::Value << YAML::Flow << ids;
  }
  y << YAML::EndMap;
  return std::string(y.c_str()) + "\n";
}

}  // namespace corpus_writer_detail

// ---------------------------------------------------------------------------------------------
// Summary

nlohmann::json SynthSummary::to_json() const {
  return nlohmann::json{{"out", out},
                        {"kind", kind},
                        {"rig", rig},
                        {"subjects", subjects},
                        {"sentences", sentences},
                        {"train_sentences", train_sentences},
                        {"val_sentences", val_sentences},
                        {"test_sentences", test_sentences},
                        {"utterances", utterances},
                        {"frames", frames},
                        {"speech_seconds", corpus_writer_detail::round3(speech_seconds)},
                        {"phone_coverage", phone_coverage},
                        {"take_variation", take_variation},
                        {"take_style_clamped", take_style_clamped},
                        {"files", files},
                        {"bytes", bytes},
                        {"elapsed_seconds", corpus_writer_detail::round3(elapsed_seconds)}};
}

// ---------------------------------------------------------------------------------------------
// Sentences

SentenceMaterial parse_sentence_material(const std::string& text, const std::string& name) {
  SentenceMaterial m;
  std::istringstream in(text);
  std::string line, section, list;
  int64_t line_no = 0;
  std::vector<std::pair<std::string, int64_t>> templates;
  while (std::getline(in, line)) {
    ++line_no;
    std::string t = trim(line);
    if (t.empty() || t[0] == '#') continue;
    if (t.front() == '[') {
      if (t.back() != ']') throw FormatError(name, line_no, "expected '[section]', got " + quote(t));
      std::string inner = trim(t.substr(1, t.size() - 2));
      if (inner == "sentences" || inner == "templates") {
        section = inner;
      } else if (inner.rfind("words ", 0) == 0 && !trim(inner.substr(6)).empty()) {
        section = "words";
        list = trim(inner.substr(6));
        if (m.lists.count(list)) throw FormatError(name, line_no, "duplicate word list " + quote(list));
        m.lists[list];
      } else {
        throw FormatError(
            name, line_no,
            "unknown section " + quote(t) + " (expected [sentences], [templates] or [words NAME])");
      }
      continue;
    }
    if (section.empty()) throw FormatError(name, line_no, "text before the first [section]: " + quote(t));
    if (section == "sentences") {
      m.sentences.push_back(t);
    } else if (section == "templates") {
      corpus_writer_detail::template_slots(t, name, line_no);
      templates.emplace_back(t, line_no);
    } else {
      std::vector<std::string> items;
      std::stringstream ss(t);
      std::string item;
      while (std::getline(ss, item, ',')) items.push_back(trim(item));  // a trailing comma yields no item
      for (const std::string& it : items) {
        if (it.empty())
          throw FormatError(name, line_no, "empty item in word list " + quote(list) + ": " + quote(t));
        m.lists[list].push_back(it);
      }
    }
  }
  for (const auto& [tpl, tline] : templates) {
    for (const std::string& slot : corpus_writer_detail::template_slots(tpl, name, tline)) {
      if (!m.lists.count(slot)) {
        throw FormatError(name, tline, "template slot {" + slot + "} names no [words " + slot + "] list");
      }
    }
    m.templates.push_back(tpl);
  }
  if (m.sentences.empty() && m.templates.empty()) throw FormatError(name, 0, "no sentences and no templates");
  return m;
}

const SentenceMaterial& default_sentence_material() {
  static const SentenceMaterial m = [] {
    const std::string name = "datasets/synthetic/sentences.txt";
    return parse_sentence_material(std::string(resource(name)), name);
  }();
  return m;
}

std::vector<std::string> corpus_sentences(int n, uint64_t seed, const SentenceMaterial& material) {
  if (n < 1) throw DataError("synth: the number of sentences must be >= 1, got " + std::to_string(n));
  std::vector<std::string> out;
  std::set<std::string> seen;
  for (const std::string& s : material.sentences) {
    if (static_cast<int>(out.size()) == n) break;
    if (seen.insert(s).second) out.push_back(s);
  }
  SynthRng rng(seed);
  int64_t attempts = 0;
  const int64_t max_attempts = 1000 + 200LL * n;
  while (static_cast<int>(out.size()) < n && !material.templates.empty() && attempts++ < max_attempts) {
    const std::string& tpl = material.templates[static_cast<size_t>(rng.next() % material.templates.size())];
    std::string s;
    std::map<std::string, std::set<size_t>> used;
    size_t pos = 0;
    while (true) {
      size_t open = tpl.find('{', pos);
      if (open == std::string::npos) {
        s += tpl.substr(pos);
        break;
      }
      size_t close = tpl.find('}', open);
      s += tpl.substr(pos, open - pos);
      const std::string slot = tpl.substr(open + 1, close - open - 1);
      const std::vector<std::string>& items = material.lists.at(slot);
      size_t pick = static_cast<size_t>(rng.next() % items.size());
      for (int retry = 0; retry < 8 && used[slot].count(pick) && items.size() > 1; ++retry) {
        pick = static_cast<size_t>(rng.next() % items.size());
      }
      used[slot].insert(pick);
      s += items[pick];
      pos = close + 1;
    }
    if (!s.empty()) s[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(s[0])));
    if (seen.insert(s).second) out.push_back(s);
  }
  if (static_cast<int>(out.size()) < n) {
    throw DataError("synth: the sentence material gives only " + std::to_string(out.size()) +
                    " distinct sentences, " + std::to_string(n) + " requested");
  }
  return out;
}

std::vector<std::string> assign_sentence_splits(int n, double held_out_fraction, uint64_t seed) {
  if (!(held_out_fraction >= 0 && held_out_fraction <= 0.9)) {
    throw ConfigError("synth: held_out_fraction must be in [0, 0.9], got " +
                      std::to_string(held_out_fraction));
  }
  std::vector<std::string> split(static_cast<size_t>(std::max(n, 0)), "train");
  if (n < 2 || held_out_fraction <= 0) return split;
  int held = std::max(1, static_cast<int>(std::lround(n * held_out_fraction)));
  held = std::min(held, n - 1);
  int val = held / 2;
  std::vector<int> perm(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) perm[static_cast<size_t>(i)] = i;
  SynthRng rng(seed);
  for (int i = n - 1; i > 0; --i) {
    int j = static_cast<int>(rng.next() % static_cast<uint64_t>(i + 1));
    std::swap(perm[static_cast<size_t>(i)], perm[static_cast<size_t>(j)]);
  }
  for (int k = 0; k < held; ++k)
    split[static_cast<size_t>(perm[static_cast<size_t>(k)])] = k < val ? "val" : "test";
  return split;
}

// ---------------------------------------------------------------------------------------------
// Timing

UtteranceTiming time_utterance(const std::string& text, const SubjectStyle& style, uint64_t seed,
                               double fps) {
  using corpus_writer_detail::is_bilabial;
  if (!(fps > 0) || std::round(fps) != fps) throw ConfigError("synth: fps must be a positive integer");
  G2pOptions go;
  go.speaking_rate = style.speaking_rate;
  go.fps = static_cast<int>(fps);
  go.pauses_at_punctuation = true;
  go.edge_silences = true;
  G2pResult g = text_to_phones(text, go);

  // Make sure the utterance starts and ends with a silence.
  if (g.phones.empty() || g.phones.front().phone != kSilence) {
    g.phones.insert(g.phones.begin(), G2pPhone{kSilence, 0, 0, -1});
    for (G2pWord& w : g.words) ++w.first_phone;
  }
  if (g.phones.back().phone != kSilence) g.phones.push_back(G2pPhone{kSilence, 0, 0, -1});

  SynthRng rng(seed);
  std::vector<int64_t> cs(g.phones.size());  // durations in centiseconds
  for (size_t i = 0; i < g.phones.size(); ++i) {
    const G2pPhone& p = g.phones[i];
    double d = p.end - p.start;
    double n = rng.normal();
    double min_d = 0.03;
    if (p.phone == kSilence) {
      if (i == 0) {
        d = style.lead_silence + 0.03 * n;
      } else if (i + 1 == g.phones.size()) {
        d = 0.3 + 0.03 * n;
      } else {
        d = d * style.pause_scale * std::exp(0.15 * n);
        min_d = 0.05;
      }
    } else {
      d *= is_vowel(p.phone) ? style.vowel_length : style.consonant_length;
      d *= std::clamp(std::exp(style.phone_jitter * n), 0.6, 1.7);
      if (is_bilabial(strip_stress(p.phone))) min_d = 0.05;
    }
    cs[i] =
        std::max(static_cast<int64_t>(std::lround(min_d * 100)), static_cast<int64_t>(std::lround(d * 100)));
  }
  int64_t total_cs = 0;
  for (size_t i = 0; i < g.phones.size(); ++i) {
    g.phones[i].start = static_cast<double>(total_cs) / 100.0;
    total_cs += cs[i];
    g.phones[i].end = static_cast<double>(total_cs) / 100.0;
  }
  UtteranceTiming out;
  out.fps = fps;
  out.num_frames = static_cast<int64_t>(std::ceil(static_cast<double>(total_cs) * fps / 100.0 - 1e-9));
  const double span = static_cast<double>(out.num_frames) / fps;
  g.phones.back().end = span;
  for (G2pWord& w : g.words) {
    if (w.num_phones <= 0) continue;
    w.start = g.phones[static_cast<size_t>(w.first_phone)].start;
    w.end = g.phones[static_cast<size_t>(w.first_phone + w.num_phones - 1)].end;
  }
  std::vector<double> seconds;
  for (const G2pPhone& p : g.phones) seconds.push_back(p.end - p.start);
  g.frames = durations_to_frames(seconds, go.fps);
  g.total_seconds = span;
  g.fps = go.fps;
  out.timing = std::move(g);
  return out;
}

TextGrid timing_to_textgrid(const UtteranceTiming& t) {
  const double span = static_cast<double>(t.num_frames) / t.fps;
  TextGrid tg;
  tg.xmin = 0;
  tg.xmax = span;
  TextGridTier words{"words", true, 0, span, {}, {}};
  TextGridTier phones{"phones", true, 0, span, {}, {}};
  for (const G2pPhone& p : t.timing.phones) {
    phones.intervals.push_back({p.start, p.end, p.phone == kSilence ? "" : p.phone});
  }
  // Words: word intervals, and empty intervals for the gaps between them.
  double cursor = 0;
  for (const G2pWord& w : t.timing.words) {
    if (w.num_phones <= 0) continue;
    if (w.start > cursor) words.intervals.push_back({cursor, w.start, ""});
    words.intervals.push_back({w.start, w.end, w.text});
    cursor = w.end;
  }
  if (cursor < span) words.intervals.push_back({cursor, span, ""});
  tg.tiers.push_back(std::move(words));
  tg.tiers.push_back(std::move(phones));
  return tg;
}

SynthUtterance synthesize_utterance(const std::string& text, const SubjectStyle& style, uint64_t seed,
                                    double fps) {
  SynthUtterance u;
  u.timing = time_utterance(text, style, derive_seed(seed, {1}), fps);
  std::vector<TimedPhone> phones;
  for (const G2pPhone& p : u.timing.timing.phones) phones.push_back({p.phone, p.start, p.end});
  ArticulationOptions ao;
  ao.fps = fps;
  u.weights =
      articulate(phones, u.timing.num_frames, style, derive_seed(seed, {2}), default_viseme_table(), ao);
  u.rotations = eye_rotations(u.weights);
  return u;
}

std::vector<std::string> phones_covered(const std::vector<std::string>& sentences) {
  std::set<std::string> seen;
  for (const std::string& s : sentences) {
    for (const G2pPhone& p : text_to_phones(s).phones) {
      if (p.phone != kSilence) seen.insert(strip_stress(p.phone));
    }
  }
  return {seen.begin(), seen.end()};
}

// ---------------------------------------------------------------------------------------------
// Capture defects

CaptureDefects add_capture_defects(const std::string& csv, uint64_t seed) {
  std::vector<std::string> lines = split_lines(csv);
  while (!lines.empty() && lines.back().empty()) lines.pop_back();
  CaptureDefects d;
  if (lines.size() < 12) {
    d.csv = csv;
    return d;
  }
  const std::vector<std::string> header = split(lines[0], ',');
  std::vector<size_t> blink_cols;
  for (size_t c = 2; c < header.size(); ++c)
    if (starts_with(to_lower(header[c]), "eyeblink")) blink_cols.push_back(c);
  std::vector<std::vector<std::string>> rows;
  for (size_t i = 1; i < lines.size(); ++i) rows.push_back(split(lines[i], ','));
  SynthRng rng(seed);
  const size_t n = rows.size();
  std::vector<bool> drop(n, false), lost(n, false);
  // Tracking loss: a run of rows that hold only the timecode and BlendShapeCount 0, as Live Link
  // Face writes them when the face leaves the camera's view.
  if (rng.uniform() < 0.6) {
    const size_t len = 2 + static_cast<size_t>(rng.next() % 7);
    const size_t start = 1 + static_cast<size_t>(rng.next() % std::max<size_t>(1, n - len - 2));
    for (size_t r = start; r < std::min(n - 1, start + len); ++r) {
      rows[r] = {rows[r][0], "0"};
      lost[r] = true;
      ++d.tracking_loss_rows;
    }
  }
  // Values slightly above 1: closed eyelids overshoot as ARKit's do (1.003-1.06).
  for (size_t r = 0; r < n; ++r) {
    if (lost[r]) continue;
    for (size_t c : blink_cols) {
      if (rows[r][c] != "0" && std::stod(rows[r][c]) >= 0.97 && rng.uniform() < 0.5) {
        const double v = 1.0 + rng.uniform(0.003, 0.06);
        char buf[32];
        std::snprintf(buf, sizeof(buf), "%.6f", v);
        rows[r][c] = buf;
        ++d.values_above_one;
      }
    }
  }
  // Dropped frames: one or two rows missing (their neighbours' timecodes show the gap).
  const int drops = rng.uniform() < 0.5 ? 1 + static_cast<int>(rng.next() % 2) : 0;
  for (int k = 0; k < drops; ++k) {
    const size_t r = 2 + static_cast<size_t>(rng.next() % (n - 4));
    if (!drop[r] && !lost[r]) {
      drop[r] = true;
      ++d.dropped_frames;
    }
  }
  std::string out = lines[0] + "\n";
  for (size_t r = 0; r < n; ++r) {
    if (drop[r]) continue;
    for (size_t c = 0; c < rows[r].size(); ++c) {
      if (c) out += ',';
      out += rows[r][c];
    }
    out += '\n';
  }
  d.csv = std::move(out);
  return d;
}

// ---------------------------------------------------------------------------------------------
// The corpus

uint64_t SynthPlan::utterance_seed(int subject, int sentence) const {
  return derive_seed(seed, {13, static_cast<uint64_t>(subject), static_cast<uint64_t>(sentence)});
}

const SubjectStyle& SynthPlan::take_style(int subject, int sentence) const {
  if (take_styles.empty()) return styles.at(static_cast<size_t>(subject));
  return take_styles.at(static_cast<size_t>(subject)).at(static_cast<size_t>(sentence)).style;
}

int64_t SynthPlan::take_style_clamped() const {
  int64_t n = 0;
  for (const auto& subject : take_styles)
    for (const TakeStyle& t : subject) n += static_cast<int64_t>(t.clamped.size());
  return n;
}

SynthPlan plan_corpus(const SynthOptions& o) {
  using corpus_writer_detail::number_id;
  const bool multi = o.kind == CorpusKind::kMulti;
  if (o.out.empty()) throw ConfigError("synth: --out is required");
  if (multi && o.subjects < 1)
    throw ConfigError("synth: --subjects must be >= 1, got " + std::to_string(o.subjects));
  if (!multi && o.subjects != 1) {
    throw ConfigError("synth: --kind single writes one subject; --subjects " + std::to_string(o.subjects) +
                      " is not allowed");
  }
  if (o.sentences < 0)
    throw ConfigError("synth: --sentences must be >= 1, got " + std::to_string(o.sentences));
  if (!(o.fps > 0) || std::round(o.fps) != o.fps) throw ConfigError("synth: fps must be a positive integer");
  if (o.mesh_format != "npy" && o.mesh_format != "obj" && o.mesh_format != "ply") {
    throw ConfigError("synth: --mesh-format must be npy, obj or ply, got " + quote(o.mesh_format));
  }
  if (!std::isfinite(o.take_variation) || o.take_variation < 0) {
    std::ostringstream v;
    v << o.take_variation;
    throw ConfigError("synth: --take-variation must be a finite number >= 0, got " + v.str());
  }
  const int n_sent = o.sentences == 0 ? (multi ? 60 : 8) : o.sentences;
  const int n_subj = multi ? o.subjects : 1;
  SynthPlan plan;
  plan.seed = o.seed;
  plan.sentences = corpus_sentences(n_sent, derive_seed(o.seed, {10}));
  plan.splits = assign_sentence_splits(n_sent, o.held_out_fraction, derive_seed(o.seed, {11}));
  for (int j = 0; j < n_sent; ++j) plan.sentence_ids.push_back(number_id("sent_", j + 1, 4));
  const int width = n_subj > 99 ? 3 : 2;
  for (int i = 0; i < n_subj; ++i) {
    plan.subject_ids.push_back(number_id("S", i + 1, width));
    plan.styles.push_back(
        sample_subject_style(plan.subject_ids.back(), derive_seed(o.seed, {12, static_cast<uint64_t>(i)})));
  }
  plan.take_variation = o.take_variation;
  if (o.take_variation > 0) {
    plan.take_styles.resize(static_cast<size_t>(n_subj));
    for (int i = 0; i < n_subj; ++i) {
      for (int j = 0; j < n_sent; ++j) {
        plan.take_styles[static_cast<size_t>(i)].push_back(
            vary_take_style(plan.styles[static_cast<size_t>(i)], o.take_variation,
                            derive_seed(plan.utterance_seed(i, j), {4})));
      }
    }
  }
  return plan;
}

SynthSummary synthesize_corpus(const SynthOptions& o) {
  namespace fs = std::filesystem;
  using namespace corpus_writer_detail;  // NOLINT: function scope only
  const auto t0 = std::chrono::steady_clock::now();
  const bool multi = o.kind == CorpusKind::kMulti;
  const SynthPlan plan = plan_corpus(o);
  const int n_subj = static_cast<int>(plan.subject_ids.size());
  const int n_sent = static_cast<int>(plan.sentences.size());

  // Validate the rig before touching the output folder.
  BlendshapeRig rig = BlendshapeRig::load(o.rig);
  CorpusPlan cp;
  cp.options = &o;
  cp.plan = &plan;
  cp.kind = multi ? "multi" : "single";
  cp.format = multi ? "arkit" : "meshes";
  cp.rig_name = rig.name();
  cp.rig_vertices = rig.num_vertices();

  const fs::path root(o.out);
  prepare_output_dir(root, o.force);
  write_text(root / "corpus.yaml", corpus_yaml(cp, false, nullptr));
  write_text(root / "subjects.yaml", subjects_yaml(plan));
  write_text(root / "splits.yaml", splits_yaml(plan));
  if (!multi) {
    write_mesh((root / "neutral.obj").string(), rig.neutral(), rig.faces());
    write_text(root / "regions.txt", rig.regions_text());
  }

  SynthSummary sum;
  sum.out = o.out;
  sum.kind = cp.kind;
  sum.rig = o.rig;
  sum.subjects = n_subj;
  sum.sentences = n_sent;
  sum.take_variation = plan.take_variation;
  sum.take_style_clamped = plan.take_style_clamped();
  if (sum.take_style_clamped > 0) {
    spdlog::info(
        "synth: {} of {} take style draws fell outside their range and were clamped (corpus.yaml: takes)",
        sum.take_style_clamped,
        static_cast<int64_t>(n_subj) * n_sent * static_cast<int64_t>(take_style_fields().size()));
  }
  for (const std::string& s : plan.splits) {
    (s == "train" ? sum.train_sentences : s == "val" ? sum.val_sentences : sum.test_sentences) += 1;
  }
  std::set<std::string> covered;
  std::optional<Progress> progress;
  if (o.progress) progress.emplace("synth", static_cast<int64_t>(n_subj) * n_sent);
  for (int i = 0; i < n_subj; ++i) {
    const fs::path dir = multi ? root / "subjects" / plan.subject_ids[static_cast<size_t>(i)] : root;
    fs::create_directories(dir);
    for (int j = 0; j < n_sent; ++j) {
      const std::string& stem = plan.sentence_ids[static_cast<size_t>(j)];
      const std::string& text = plan.sentences[static_cast<size_t>(j)];
      SynthUtterance u = synthesize_utterance(text, plan.take_style(i, j), plan.utterance_seed(i, j), o.fps);
      for (const G2pPhone& p : u.timing.timing.phones) {
        if (p.phone != kSilence) covered.insert(strip_stress(p.phone));
      }
      const fs::path base = dir / stem;
      write_textgrid(base.string() + ".TextGrid", timing_to_textgrid(u.timing));
      write_text(base.string() + ".txt", text + "\n");
      if (multi) {
        std::string csv = encode_llf_csv(u.weights, o.fps, u.rotations, 60, 0);
        if (o.defects) csv = add_capture_defects(csv, derive_seed(plan.utterance_seed(i, j), {3})).csv;
        write_text(base.string() + ".csv", csv);
      } else if (o.mesh_format == "npy") {
        write_npy(base.string() + ".npy", rig.apply(u.weights));
      } else {
        write_mesh_sequence(base.string(), rig.apply(u.weights), rig.faces(), o.mesh_format);
      }
      if (o.audio) write_wav(base.string() + ".wav", synthesize_speech(u.timing.timing));
      sum.utterances += 1;
      sum.frames += u.timing.num_frames;
      sum.speech_seconds += static_cast<double>(u.timing.num_frames) / o.fps;
      if (progress) progress->advance();
    }
  }
  if (progress) progress->finish();
  sum.phone_coverage = static_cast<int64_t>(covered.size());
  write_text(root / "corpus.yaml", corpus_yaml(cp, true, &sum));
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (e.is_regular_file()) {
      sum.files += 1;
      sum.bytes += static_cast<int64_t>(e.file_size());
    }
  }
  sum.elapsed_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace phonemenet::synth
